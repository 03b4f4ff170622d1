"""Depth back-projection, depth readers, binary PLY and the ``wildcam pointcloud`` command."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from wildcam.apps.pointcloud import DepthReadError, depth_camera, depth_to_points, read_depth, write_ply
from wildcam.camera import Intrinsics, resize_transform
from wildcam.cli import main

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"


def read_ply(path: Path) -> tuple[list[str], np.ndarray]:
    """Parse a binary little-endian PLY of one vertex element: (header lines, structured array)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    count = int(next(line for line in header if line.startswith("element vertex")).split()[-1])
    types = {"float": "<f4", "uchar": "u1"}
    fields = [(line.split()[2], types[line.split()[1]]) for line in header if line.startswith("property")]
    vertices = np.frombuffer(data[end:], dtype=fields)
    assert len(vertices) == count
    return header, vertices


# ---------------------------------------------------------------------------------------- geometry
def test_hand_computed_3x2():
    K = Intrinsics(2.0, 4.0, 1.0, 0.5, 3, 2)
    depth = np.array([[1.0, 2.0, 0.0], [np.nan, 4.0, np.inf]])
    image = np.arange(18, dtype=np.uint8).reshape(2, 3, 3)
    points, colours = depth_to_points(depth, K, image)
    # (u, v, z) -> ((u - 1) z / 2, (v - 0.5) z / 4, z) for the valid pixels, row-major
    expected = [[-0.5, -0.125, 1.0], [0.0, -0.25, 2.0], [0.0, 0.5, 4.0]]
    np.testing.assert_array_equal(points, expected)
    np.testing.assert_array_equal(colours, [image[0, 0], image[0, 1], image[1, 1]])
    points_only, none = depth_to_points(np.array([[1.0, -1.0, 2.0], [0.0, 0.0, 0.0]]), K)
    assert none is None
    np.testing.assert_array_equal(points_only, [[-0.5, -0.125, 1.0], [1.0, -0.25, 2.0]])


def test_size_mismatch_needs_the_option():
    K = Intrinsics.from_fov(60, 64, 48)
    with pytest.raises(ValueError, match="depth_scale_to='image'"):
        depth_to_points(np.ones((24, 32)), K)
    with pytest.raises(ValueError, match="must be None or 'image'"):
        depth_to_points(np.ones((48, 64)), K, depth_scale_to="depth")
    with pytest.raises(ValueError, match="does not match"):
        depth_to_points(np.ones((48, 64)), K, np.zeros((10, 10, 3), np.uint8))


def test_resized_depth_is_exact_on_a_plane(rng):
    """A depth map rendered at another resolution (any per-axis factors) with K_d =
    intr.resized(w_d, h_d) back-projects onto the scene plane exactly."""
    intr = Intrinsics(612.0, 598.0, 330.2, 241.7, 640, 480)
    normal, offset = np.array([0.2, -0.3, 1.0]), 3.0  # plane n . P = d
    for wd, hd in [(320, 240), (213, 160), (640, 480), (1000, 333)]:
        K_d = intr.resized(wd, hd)
        v, u = np.mgrid[0:hd, 0:wd].astype(np.float64)
        rays = np.stack([(u - K_d.cx) / K_d.fx, (v - K_d.cy) / K_d.fy, np.ones_like(u)], axis=2)
        depth = offset / (rays @ normal)
        points, _ = depth_to_points(depth, intr, depth_scale_to="image")
        assert len(points) == wd * hd
        np.testing.assert_allclose(points @ normal, offset, rtol=1e-12)
        # equivalently: each depth pixel mapped back into the image frame, back-projected with intr
        back = np.linalg.inv(resize_transform(wd / 640, hd / 480)) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        z = depth.ravel()
        direct = np.stack([(back[0] - intr.cx) / intr.fx * z, (back[1] - intr.cy) / intr.fy * z, z], axis=1)
        np.testing.assert_allclose(points, direct, rtol=1e-12, atol=1e-12)
        assert depth_camera(intr, depth.shape, "image") == K_d


def test_resized_depth_colours_follow_the_image():
    intr = Intrinsics.from_fov(60, 64, 48)
    image = np.zeros((48, 64, 3), np.uint8)
    image[:, :32] = (200, 10, 10)
    image[:, 32:] = (10, 10, 200)
    _, colours = depth_to_points(np.ones((24, 32)), intr, image, depth_scale_to="image")
    colours = colours.reshape(24, 32, 3)
    assert (colours[:, :16] == (200, 10, 10)).all() and (colours[:, 16:] == (10, 10, 200)).all()


def test_colours_come_from_grey_rgba_and_pil_images_alike():
    from PIL import Image

    intr = Intrinsics.from_fov(60, 8, 6)
    rgb = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    _, want = depth_to_points(np.ones((6, 8)), intr, rgb)
    for given in (np.dstack([rgb, np.full((6, 8), 9, np.uint8)]), Image.fromarray(rgb)):
        assert np.array_equal(depth_to_points(np.ones((6, 8)), intr, given)[1], want)
    _, grey = depth_to_points(np.ones((6, 8)), intr, rgb[..., 0])
    assert np.array_equal(grey, np.repeat(rgb[..., 0].reshape(-1, 1), 3, axis=1))
    with pytest.raises(ValueError, match="convert it to 0-255 uint8"):
        depth_to_points(np.ones((6, 8)), intr, rgb / 255.0)


# ---------------------------------------------------------------------------------------- PLY
def test_ply_round_trip(tmp_path):
    points = np.array([[0.0, 1.5, -2.25], [1e-3, 7.0, 3.0]])
    colours = np.array([[1, 2, 3], [250, 251, 252]], np.uint8)
    path = write_ply(tmp_path / "c.ply", points, colours)
    header, vertices = read_ply(path)
    assert header[2:] == ["comment written by wildcam", "element vertex 2", "property float x", "property float y",
                          "property float z", "property uchar red", "property uchar green", "property uchar blue",
                          "end_header"]
    np.testing.assert_array_equal(np.stack([vertices[a] for a in "xyz"], 1), points.astype(np.float32))
    np.testing.assert_array_equal(np.stack([vertices[c] for c in ("red", "green", "blue")], 1), colours)
    _, plain = read_ply(write_ply(tmp_path / "p.ply", points))
    assert plain.dtype.names == ("x", "y", "z")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.ply", "p.ply"]  # no temporary files left


def test_ply_failure_keeps_the_old_file(tmp_path):
    path = write_ply(tmp_path / "c.ply", np.zeros((1, 3)))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="colours"):
        write_ply(path, np.zeros((2, 3)), np.zeros((2, 3), np.float32))
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["c.ply"]


# ---------------------------------------------------------------------------------------- readers
def test_read_png_millimetres_and_scale(tmp_path):
    mm = np.array([[0, 1000, 65535], [1, 2500, 40]], np.uint16)
    assert cv2.imwrite(str(tmp_path / "d.png"), mm)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.png"), mm.astype(np.float32) / np.float32(1000))
    np.testing.assert_array_equal(read_depth(tmp_path / "d.png", png_scale=5000),
                                  mm.astype(np.float32) / np.float32(5000))


def test_read_png_rejects_8_bit_and_colour(tmp_path):
    cv2.imwrite(str(tmp_path / "8.png"), np.zeros((4, 5), np.uint8))
    with pytest.raises(DepthReadError, match="single-channel 16-bit"):
        read_depth(tmp_path / "8.png")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((4, 5, 3), np.uint16))
    with pytest.raises(DepthReadError, match="3 channel"):
        read_depth(tmp_path / "rgb.png")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(DepthReadError, match="not a readable PNG"):
        read_depth(tmp_path / "bad.png")


def test_read_numpy(tmp_path):
    depth = np.array([[0.5, np.nan], [2.0, 3.0]])
    np.save(tmp_path / "d.npy", depth)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.npy"), depth.astype(np.float32))
    np.save(tmp_path / "c.npy", depth[..., None])  # (H, W, 1) is accepted
    assert read_depth(tmp_path / "c.npy").shape == (2, 2)
    np.savez(tmp_path / "k.npz", rgb=np.zeros((2, 2, 3)), depth=depth * 2)
    np.testing.assert_array_equal(read_depth(tmp_path / "k.npz"), (depth * 2).astype(np.float32))
    np.savez(tmp_path / "f.npz", first=depth * 3, second=depth)
    np.testing.assert_array_equal(read_depth(tmp_path / "f.npz"), (depth * 3).astype(np.float32))


@pytest.mark.parametrize(
    "name, make, message",
    [
        ("missing.npy", None, "no such file"),
        ("rgb.npy", lambda p: np.save(p, np.zeros((2, 2, 3))), "2-D"),
        ("obj.npy", lambda p: np.save(p, np.array([None, 1]), allow_pickle=True), "not a readable numpy file"),
        ("empty.npz", lambda p: np.savez(p), "holds no arrays"),
        ("garbage.npz", lambda p: p.write_bytes(b"PK\x03\x04 not a zip"), "not a readable numpy file"),
        ("bool.npy", lambda p: np.save(p, np.zeros((2, 2), bool)), "numeric"),
        ("d.tiff", lambda p: p.write_bytes(b"x"), "unsupported depth format"),
        ("d.exr", lambda p: p.write_bytes(b"v/1\x01 not really"), "EXR"),
    ],
)
def test_read_errors(tmp_path, name, make, message):
    path = tmp_path / name
    if make is not None:
        make(path)
    with pytest.raises(DepthReadError, match=message) as info:
        read_depth(path)
    assert str(info.value).startswith(str(path))


# ---------------------------------------------------------------------------------------- CLI
def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def tum_K() -> Intrinsics:
    return Intrinsics.from_dict(json.loads((DATA / "manifest.json").read_text())["images"]["tum_office.jpg"])


def test_cli_with_given_K_and_a_half_size_depth(tmp_path, capsys):
    K = tum_K()
    depth = np.full((240, 320), 2.0)
    depth[:10] = 0.0  # invalid rows
    np.save(tmp_path / "d.npy", depth)
    k_arg = f"{K.fx},{K.fy},{K.cx},{K.cy}"
    code, out, err = run_cli(["pointcloud", DATA / "tum_office.jpg", "--depth", tmp_path / "d.npy", "-o",
                              tmp_path / "c.ply", "--K", k_arg, "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["points"] == 230 * 320 and record["depth_resized"] and record["K_source"] == "given"
    assert Intrinsics.from_dict(record["depth_K"]) == K.resized(320, 240)
    _, vertices = read_ply(tmp_path / "c.ply")
    from wildcam.io import load_image

    expected, colours = depth_to_points(depth, K, load_image(DATA / "tum_office.jpg").pixels, depth_scale_to="image")
    np.testing.assert_array_equal(np.stack([vertices[a] for a in "xyz"], 1), expected.astype(np.float32))
    np.testing.assert_array_equal(vertices["red"], colours[:, 0])


@pytest.mark.parametrize(
    "depth_name, extra, code, message",
    [
        ("d.npy", ["--K", "500,500,320"], 2, "four numbers"),
        ("d.npy", ["--K", "x,1,2,3"], 2, "four numbers"),
        ("missing.npy", [], 1, "no such file"),
        ("rgb.png", [], 1, "single-channel 16-bit"),
        ("bad.npy", [], 1, "not a readable numpy file"),
        ("cube.npy", [], 1, "2-D"),
        ("zero.npy", [], 1, "no valid"),
        ("d.npy", ["--depth-scale", "0"], 2, "--depth-scale"),
        ("d.npy", ["-o", "{tmp}/no/c.ply"], 2, "does not exist"),
    ],
)
def test_cli_errors_before_the_network(depth_name, extra, code, message, tmp_path, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    np.save(inputs / "d.npy", np.ones((48, 64)))
    np.save(inputs / "cube.npy", np.ones((4, 4, 2)))
    np.save(inputs / "zero.npy", np.zeros((48, 64)))
    (inputs / "bad.npy").write_bytes(b"garbage")
    cv2.imwrite(str(inputs / "rgb.png"), np.zeros((48, 64, 3), np.uint16))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    extra = [e.format(tmp=tmp_path) for e in extra]
    args = ["pointcloud", DATA / "tum_office.jpg", "--depth", inputs / depth_name, "--weights", tmp_path / "none.pt"]
    if "-o" not in extra:
        args += ["-o", out_dir / "c.ply"]
    got, out, err = run_cli(args + extra, capsys)
    assert got == code and out == ""
    assert err.count("\n") == 1 and err.startswith("wildcam: error:") and message in err and "Traceback" not in err
    assert not list(out_dir.iterdir())  # nothing written


def test_cli_missing_image(tmp_path, capsys):
    np.save(tmp_path / "d.npy", np.ones((4, 4)))
    code, _, err = run_cli(["pointcloud", tmp_path / "no.jpg", "--depth", tmp_path / "d.npy", "-o",
                            tmp_path / "c.ply"], capsys)
    assert code == 1 and "no such file" in err and not (tmp_path / "c.ply").exists()


def test_cli_estimated_K(shipped_weights, tmp_path, capsys):
    mm = np.full((480, 640), 1500, np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), mm)
    code, out, err = run_cli(["pointcloud", DATA / "tum_office.jpg", "--depth", tmp_path / "d.png", "-o",
                              tmp_path / "c.ply", "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["points"] == 640 * 480 and not record["depth_resized"]
    assert record["K_source"].startswith("estimated") and record["K"]["fx"] == record["K"]["fy"]
    _, vertices = read_ply(tmp_path / "c.ply")
    np.testing.assert_allclose(vertices["z"], 1.5)
