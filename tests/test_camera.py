"""Camera geometry: K, edits under the OpenCV pixel convention, FoV and exports."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.camera import Intrinsics, crop_transform, pad_transform, resize_transform

cameras = st.builds(
    Intrinsics,
    fx=st.floats(50, 5000),
    fy=st.floats(50, 5000),
    cx=st.floats(-200, 2000),
    cy=st.floats(-200, 2000),
    width=st.integers(8, 4000),
    height=st.integers(8, 4000),
)


def test_K_and_inverse():
    cam = Intrinsics(500, 510, 320.5, 240.25, 640, 480)
    assert np.allclose(cam.K @ cam.K_inv, np.eye(3))
    assert Intrinsics.from_K(cam.K, 640, 480) == cam


@pytest.mark.parametrize("bad", [dict(fx=0), dict(fy=-1), dict(cx=math.nan), dict(width=0), dict(height=2.5)])
def test_invalid_values_rejected(bad):
    args = dict(fx=500, fy=500, cx=1, cy=1, width=10, height=10) | bad
    with pytest.raises(ValueError):
        Intrinsics(**args)


def test_from_K_rejects_skew():
    with pytest.raises(ValueError, match="skew"):
        Intrinsics.from_K([[500, 3, 10], [0, 500, 10], [0, 0, 1]], 20, 20)


@given(cameras, st.floats(0.1, 4), st.floats(0.1, 4))
def test_resize_matches_pixel_convention(cam, sx, sy):
    """A scene point at pixel x lands at (x + 0.5) * s - 0.5 after the resize."""
    out = cam.scaled(sx, sy)
    point = np.array([0.3, -0.2, 1.0])
    before = cam.K @ point
    after = out.K @ point
    assert after[0] == pytest.approx((before[0] + 0.5) * sx - 0.5, rel=1e-9, abs=1e-6)
    assert after[1] == pytest.approx((before[1] + 0.5) * sy - 0.5, rel=1e-9, abs=1e-6)


@given(cameras, st.integers(-50, 50), st.integers(-50, 50), st.integers(1, 500), st.integers(1, 500))
def test_crop_and_pad_are_inverse(cam, x0, y0, w, h):
    cropped = cam.cropped(x0, y0, w, h)
    assert (cropped.cx, cropped.cy) == pytest.approx((cam.cx - x0, cam.cy - y0))
    back = cropped.transformed(pad_transform(x0, y0), cam.width, cam.height)
    assert back.K == pytest.approx(cam.K)


@given(cameras, st.floats(0.2, 3), st.floats(0.2, 3), st.integers(0, 30), st.integers(0, 30))
@settings(max_examples=50)
def test_composed_transforms_undo_exactly(cam, sx, sy, x0, y0):
    delta = crop_transform(x0, y0) @ resize_transform(sx, sy)
    edited = cam.transformed(delta, 100, 100)
    restored = edited.transformed(np.linalg.inv(delta), cam.width, cam.height)
    assert restored.K == pytest.approx(cam.K, rel=1e-9, abs=1e-7)


def test_resize_agrees_with_opencv():
    """cv2.resize uses the same pixel-centre convention: a bright dot moves where K says."""
    cam = Intrinsics(100, 100, 20.0, 12.0, 41, 25)
    image = np.zeros((25, 41), np.float32)
    image[12, 20] = 1.0
    big = cv2.resize(image, (123, 75), interpolation=cv2.INTER_LINEAR)
    out = cam.resized(123, 75)
    ys, xs = np.nonzero(big == big.max())
    assert xs.mean() == pytest.approx(out.cx, abs=1e-6)
    assert ys.mean() == pytest.approx(out.cy, abs=1e-6)


def test_resized_uses_exact_per_axis_scales():
    cam = Intrinsics(718.856, 718.856, 607.1928, 185.2157, 1241, 376)
    out = cam.resized(320, 97)
    assert out.fx == pytest.approx(718.856 * 320 / 1241)
    assert out.fy == pytest.approx(718.856 * 97 / 376)
    assert out.fx != out.fy


def test_padding_only_bottom_right_keeps_principal_point():
    cam = Intrinsics(300, 300, 100.0, 50.0, 201, 101)
    padded = cam.padded(right=23, bottom=27)
    assert (padded.cx, padded.cy, padded.width, padded.height) == (100.0, 50.0, 224, 128)


def test_fov_of_centred_camera():
    cam = Intrinsics.from_fov(60.0, 640, 480)
    assert cam.fov_x == pytest.approx(60.0)
    assert cam.fov_y == pytest.approx(2 * math.degrees(math.atan(240 / cam.fy)))
    assert Intrinsics.from_fov(50.0, 480, 640).fov_y == pytest.approx(50.0)


def test_generalised_fov_is_invariant_to_shifting_the_principal_point_inside():
    """Off-centre principal point: FoV is the sum of the two half-angles (paper appendix)."""
    cam = Intrinsics(500, 500, 100.0, 240.0, 640, 480)
    expected = math.degrees(math.atan((639.5 - 100) / 500) + math.atan((100 + 0.5) / 500))
    assert cam.fov_x == pytest.approx(expected)


def test_flip_is_an_involution_and_mirrors_the_field():
    cam = Intrinsics(500, 500, 300.0, 200.0, 640, 480)
    assert cam.flipped_horizontally().flipped_horizontally() == cam
    assert cam.flipped_horizontally().cx == pytest.approx(339.0)


def test_dict_json_round_trip():
    cam = Intrinsics(500.1, 510.2, 320.3, 240.4, 640, 480)
    assert Intrinsics.from_dict(cam.to_dict()) == cam
    assert Intrinsics.from_json(cam.to_json()) == cam
    assert json.loads(cam.to_json())["width"] == 640
    with pytest.raises(ValueError, match="fy"):
        Intrinsics.from_dict({"fx": 1, "cx": 1, "cy": 1, "width": 2, "height": 2})


def test_colmap_line_uses_its_half_pixel_convention():
    cam = Intrinsics(500.0, 510.0, 319.5, 239.5, 640, 480)
    assert cam.to_colmap() == "1 PINHOLE 640 480 500.0 510.0 320.0 240.0"
    assert cam.to_colmap(3, "SIMPLE_PINHOLE") == "3 SIMPLE_PINHOLE 640 480 505.0 320.0 240.0"
    with pytest.raises(ValueError):
        cam.to_colmap(model="OPENCV")


def test_opencv_yaml_reads_back(tmp_path):
    cam = Intrinsics(500.5, 510.25, 319.5, 239.5, 640, 480)
    path = cam.to_opencv_yaml(tmp_path / "cam.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()
    assert np.allclose(K, cam.K)
