"""Crop/resize detection and restoration (paper Sec. 3.6, Appendix A): exact on synthetic K,
EXIF intrinsics, and the ``wildcam restore`` command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wildcam.apps.restore import (
    ASPECT_TOL,
    CENTRE_TOL,
    box_iou,
    clip_box,
    draw_restoration,
    edit_box,
    exif_intrinsics,
    frame_box,
    intrinsics_from_exif,
    locate_crop_principal_point,
    original_from_exif,
    restore,
    restore_image,
    restore_known,
    restore_unknown,
)
from wildcam.camera import Intrinsics, crop_transform, resize_transform
from wildcam.cli import main
from wildcam.cues.crop_position import LocatedPrincipalPoint
from wildcam.data.augment import random_resize_crop
from wildcam.io import LoadedImage

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"


def smooth_image(width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 with only low frequencies, so bilinear resampling is nearly exact."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    channels = [
        128 + 90 * np.sin(x / 23.0) * np.cos(y / 31.0),
        128 + 90 * np.cos((x + y) / 41.0),
        128 + 90 * np.sin((x - 2 * y) / 37.0),
    ]
    return np.clip(np.rint(np.stack(channels, axis=2)), 0, 255).astype(np.uint8)


def tum_K() -> Intrinsics:
    meta = json.loads((DATA / "manifest.json").read_text())["images"]["tum_office.jpg"]
    return Intrinsics.from_dict(meta)


# ---------------------------------------------------------------------------------------- boxes
def test_edit_box_and_iou_by_hand():
    # resize x by 2, y by 1, crop at (10, 0): edited outer edges -0.5 / 99.5 map to 4.5 / 54.5
    dK = crop_transform(10, 0) @ resize_transform(2.0, 1.0)
    assert edit_box(dK, (100, 50)) == pytest.approx((4.5, -0.5, 54.5, 49.5))
    assert edit_box(np.eye(3), (640, 480)) == frame_box(640, 480) == (-0.5, -0.5, 639.5, 479.5)
    assert box_iou((0, 0, 2, 2), (1, 1, 3, 3)) == pytest.approx(1 / 7)
    assert box_iou((0, 0, 1, 1), (2, 2, 3, 3)) == 0.0
    assert box_iou((0, 0, 4, 3), (0, 0, 4, 3)) == 1.0


# ---------------------------------------------------------------------------------------- Case 1
def test_case1_recovers_delta_K_and_box_exactly(rng):
    for _ in range(20):
        w, h = int(rng.integers(200, 700)), int(rng.integers(150, 500))
        K = Intrinsics(rng.uniform(200, 900), rng.uniform(200, 900), rng.uniform(0.3, 0.7) * w,
                       rng.uniform(0.3, 0.7) * h, w, h)
        _, K_edit, T = random_resize_crop(np.zeros((h, w), np.uint8), K, rng)
        result = restore_known(K_edit, K)
        np.testing.assert_allclose(result.delta_K, T, atol=1e-9)
        sx, sy = T[0, 0], T[1, 1]
        x0, y0 = result.measures["offset_x_px"], result.measures["offset_y_px"]
        assert x0 == pytest.approx(round(x0), abs=1e-9) and y0 == pytest.approx(round(y0), abs=1e-9)
        # the crop window [x0, x0 + w) of the resized image, in original pixels
        expected = (x0 / sx - 0.5, y0 / sy - 0.5, (x0 + w) / sx - 0.5, (y0 + h) / sy - 0.5)
        assert result.box == pytest.approx(expected, abs=1e-9)
        assert result.case == 1 and result.restored_size == (w, h) and result.restored == K
        assert result.footprint() == pytest.approx(result.box)
        big = abs(math.log(sx)) > 0.1 or abs(math.log(sy)) > 0.1 or abs(x0) > 0.1 * w or abs(y0) > 0.1 * h
        assert result.edited == big


def test_case1_hand_computed():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)
    result = restore(edited, original)
    np.testing.assert_allclose(result.delta_K, [[1.5, 0, -99.75], [0, 1.2, -29.9], [0, 0, 1]], atol=1e-12)
    # x: resized pixels 100..739 -> original (99.5 + 0.5) / 1.5 - 0.5 .. (739.5 + 0.5) / 1.5 - 0.5
    assert result.box == pytest.approx((200 / 3 - 0.5, 25.0 - 0.5, 740 / 1.5 - 0.5, 510 / 1.2 - 0.5))
    assert result.edited and len(result.reasons) == 3  # x scale, y scale, x offset (30 px < 48 px)
    assert result.measures["offset_x_px"] == pytest.approx(100.0)
    assert result.measures["offset_y_px"] == pytest.approx(30.0)


def test_case1_genuine_and_tolerances():
    K = Intrinsics(500.0, 505.0, 322.0, 236.0, 640, 480)
    result = restore_known(K, K)
    assert not result.edited and result.reasons == ()
    np.testing.assert_allclose(result.delta_K, np.eye(3), atol=1e-12)
    assert result.box == pytest.approx(frame_box(640, 480))
    # a 5 % focal error and a 20 px principal-point error are within the default tolerances
    near = Intrinsics(525.0, 505.0, 342.0, 236.0, 640, 480)
    assert not restore_known(near, K).edited
    assert restore_known(near, K, scale_tol=0.01).edited
    # same K, other size: a crop at the origin
    crop = K.cropped(0, 0, 600, 480)
    result = restore_known(crop, K)
    assert result.edited and any("size" in r for r in result.reasons)
    assert result.box == pytest.approx((-0.5, -0.5, 599.5, 479.5))


def test_case1_restored_image_equals_original_inside_box(rng):
    w, h = 320, 240
    K = Intrinsics.from_fov(60, w, h)
    image = smooth_image(w, h)
    edited, K_edit, T = random_resize_crop(image, K, np.random.default_rng(7))
    result = restore_known(K_edit, K)
    restored = restore_image(edited, result)
    assert restored.shape == image.shape
    x0, y0, x1, y1 = result.box
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    inside = (u > x0 + 1.5) & (u < x1 - 1.5) & (v > y0 + 1.5) & (v < y1 - 1.5)
    outside = ~((u > x0 - 1) & (u < x1 + 1) & (v > y0 - 1) & (v < y1 + 1))
    assert inside.sum() > 0.2 * w * h and outside.sum() > 0
    diff = np.abs(restored.astype(int) - image.astype(int))
    assert diff[inside].max() <= 3  # two bilinear resamplings of a smooth image
    assert restored[outside].max() == 0  # cut away by the crop: zeros
    vis = draw_restoration(edited, result)
    assert vis.shape == image.shape and vis.dtype == np.uint8


# ---------------------------------------------------------------------------------------- Case 2
def test_case2_hand_computed_pad_right():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)  # fx 750, fy 600, c (379.5, 257.5)
    result = restore(edited, aspect_tol=0.05, centre_tol=0.08)  # the paper-like tolerances
    assert result.case == 2 and result.box is None and result.edited
    # r' = 1.25; b = c + 0.5 = (380, 258): w'' = 2 max(640 - 380, 380) = 760, h'' = 2 r' max(222, 258) = 645
    assert result.restored_size == (760, 645)
    np.testing.assert_allclose(result.delta_K, [[1, 0, 0], [0, 1.25, 0.125], [0, 0, 1]], atol=1e-12)
    assert result.restored == Intrinsics(750.0, 750.0, 379.5, 322.0, 760, 645)
    assert result.restored.is_simple()
    assert result.footprint() == pytest.approx((-0.5, -0.5, 639.5, 599.5))


def test_case2_pad_left_matches_appendix_shift():
    # b_x = 100 < w - b_x = 540: pad left by w - 2 b_x = 440, w'' = 2 (w - b_x) = 1080
    est = Intrinsics(600.0, 600.0, 99.5, 400.5, 640, 480)  # b_y = 401 >= h - b_y: no vertical shift
    result = restore_unknown(est, centre_tol=0.08)
    assert result.restored_size == (1080, 802)
    np.testing.assert_allclose(result.delta_K, [[1, 0, 440], [0, 1, 0], [0, 0, 1]], atol=1e-12)
    assert result.restored.is_simple() and result.edited
    # an integral shift with r' = 1 moves pixels exactly
    image = smooth_image(640, 480)
    restored = restore_image(image, result, interpolation=0)
    assert restored.shape == (802, 1080, 3)
    np.testing.assert_array_equal(restored[:480, 440:1080], image)
    assert restored[:, :440].max() == 0 and restored[480:].max() == 0


def test_case2_random_edits_restore_to_a_simple_camera_without_losing_content(rng):
    for _ in range(30):
        w, h = int(rng.integers(100, 900)), int(rng.integers(100, 900))
        f = rng.uniform(150, 1500)
        K = Intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h)
        _, K_edit, _ = random_resize_crop(np.zeros((h, w), np.uint8), K, rng)
        result = restore_unknown(K_edit, aspect_tol=0.0)  # every stretch an edit: the canvas is computed
        assert result.edited and result.restored.is_simple(rtol=1e-9)
        assert result.restored.fx == pytest.approx(K_edit.fx) and result.restored.fy == pytest.approx(K_edit.fx)
        W, H = result.restored_size
        x0, y0, x1, y1 = result.footprint()
        assert x0 >= -0.5 - 1e-9 and y0 >= -0.5 - 1e-9 and x1 <= W - 0.5 + 1e-9 and y1 <= H - 0.5 + 1e-9
        # the canvas is the appendix's, rounded up: at most one pixel larger
        bx, by, r = K_edit.cx + 0.5, K_edit.cy + 0.5, K_edit.fx / K_edit.fy
        assert -1e-6 <= W - 2 * max(bx, w - bx) < 1 + 1e-6
        assert -1e-6 <= H - 2 * r * max(by, h - by) < 1 + 1e-6


def test_case2_genuine_and_thresholds():
    K = Intrinsics.from_fov(70, 640, 480)
    result = restore_unknown(K)
    assert not result.edited and result.restored_size == (640, 480)
    np.testing.assert_allclose(result.delta_K, np.eye(3), atol=1e-12)
    below = Intrinsics(500 * math.exp(ASPECT_TOL * 0.9), 500.0, 319.5 + 0.9 * CENTRE_TOL * 320, 239.5, 640, 480)
    assert not restore_unknown(below).edited
    above = Intrinsics(500 * math.exp(ASPECT_TOL * 1.1), 500.0, 319.5, 239.5, 640, 480)
    assert restore_unknown(above).edited and "fx/fy" in restore_unknown(above).reasons[0]
    off = Intrinsics(500.0, 500.0, 319.5, 239.5 - 1.1 * CENTRE_TOL * 240, 640, 480)
    assert restore_unknown(off).edited and "y off centre" in restore_unknown(off).reasons[0]
    assert restore_unknown(off, centre_tol=1.2 * CENTRE_TOL).edited is False


def test_restore_image_checks():
    K = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    with pytest.raises(ValueError, match="does not match"):
        restore_image(np.zeros((10, 10, 3), np.uint8), restore_unknown(K))
    far = Intrinsics(500.0, 500.0, 1e6, 239.5, 640, 480)  # principal point far outside: a huge canvas
    with pytest.raises(ValueError, match="too large"):
        restore_image(np.zeros((480, 640, 3), np.uint8), restore_unknown(far))


def test_to_dict_is_json():
    result = restore_known(Intrinsics(600.0, 550.0, 300.0, 250.0, 640, 480), Intrinsics.from_fov(60, 640, 480))
    record = json.loads(json.dumps(result.to_dict()))
    assert {"edited", "delta_K", "box", "restored_size", "case", "estimate", "reasons"} <= set(record)
    assert np.asarray(record["delta_K"]).shape == (3, 3) and len(record["box"]) == 4


# ---------------------------------------------------------------------------------------- EXIF
def test_exif_35mm_by_hand():
    # 4000 x 3000: diagonal 5000 px; 28 mm equivalent on the 43.2666 mm diagonal
    found = exif_intrinsics({"focal_length_35mm": 28.0, "focal_length_mm": 4.2}, 4000, 3000)
    f = 28.0 * 5000.0 / math.hypot(36.0, 24.0)
    assert found.method == "focal_length_35mm"
    assert found.intrinsics == Intrinsics(f, f, 1999.5, 1499.5, 4000, 3000)
    assert found.intrinsics.fx == pytest.approx(3235.75, abs=0.01)
    assert intrinsics_from_exif({"focal_length_35mm": 28.0}, 4000, 3000) == found.intrinsics


def test_exif_focal_plane_by_hand():
    # 5 mm lens, 1000 pixels per cm (unit 3) = 100 px/mm -> 500 px
    exif = {"focal_length_mm": 5.0, "focal_plane_x_resolution": 1000.0, "focal_plane_resolution_unit": 3}
    found = exif_intrinsics(exif, 800, 600)
    assert found.method == "focal_length_mm+focal_plane_resolution"
    assert found.intrinsics == Intrinsics(500.0, 500.0, 399.5, 299.5, 800, 600)


def test_exif_missing():
    assert exif_intrinsics({}, 640, 480) is None
    assert exif_intrinsics({"focal_length_mm": 4.0}, 640, 480) is None  # no sensor size
    assert intrinsics_from_exif({"focal_length_35mm": 0.0}, 640, 480) is None  # 0 means unknown


def test_original_frame_from_exif_dimensions():
    pixels = np.zeros((300, 400, 3), np.uint8)  # the photo was downscaled; EXIF kept the camera's size
    exif = {"focal_length_35mm": 28.0, "exif_width": 4000.0, "exif_height": 3000.0}
    found = original_from_exif(LoadedImage(pixels, Path("a.jpg"), 1, (400, 300), exif))
    assert found.intrinsics.size == (4000, 3000)
    rotated = original_from_exif(LoadedImage(np.zeros((400, 300, 3), np.uint8), Path("a.jpg"), 6, (400, 300), exif))
    assert rotated.intrinsics.size == (3000, 4000)
    # Case 1 then sees the 10x downscale
    estimate = found.intrinsics.resized(400, 300)
    result = restore_known(estimate, found.intrinsics)
    assert result.edited and result.box == pytest.approx(frame_box(4000, 3000))


def write_exif_jpeg(path: Path, array: np.ndarray, f35: float, camera_size: tuple[int, int]) -> Path:
    image = Image.fromarray(array)
    exif = image.getexif()
    sub = exif.get_ifd(0x8769)
    sub[0xA405], sub[0xA002], sub[0xA003] = f35, camera_size[0], camera_size[1]
    image.save(path, exif=exif.tobytes())
    return path


def test_original_from_exif_of_a_jpeg_file(tmp_path):
    from wildcam.io import load_image

    loaded = load_image(write_exif_jpeg(tmp_path / "e.jpg", np.zeros((300, 400, 3), np.uint8), 28, (4000, 3000)))
    found = original_from_exif(loaded)
    f = 28.0 * 5000.0 / math.hypot(36.0, 24.0)
    assert found.intrinsics == Intrinsics(f, f, 1999.5, 1499.5, 4000, 3000)


# ---------------------------------------------------------------------------------------- CLI
def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "extra, code, message",
    [
        (["--original-K", "500,500,320"], 2, "four numbers"),
        (["--original-K", "a,b,c,d"], 2, "four numbers"),
        (["--original-K=-5,500,320,240"], 2, "positive"),
        (["--original-size", "640x480"], 2, "needs --original-K"),
        (["--original-K", "500,500,320,240", "--original-size", "640by480"], 2, "WIDTHxHEIGHT"),
        (["-o", "{tmp}/out.xyz"], 2, "suffix"),
        (["-o", "{tmp}/missing/out.png"], 2, "does not exist"),
        (["--original-K", "500,500,320,240", "--original-size", "0x480"], 2, "must be positive"),
        (["--scale-tol", "0.2"], 2, "only with"),
        (["--original-K", "500,500,320,240", "--aspect-tol", "0.2"], 2, "only without"),
        (["--centre-tol", "-0.1"], 2, "non-negative number"),
        (["--original-K", "500,500,320,240", "--shift-tol", "nan"], 2, "non-negative number"),
        (["--exif"], 1, "no usable focal length in EXIF"),
    ],
)
def test_cli_errors_before_the_network(extra, code, message, tmp_path, capsys):
    # a missing weights file would fail later: these checks come first
    args = ["restore", DATA / "tum_office.jpg", *[e.format(tmp=tmp_path) for e in extra], "--weights",
            tmp_path / "none.pt"]
    got, out, err = run_cli(args, capsys)
    assert got == code and out == ""
    assert err.count("\n") == 1 and err.startswith("wildcam: error:") and message in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_cli_missing_image_and_weights(tmp_path, capsys):
    code, _, err = run_cli(["restore", tmp_path / "nope.jpg"], capsys)
    assert code == 1 and "no such file" in err and err.count("\n") == 1
    code, _, err = run_cli(["restore", DATA / "tum_office.jpg", "--weights", tmp_path / "none.pt"], capsys)
    assert code == 2 and "weights file not found" in err and err.count("\n") == 1


def edited_tum(tmp_path: Path) -> tuple[Path, Intrinsics, tuple[float, float, float, float]]:
    """A strongly resized and cropped copy of tum_office.jpg: (file, original K, true box)."""
    K = tum_K()
    image = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    edited, _, T = random_resize_crop(image, K, np.random.default_rng(3), scale_range=(1.4, 1.8))
    Image.fromarray(edited).save(tmp_path / "edited.png")
    return tmp_path / "edited.png", K, edit_box(T, (K.width, K.height))


def test_cli_end_to_end_case1_and_case2(shipped_weights, tmp_path, capsys):
    path, K, _ = edited_tum(tmp_path)
    k_arg = f"{K.fx},{K.fy},{K.cx},{K.cy}"
    code, out, err = run_cli(["restore", path, "--original-K", k_arg, "--json", "-o", tmp_path / "restored.png",
                              "--save-vis", tmp_path / "vis.png"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["case"] == 1 and record["original_K_source"] == "given"
    assert record["restored_size"] == [640, 480] and np.asarray(record["delta_K"]).shape == (3, 3)
    assert len(record["box"]) == 4 and record["restored_image"] == str(tmp_path / "restored.png")
    assert Image.open(tmp_path / "restored.png").size == (640, 480)
    assert Image.open(tmp_path / "vis.png").size == (640, 480)

    code, out, err = run_cli(["restore", path, "--json", "-o", tmp_path / "canvas.png"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["case"] == 2 and record["box"] is None
    assert Image.open(tmp_path / "canvas.png").size == tuple(record["restored_size"])

    code, out, err = run_cli(["restore", DATA / "tum_office.jpg"], capsys)
    assert code == 0 and out.startswith(str(DATA / "tum_office.jpg")) and "case 2" in out

    # a genuine photo judged genuine is written as it is
    code, out, err = run_cli(["restore", DATA / "tum_office.jpg", "--json", "-o", tmp_path / "same.png"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert not record["edited"], record["reasons"]
    assert record["restored_size"] == [640, 480] and record["delta_K"] == np.eye(3).tolist()
    restored = np.asarray(Image.open(tmp_path / "same.png").convert("RGB"))
    assert np.array_equal(restored, np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB")))


def test_cli_detects_a_strong_edit(shipped_weights, tmp_path, capsys):
    """Quality, not plumbing: a resize by 1.4-1.8 per axis is seen and roughly located."""
    path, K, true_box = edited_tum(tmp_path)
    code, out, err = run_cli(["restore", path, "--original-K", f"{K.fx},{K.fy},{K.cx},{K.cy}", "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["edited"] and box_iou(tuple(record["box"]), true_box) > 0.5
    # the trace gives the scale and the vanishing points the crop's place: far better than the
    # box of that size centred in the frame
    m = record["measures"]
    assert "located_cx" in m and "located_cy" in m
    w, h = 640 / m["scale_x"], 480 / m["scale_y"]
    centred = ((640 - w) / 2 - 0.5, (480 - h) / 2 - 0.5, (640 + w) / 2 - 0.5, (480 + h) / 2 - 0.5)
    assert box_iou(tuple(record["box"]), true_box) > 0.85 > box_iou(centred, true_box) + 0.2


def test_cli_end_to_end_exif(shipped_weights, tmp_path, capsys):
    image = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    path = write_exif_jpeg(tmp_path / "e.jpg", image, 38.0, (640, 480))  # TUM's ~535 px focal as a 35 mm focal
    code, out, err = run_cli(["restore", path, "--exif", "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["case"] == 1 and record["original_K_source"] == "exif (focal_length_35mm)"
    assert record["original_K"]["width"] == 640
    assert record["original_K"]["fx"] == pytest.approx(38.0 * 800 / math.hypot(36.0, 24.0))


def test_case1_box_is_clipped_to_the_original_frame():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    wider = Intrinsics(400.0, 500.0, 319.5, 239.5, 640, 480)  # an estimate that "sees" beyond the frame in x
    result = restore_known(wider, original)
    outline = result.footprint()
    assert outline[0] < -0.5 and outline[2] > 639.5  # 800 px wide in the original
    assert result.box == pytest.approx((-0.5, -0.5, 639.5, 479.5))
    assert clip_box((700.0, 0.0, 900.0, 10.0), frame_box(640, 480)) == frame_box(640, 480)


# ---------------------------------------------------------------------------------------- trace
def _trace(sx: float | None, sy: float | None):
    from wildcam.cues.resampling import AxisTrace, ResamplingTrace

    def axis(s):
        return AxisTrace(s, 40.0, True) if s is not None else AxisTrace(1.0, 2.0, False)

    return ResamplingTrace(axis(sx), axis(sy))


def test_case2_flags_a_resampling_trace_even_when_the_geometry_looks_genuine():
    genuine_looking = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    assert not restore_unknown(genuine_looking, trace=_trace(None, None)).edited
    result = restore_unknown(genuine_looking, trace=_trace(1.3, None))
    assert result.edited and any("resampling trace" in r for r in result.reasons)
    assert result.measures["resampled_x"] == 1.3 and result.measures["resampled_y"] == 1.0


def test_case1_takes_the_edits_scale_from_the_trace():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)
    wrong = Intrinsics(600.0, 700.0, 330.0, 250.0, 640, 480)  # a poor estimate of K'
    result = restore_known(wrong, original, trace=_trace(1.5, 1.2))
    x0, y0, x1, y1 = result.box
    assert (x1 - x0, y1 - y0) == pytest.approx((640 / 1.5, 480 / 1.2))  # the box has the true size
    assert ((x0 + x1) / 2, (y0 + y1) / 2) == pytest.approx((319.5, 239.5))  # centred: no offset known
    assert restore_known(edited, original).box != result.box
    # an axis the trace misses is taken as not enlarged (the estimate's 700 would be a 1.4x zoom)
    x_only = restore_known(wrong, original, trace=_trace(1.5, None)).estimate
    assert (x_only.fx, x_only.fy, x_only.cy) == (750.0, 500.0, 239.5)
    # ... unless the photo is taller than the original: then it is enlarged at least that much
    taller = restore_known(Intrinsics(600.0, 700.0, 330.0, 250.0, 640, 600), original, trace=_trace(1.5, None))
    assert taller.estimate.fy == pytest.approx(500.0 * 600 / 480)
    assert taller.box[1] == pytest.approx(-0.5) and taller.box[3] == pytest.approx(479.5)


def test_cli_reports_the_trace_of_an_enlarged_photo(shipped_weights, tmp_path, capsys):
    image = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.45), round(h * 1.3)), Image.BILINEAR))
    Image.fromarray(big[20 : 20 + h, 60 : 60 + w]).save(tmp_path / "enlarged.png")
    code, out, err = run_cli(["restore", tmp_path / "enlarged.png", "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["edited"] and record["resampling"]["detected"]
    assert record["resampling"]["scale"] == pytest.approx([1.45, 1.3], rel=0.01)
    assert record["calibration"]["evidence"]["resampling"]["detected"]


def test_cli_simple_camera_with_a_stretch_keeps_the_field_method(shipped_weights, tmp_path, capsys):
    # a simple camera does not undo a non-uniform enlargement, so restore keeps the learned field
    # (the fused focal assumes a genuine photo) instead of fusing without the undo
    image = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.6), round(h * 1.15)), Image.BILINEAR))
    Image.fromarray(big[10 : 10 + h, 30 : 30 + w]).save(tmp_path / "stretched.png")
    code, out, err = run_cli(["restore", tmp_path / "stretched.png", "--camera", "simple", "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    sx, sy = record["resampling"]["scale"]
    assert record["resampling"]["detected"] and sx > 1.1 * sy
    assert record["calibration"]["method"] == "field"
    code, out, err = run_cli(["restore", tmp_path / "stretched.png", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["calibration"]["method"] == "fused"  # camera full: undone, then fused


def test_restore_photo_calibrates_as_the_command_does():
    from types import SimpleNamespace

    from wildcam.apps.restore import restore_photo

    image = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.45), round(h * 1.3)), Image.BILINEAR))
    enlarged = LoadedImage(pixels=np.ascontiguousarray(big[20 : 20 + h, 60 : 60 + w]), path=None)
    calls = []

    def calibrate(photo, camera, *, method, trace, seed):
        calls.append((camera, method, trace.detected, seed))
        return SimpleNamespace(intrinsics=Intrinsics(1.45 * 400, 1.3 * 400, 300.0, 200.0, *photo.size), full=None,
                               crop_lines=None, field_principal_point=None, chromatic=None)

    restored = restore_photo(enlarged, calibrate, seed=3)
    assert calls == [("full", "fused", True, 3)]  # traced: the fused calibration of the shrunk-back copy
    assert restored.result.edited and restored.trace.scale == pytest.approx((1.45, 1.3), rel=0.01)
    restore_photo(LoadedImage(pixels=image, path=None), calibrate)
    assert calls[-1][:3] == ("full", "field", False)  # genuine-looking: the field alone
    restore_photo(enlarged, calibrate, camera="simple")
    assert calls[-1][:2] == ("simple", "field")  # a stretch is not undone for a simple camera
    original = Intrinsics(400.0, 400.0, (w - 1) / 2, (h - 1) / 2, w, h)
    restore_photo(LoadedImage(pixels=image, path=None), calibrate, original, seed=5)
    assert calls[-1] == ("simple", "fused", False, 5)  # Case 1 without a trace: the fused simple camera
    restore_photo(enlarged, calibrate, original, seed=5)
    assert calls[-1] == ("full", "fused", True, 5)  # Case 1 with one: the shrunk-back copy, as in Case 2


def test_restore_photo_reuses_the_calibrations_chromatic_centre(monkeypatch):
    """A calibration that measured the chromatic centre (``--camera full`` merges it even where no
    crop lines were found) is not measured again for placing the crop; one that did not is."""
    from types import SimpleNamespace

    import wildcam.apps.restore as restore_module
    from wildcam.apps.restore import restore_photo
    from wildcam.cues.chromatic import ChromaticCentre

    image = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.45), round(h * 1.3)), Image.BILINEAR))
    enlarged = LoadedImage(pixels=np.ascontiguousarray(big[20 : 20 + h, 60 : 60 + w]), path=None)
    original = Intrinsics(400.0, 400.0, (w - 1) / 2, (h - 1) / 2, w, h)
    centre = ChromaticCentre(250.0, 190.0, 5.0, 5.0, 1e-3, 1e-3, (0.0, 0.0), (40, 40))
    measured = []
    monkeypatch.setattr(restore_module, "chromatic_centre", lambda pixels: measured.append(1) or None)

    def calibrate_with(chromatic):
        def calibrate(photo, camera, *, method, trace, seed):
            return SimpleNamespace(intrinsics=Intrinsics(580.0, 520.0, 300.0, 200.0, *photo.size), full=None,
                                   crop_lines=None, field_principal_point=None, chromatic=chromatic)
        return calibrate

    placed = restore_photo(enlarged, calibrate_with(centre), original)
    assert measured == []  # the calibration's centre is used as it is ...
    assert placed.result.box is not None
    restore_photo(enlarged, calibrate_with(None), original)
    assert measured == [1]  # ... and a calibration without one has it measured here


def test_case1_places_the_crop_at_a_given_principal_point_inside_the_enlarged_frame():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)
    wrong = Intrinsics(600.0, 700.0, 330.0, 250.0, 640, 480)
    sharp = LocatedPrincipalPoint(edited.cx, edited.cy, 1e-6, 1e-6)
    located = restore_known(wrong, original, trace=_trace(1.5, 1.2), principal_point=sharp)
    assert located.box == pytest.approx(restore_known(edited, original).box)
    # a principal point no crop of the enlarged frame could have is moved to the nearest one
    outside = LocatedPrincipalPoint(5000.0, -5000.0, 1.0, 1.0)
    beyond = restore_known(wrong, original, trace=_trace(1.5, 1.2), principal_point=outside).box
    assert beyond[0] == pytest.approx(-0.5) and beyond[3] == pytest.approx(479.5)
    # a vague one leaves the crop where a uniformly placed crop is on average: centred
    vague = LocatedPrincipalPoint(edited.cx, edited.cy, 1e6, 1e6)
    centred = restore_known(wrong, original, trace=_trace(1.5, 1.2)).box
    assert restore_known(wrong, original, trace=_trace(1.5, 1.2), principal_point=vague).box == pytest.approx(centred)


def _line_drawing(K: np.ndarray, seed: int) -> np.ndarray:
    """A 640 x 480 drawing of the edges of boxes aligned with the world axes, seen by ``K``."""
    import cv2
    from test_vanishing import box_scene_segments, rotation

    segs = box_scene_segments(K, rotation(0.6, -0.35, 0.05), np.random.default_rng(seed), n_boxes=14)
    image = np.full((480, 640, 3), 255, np.uint8)
    for x1, y1, x2, y2 in segs:
        cv2.line(image, (round(x1 * 16), round(y1 * 16)), (round(x2 * 16), round(y2 * 16)), (0, 0, 0), 2,
                 cv2.LINE_AA, shift=4)
    return image


def test_case1_locates_an_off_centre_crop_from_its_vanishing_points():
    """An enlargement cropped at its top-left corner: the vanishing points at the known focal put
    the principal point far nearer the truth than a centred crop does, and the box with it."""
    import cv2

    original = Intrinsics(520.0, 520.0, 319.5, 239.5, 640, 480)
    image = _line_drawing(original.K, seed=2)
    sx, sy = 1.5, 1.4
    big = cv2.resize(image, (round(640 * sx), round(480 * sy)), interpolation=cv2.INTER_LINEAR)
    edited = np.ascontiguousarray(big[:480, :640])
    truth = original.transformed(crop_transform(0, 0) @ resize_transform(sx, sy), 640, 480)
    trace = _trace(sx, sy)
    located = locate_crop_principal_point(edited, original, trace)
    assert located is not None
    centred = restore_known(truth, original, trace=trace).estimate
    error = max(abs(located.cx - truth.cx) / 320, abs(located.cy - truth.cy) / 240)
    centre_error = max(abs(centred.cx - truth.cx) / 320, abs(centred.cy - truth.cy) / 240)
    assert centre_error > 0.35 and error < centre_error / 3
    true_box = restore_known(truth, original).box
    iou = box_iou(restore_known(truth, original, trace=trace, principal_point=located).box, true_box)
    assert iou > 0.9 > box_iou(restore_known(truth, original, trace=trace).box, true_box)
    assert locate_crop_principal_point(edited, original, _trace(sx, None)) is None  # one axis: no copy
    assert locate_crop_principal_point(np.zeros((2, 2, 3), np.uint8), original, trace) is None  # nothing left
    assert locate_crop_principal_point(np.zeros((480, 640), np.uint8), original, trace) is None  # no lines


def test_a_whole_upscaled_photo_has_no_crop_to_place(monkeypatch):
    """Case 1 with the original's size known: a photo that is the whole original enlarged by 5
    (a trace read beyond 2x) leaves the crop no room, so no line detection runs and the box is
    the whole frame; the same factor cropped back to the original's size still gets placed."""
    import wildcam.apps.restore as restore_module

    original = Intrinsics(52.0, 52.0, 31.5, 23.5, 64, 48)
    trace = _trace(5.0, 5.0)
    calls = []
    monkeypatch.setattr(restore_module, "crop_lines", lambda *a, **k: calls.append(1))
    whole = np.zeros((240, 320, 3), np.uint8)
    assert locate_crop_principal_point(whole, original, trace) is None and not calls
    upscaled = original.transformed(resize_transform(5.0, 5.0), 320, 240)
    result = restore_known(upscaled, original, trace=trace)
    assert result.edited and np.allclose(result.box, (-0.5, -0.5, 63.5, 47.5))
    assert locate_crop_principal_point(np.zeros((48, 64, 3), np.uint8), original, trace) is None and calls


@pytest.mark.parametrize("name", ["hololens.jpg", "tum_office.jpg"])
def test_case1_calls_a_genuine_photo_genuine_given_its_own_k(name: str, capsys) -> None:
    """With the true K and no enlargement's trace, a genuine photo is not flagged: the estimate
    is the fused simple camera (before, the field's 4-DoF K' flagged both of these photos)."""
    k = json.loads((DATA / "manifest.json").read_text())["images"][name]
    given = ",".join(str(k[key]) for key in ("fx", "fy", "cx", "cy"))
    code, out, err = run_cli(["restore", DATA / name, "--original-K", given, "--json"], capsys)
    assert code == 0, err
    record = json.loads(out)
    assert record["case"] == 1 and record["edited"] is False, record["reasons"]


def test_case1_measures_the_chromatic_centre_only_when_asked(monkeypatch):
    """``chromatic="find"`` (the default) measures the photo's chromatic centre, None leaves it out,
    a given one is used as it is (no second measurement), anything else is a TypeError."""
    import wildcam.apps.restore as restore_module
    from wildcam.cues.chromatic import ChromaticCentre

    original = Intrinsics(520.0, 520.0, 319.5, 239.5, 640, 480)
    trace = _trace(1.5, 1.4)
    photo = np.zeros((480, 640, 3), np.uint8)  # no lines: the chromatic centre is all there is
    centre = ChromaticCentre(300.0, 200.0, 10.0, 12.0, -4e-4, -1e-4, (0.0, 0.0), (100, 100))
    calls = []
    monkeypatch.setattr(restore_module, "chromatic_centre", lambda pixels: calls.append(1) or centre)
    found = locate_crop_principal_point(photo, original, trace)
    assert calls == [1] and found is not None and (found.cx, found.cy, found.sigma_x) == (300.0, 200.0, 10.0)
    assert locate_crop_principal_point(photo, original, trace, chromatic=None) is None and calls == [1]
    given = locate_crop_principal_point(photo, original, trace, chromatic=centre)
    assert given == found and calls == [1]
    with pytest.raises(TypeError, match="chromatic"):
        locate_crop_principal_point(photo, original, trace, chromatic=True)  # type: ignore[arg-type]


def test_case2_leaves_a_photo_judged_genuine_as_it_is():
    """A field estimate whose stretch and offset stay within the tolerances is noise, not an
    edit: nothing is undone (delta_K the identity, the photo's own size, a simple camera), and
    the written restoration is the photo itself."""
    noisy = Intrinsics(500.0 * math.exp(0.8 * ASPECT_TOL), 500.0, 300.0, 260.0, 640, 480)
    result = restore_unknown(noisy)
    assert not result.edited and result.restored_size == (640, 480)
    np.testing.assert_array_equal(result.delta_K, np.eye(3))
    k = result.restored
    assert k.fx == pytest.approx(k.fy) == pytest.approx(math.sqrt(noisy.fx * noisy.fy))
    assert (k.cx, k.cy) == (319.5, 239.5)
    photo = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    np.testing.assert_array_equal(restore_image(photo, result), photo)


def test_case1_writes_a_photo_judged_genuine_unchanged():
    original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    estimate = Intrinsics(520.0, 515.0, 325.0, 236.0, 640, 480)  # within SCALE_TOL and SHIFT_TOL
    result = restore_known(estimate, original)
    assert not result.edited
    photo = np.random.default_rng(1).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    np.testing.assert_array_equal(restore_image(photo, result), photo)


def test_a_photo_decoded_smaller_than_its_file_is_refused():
    """Restoring reads the file's own pixels (an edit's trace lives there), so a JPEG decoded at
    1/2 (``load_image(..., reduce_large_jpeg=True)``) is refused with a clear error."""
    from wildcam.apps.restore import restore_photo

    reduced = LoadedImage(np.full((64, 80, 3), 100, np.uint8), Path("big.jpg"), stored_size=(160, 128), decode_scale=2)
    with pytest.raises(ValueError, match="full size, not decoded at 1/2"):
        restore_photo(reduced, lambda *a, **k: None)
