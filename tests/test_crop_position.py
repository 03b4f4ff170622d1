"""Where the crop of an enlarged photo put its principal point: the interval a crop allows, the
posterior mean inside it, and the vanishing points' measurement (``wildcam.cues.crop_position``,
``wildcam.crop_placement.crop_principal_point``)."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_vanishing import box_scene_segments, rotation

from wildcam.camera import Intrinsics
from wildcam.crop_placement import crop_principal_point
from wildcam.cues.crop_position import (
    crop_interval,
    crop_lines,
    crop_segments,
    crop_vanishing_points,
    locate_principal_point,
    place_in_interval,
)
from wildcam.cues.resampling import AxisTrace, ResamplingTrace, undone_geometry

finite = st.floats(-1e4, 1e4, allow_nan=False)


def _trace(sx: float, sy: float | None) -> ResamplingTrace:
    y = AxisTrace(sy, 40.0, True) if sy is not None else AxisTrace(1.0, 2.0, False)
    return ResamplingTrace(AxisTrace(sx, 40.0, True), y)


@given(finite, st.floats(0.0, 1e3), finite, st.floats(1e-3, 1e4))
def test_the_placed_point_stays_inside_and_mirrors(low, width, at, sigma):
    high = low + width
    placed = place_in_interval(low, high, at, sigma)
    assert low <= placed <= high
    middle = (low + high) / 2.0
    mirrored = place_in_interval(low, high, 2.0 * middle - at, sigma)
    assert placed - middle == pytest.approx(middle - mirrored, abs=1e-4 * width + 1e-9 * (1.0 + abs(low)))


@given(st.floats(0.0, 100.0), st.floats(0.0, 100.0), st.floats(0.1, 50.0))
def test_the_placed_point_follows_the_measurement(at, shift, sigma):
    assert place_in_interval(0.0, 100.0, at, sigma) <= place_in_interval(0.0, 100.0, at + shift, sigma) + 1e-9


def test_place_in_interval_limits():
    assert place_in_interval(10.0, 30.0) == 20.0  # no measurement: a uniform crop's mean
    assert place_in_interval(10.0, 30.0, 12.0, 1e-9) == pytest.approx(12.0)  # a sharp one inside: itself
    assert place_in_interval(10.0, 30.0, -500.0, 1.0) == pytest.approx(10.0, abs=0.01)  # far outside: its end
    assert place_in_interval(10.0, 30.0, 500.0, 1e-3) == 30.0
    assert place_in_interval(10.0, 30.0, 12.0, 1e6) == pytest.approx(20.0, abs=1e-3)  # vague: the middle
    assert place_in_interval(10.0, 30.0, float("nan"), 1.0) == 20.0
    with pytest.raises(ValueError, match="empty interval"):
        place_in_interval(30.0, 10.0)


@pytest.mark.parametrize(
    ("low", "high", "at", "sigma"),
    [(0.0, 10.0, 4.0, 3.0), (0.0, 10.0, 30.0, 1.0), (0.0, 10.0, 12.0, 5.0), (-5.0, 500.0, 20.0, 2.0),
     (0.0, 1.0, 40.0, 10.0), (100.0, 900.0, -50.0, 80.0)],
)
def test_the_placed_point_is_the_truncated_normals_mean(low, high, at, sigma):
    from scipy.stats import truncnorm

    expected = truncnorm.mean((low - at) / sigma, (high - at) / sigma, loc=at, scale=sigma)
    assert place_in_interval(low, high, at, sigma) == pytest.approx(expected, rel=1e-5, abs=1e-6 * (high - low))


@given(st.floats(1.0, 2.0), st.floats(1.0, 2.0), st.integers(32, 1000), st.integers(32, 1000),
       st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_every_crop_of_the_enlargement_keeps_its_principal_point_in_the_interval(sx, sy, w, h, u, v):
    genuine = Intrinsics(0.8 * w, 0.8 * w, (w - 1) / 2.0, (h - 1) / 2.0, w, h)
    big_w, big_h = max(w, round(w * sx)), max(h, round(h * sy))
    sx, sy = big_w / w, big_h / h  # the factors of the integer sizes
    x0, y0 = round(u * (big_w - w)), round(v * (big_h - h))
    edited = genuine.scaled(sx, sy).cropped(x0, y0, w, h)
    for c, s, side in ((edited.cx, sx, w), (edited.cy, sy, h)):
        low, high = crop_interval(s, side, side, (side - 1) / 2.0)
        assert low - 1e-6 <= c <= high + 1e-6
        assert (low + high) / 2.0 == pytest.approx((side - 1) / 2.0)


def _enlarged_line_drawing(sx: float, sy: float) -> tuple[np.ndarray, Intrinsics, Intrinsics]:
    """A box scene drawn by a 640 x 480 camera, enlarged by ``(sx, sy)`` and cropped at its
    top-left corner: ``(edited pixels, genuine K, edited K)``."""
    genuine = Intrinsics(520.0, 520.0, 319.5, 239.5, 640, 480)
    segments = box_scene_segments(genuine.K, rotation(0.6, -0.35, 0.05), np.random.default_rng(2), n_boxes=14,
                                  width=640, height=480)
    image = np.full((480, 640, 3), 255, np.uint8)
    for x1, y1, x2, y2 in segments:
        cv2.line(image, (round(x1 * 16), round(y1 * 16)), (round(x2 * 16), round(y2 * 16)), (0, 0, 0), 2,
                 cv2.LINE_AA, shift=4)
    big = cv2.resize(image, (round(640 * sx), round(480 * sy)), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(big[:480, :640]), genuine, genuine.scaled(sx, sy).cropped(0, 0, 640, 480)


def test_the_vanishing_points_place_an_off_centre_crop():
    """Cropped at its top-left corner, the enlargement's principal point is far from the centre;
    at the copy's focal the vanishing points put it near the truth, and inside the interval."""
    sx, sy = 1.5, 1.4
    edited, genuine, truth = _enlarged_line_drawing(sx, sy)
    trace = _trace(sx, sy)
    crop = crop_segments(edited, trace)
    assert crop is not None and len(crop.segments) > 20
    assert crop.copy_size == undone_geometry(640, 480, (sx, sy))[0]
    lines = crop_lines(edited, trace)
    assert lines is not None and lines.vanishing_points is not None
    np.testing.assert_array_equal(lines.segments.segments, crop.segments)
    located = locate_principal_point(lines, genuine.fx)
    assert located is not None and located.sigma_x > 0 and located.sigma_y > 0
    _, to_copy = undone_geometry(640, 480, (sx, sy))
    centred = Intrinsics(truth.fx, truth.fy, 319.5, 239.5, 640, 480)
    placed, note = crop_principal_point(centred, lines, np.linalg.inv(to_copy))
    assert note["used"] and (placed.fx, placed.fy) == (truth.fx, truth.fy)

    def error(k: Intrinsics) -> float:
        return max(abs(k.cx - truth.cx) / 320, abs(k.cy - truth.cy) / 240)

    assert error(centred) > 0.35 and error(placed) < error(centred) / 3
    for c, (low, high) in ((placed.cx, note["interval_x"]), (placed.cy, note["interval_y"])):
        assert low <= c <= high
    # the same lines placed at another focal move the answer (restore Case 1 reuses them)
    wider = crop_principal_point(dataclasses.replace(centred, fx=0.8 * truth.fx, fy=0.8 * truth.fy), lines,
                                 np.linalg.inv(to_copy))[0]
    assert (wider.cx, wider.cy) != (placed.cx, placed.cy)
    # a calibration without a focal sigma (NaN) or with a degenerate one keeps the focal fixed
    for sigma in (math.nan, 0.0, -1.0, math.inf):
        assert crop_principal_point(centred, lines, np.linalg.inv(to_copy), focal_sigma=sigma)[0] == placed
    refitted = crop_principal_point(centred, lines, np.linalg.inv(to_copy), focal_sigma=0.2)[0]
    assert math.isfinite(refitted.cx) and math.isfinite(refitted.cy)


def test_staging_finds_the_crop_lines_once_for_a_free_principal_point():
    """``stage_photo`` keeps an enlarged photo's crop lines, Manhattan frame included, found at the
    calibration's seed (the pipeline's workers do it); a simple camera, which has no principal point
    to place, gets none."""
    from wildcam.calibrator import stage_photo
    from wildcam.io import LoadedImage

    sx, sy = 1.5, 1.4
    edited, _, _ = _enlarged_line_drawing(sx, sy)
    photo, trace = LoadedImage(pixels=edited, path=None), _trace(sx, sy)
    work, pixels = stage_photo(photo, "full", trace=trace, seed=3)
    expected = crop_lines(edited, trace, seed=3)
    assert work.crop_lines is not None and expected is not None and work.crop_lines.vanishing_points is not None
    np.testing.assert_array_equal(work.crop_lines.segments.segments, expected.segments.segments)
    assert work.crop_lines.vanishing_points.focal == expected.vanishing_points.focal
    assert pixels.shape[:2] == work.work_size[::-1] != edited.shape[:2]
    assert stage_photo(photo, "simple", trace=trace)[0].crop_lines is None
    assert stage_photo(photo, "full", trace=_trace(sx, None))[0].crop_lines is None  # one axis: no frame


def test_without_lines_or_a_second_axis_the_crop_stays_centred():
    blank = np.full((480, 640, 3), 128, np.uint8)
    assert crop_segments(blank, _trace(1.5, None)) is None  # one axis: the crop's frame is unknown
    crop = crop_segments(blank, _trace(1.5, 1.4))
    assert crop is not None and crop_vanishing_points(crop) is None
    lines = crop_lines(blank, _trace(1.5, 1.4))
    assert lines is not None and lines.vanishing_points is None
    assert locate_principal_point(lines, 500.0) is None
    _, to_copy = undone_geometry(640, 480, (1.5, 1.4))
    k = Intrinsics(750.0, 700.0, 300.0, 250.0, 640, 480)
    placed, note = crop_principal_point(k, lines, np.linalg.inv(to_copy))
    assert not note["used"] and (placed.cx, placed.cy) == pytest.approx((319.5, 239.5))
    assert crop_segments(np.zeros((2, 2, 3), np.uint8), _trace(1.5, 1.4)) is None  # nothing left


def test_a_real_edited_photo_gets_its_crop_placed_inside_the_interval(shipped_weights):
    """The paper's edit of a real photo (tests/data): the calibration shrinks it back on both
    axes, places the principal point by both measurements, inside the crop's interval, and
    reports it in JSON-ready evidence."""
    import json
    from pathlib import Path

    from wildcam.calibrator import Calibrator
    from wildcam.data.augment import random_resize_crop
    from wildcam.io import load_image

    photo = load_image(Path(__file__).parent / "data" / "tum_office.jpg")
    genuine = Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)
    edited, truth, _ = random_resize_crop(photo.pixels, genuine, np.random.default_rng(0))
    result = Calibrator().calibrate(edited, "full")
    trace, note = result.evidence["resampling"], result.evidence["principal_point"]
    assert trace["detected"] and note["used"] and note["vanishing_points"] and note["field"]
    k = result.intrinsics
    for c, (low, high) in ((k.cx, note["interval_x"]), (k.cy, note["interval_y"])):
        assert low <= c <= high and high - low > 10  # an enlargement leaves room for the crop
    assert result.full is not None  # the 4-DoF solve that gave the field's measurement
    json.dumps(result.to_dict())
    # restore Case 1 places the crop again at the original's focal from the calibration's lines
    assert result.crop_lines is not None and result.crop_lines.vanishing_points is not None
    from wildcam.apps.restore import locate_crop_principal_point
    from wildcam.cues.resampling import detect_resampling

    found = detect_resampling(edited)
    reused = locate_crop_principal_point(edited, genuine, found, lines=result.crop_lines)
    assert reused is not None and reused == locate_crop_principal_point(edited, genuine, found)


def test_a_placed_crop_gets_its_focal_fused_again_at_the_placed_point(shipped_weights):
    """Two vanishing points fix the focal only with the principal point: once the crop's is
    placed, the copy's vanishing points are fitted there (not at the copy's centre) and the
    copy's focal fused again; the photo's K keeps the placed point and the trace's aspect."""
    from pathlib import Path

    from wildcam.calibrator import Calibrator, trace_for_calibration
    from wildcam.cues.resampling import detect_resampling
    from wildcam.cues.vanishing import estimate_from_segments, estimate_from_vanishing_points
    from wildcam.data.augment import random_resize_crop
    from wildcam.enlargement import undone_copy
    from wildcam.io import LoadedImage, load_image

    photo = load_image(Path(__file__).parent / "data" / "tum_office.jpg")
    genuine = Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)
    edited, _, _ = random_resize_crop(photo.pixels, genuine, np.random.default_rng(0))
    result = Calibrator(shipped_weights).calibrate(edited, "full")
    evidence = result.evidence
    note = evidence["principal_point"]
    assert note["used"] and "focal_before" in note and "vanishing_points_at_centre" in evidence
    item = LoadedImage(pixels=edited, path=Path("<array>"))
    trace = trace_for_calibration(item, detect_resampling(edited))
    copy, to_photo = undone_copy(item, trace)
    k = result.intrinsics
    assert k.fx / k.fy == pytest.approx(to_photo[0, 0] / to_photo[1, 1], rel=1e-9)  # square pixels in the copy
    at_copy = k.transformed(np.linalg.inv(to_photo), *copy.size)
    vps = estimate_from_vanishing_points(copy.pixels, seed=0)
    again = estimate_from_segments(vps.segments, *copy.size, seed=0, principal_point=(at_copy.cx, at_copy.cy))
    assert evidence["vanishing_points"]["focal"] == pytest.approx(again.focal, rel=1e-9)
    assert evidence["vanishing_points_at_centre"]["focal"] == pytest.approx(vps.focal, rel=1e-9)
    assert again.focal != pytest.approx(vps.focal, rel=1e-3)  # the crop is off centre: the point matters
