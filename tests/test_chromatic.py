"""The principal point from lateral chromatic aberration (``wildcam.cues.chromatic``): synthetic
photos whose red and blue images are green's scaled about a known centre, and real photos."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.cues.chromatic import block_shifts, cancellation, chromatic_centre, fit_radial_shift
from wildcam.cues.crop_position import LocatedPrincipalPoint, with_field_centre
from wildcam.io import load_image

STRECHA = Path(__file__).resolve().parents[2] / "shared" / "data" / "calibrated" / "strecha_mvs"


def scene(width: int, height: int, seed: int) -> np.ndarray:
    """``(H, W)`` float32 grey scene of sharp-edged shapes (values 30-220, no clipping)."""
    rng = np.random.default_rng(seed)
    image = np.full((height, width), 120.0, np.float32)
    for _ in range(int(width * height / 900)):
        x, y = rng.uniform(0, width), rng.uniform(0, height)
        size = rng.uniform(4, 40)
        value = float(rng.uniform(30, 220))
        if rng.random() < 0.5:
            cv2.circle(image, (int(x), int(y)), int(size), value, -1, lineType=cv2.LINE_AA)
        else:
            angle = float(rng.uniform(0, 180))
            box = cv2.boxPoints(((x, y), (size * 2, size), angle))
            cv2.fillPoly(image, [box.astype(np.int32)], value, lineType=cv2.LINE_AA)
    return cv2.GaussianBlur(image, (0, 0), 0.7)


def aberrated(grey: np.ndarray, centre: tuple[float, float], alpha_red: float, alpha_blue: float,
              offset: tuple[float, float] = (0.0, 0.0), noise: float = 0.5, seed: int = 0) -> np.ndarray:
    """RGB uint8: green is ``grey``; red at ``p`` shows green at ``p + alpha_red (p - c) + offset``,
    blue at ``p + alpha_blue (p - c) - offset``."""
    h, w = grey.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    channels = []
    for alpha, sign in ((alpha_red, 1.0), (0.0, 0.0), (alpha_blue, -1.0)):
        map_x = xs + alpha * (xs - centre[0]) + sign * offset[0]
        map_y = ys + alpha * (ys - centre[1]) + sign * offset[1]
        channels.append(cv2.remap(grey, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_CUBIC,
                                  borderMode=cv2.BORDER_REFLECT))
    rgb = np.stack(channels, axis=2) + np.random.default_rng(seed).normal(0.0, noise, (h, w, 3))
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


def test_the_centre_and_the_scales_are_recovered():
    grey = scene(640, 480, seed=1)
    photo = aberrated(grey, (250.0, 300.0), -8e-4, -4e-4)
    found = chromatic_centre(photo)
    assert found is not None
    assert abs(found.cx - 250.0) < 8 and abs(found.cy - 300.0) < 8
    # the scales come out up to a third too large (central differences soften a sharp edge's
    # gradient, which lengthens every block's shift alike); the centre is their ratio
    assert found.alpha_red == pytest.approx(-8e-4, rel=0.4)
    assert found.alpha_blue == pytest.approx(-4e-4, rel=0.4)
    assert abs(found.cx - 250.0) < 3 * found.sigma_x and abs(found.cy - 300.0) < 3 * found.sigma_y


def test_red_and_blue_scaled_in_opposite_directions_give_no_answer():
    # the Kinect-type webcams' pattern, whose centres were all wrong: the sum the centre rests on
    # is a small difference of two large scales
    grey = scene(640, 480, seed=1)
    assert chromatic_centre(aberrated(grey, (250.0, 300.0), -8e-4, 4e-4)) is None  # 2/3 cancels
    assert chromatic_centre(aberrated(grey, (250.0, 300.0), -8e-4, 0.0)) is not None  # blue neutral
    assert cancellation(-8e-4, 4e-4) == pytest.approx(2 / 3)
    assert cancellation(-8e-4, -4e-4) == cancellation(0.0, 0.0) == 0.0
    assert cancellation(3e-4, -3e-4) == pytest.approx(1.0)


def test_opposite_constant_shifts_do_not_move_the_centre():
    grey = scene(640, 480, seed=2)
    plain = chromatic_centre(aberrated(grey, (330.0, 220.0), -6e-4, -3e-4))
    shifted = chromatic_centre(aberrated(grey, (330.0, 220.0), -6e-4, -3e-4, offset=(0.15, -0.1)))
    assert plain is not None and shifted is not None
    assert abs(shifted.cx - plain.cx) < plain.sigma_x / 2 and abs(shifted.cy - plain.cy) < plain.sigma_y / 2
    assert shifted.offset == pytest.approx((0.15, -0.1), rel=0.4)


def test_a_crop_moves_the_centre_with_it():
    grey = scene(800, 600, seed=3)
    photo = aberrated(grey, (410.0, 290.0), -7e-4, -2e-4)
    whole = chromatic_centre(photo)
    crop = chromatic_centre(photo[100:500, 150:750])
    assert whole is not None and crop is not None
    assert crop.cx == pytest.approx(whole.cx - 150, abs=8)
    assert crop.cy == pytest.approx(whole.cy - 100, abs=8)


@settings(max_examples=8, deadline=None)
@given(st.floats(0.25, 0.75), st.floats(0.25, 0.75), st.floats(4e-4, 1.2e-3), st.sampled_from([-1.0, 1.0]),
       st.floats(-0.5, 1.0))
def test_recovery_over_centres_and_scales(u, v, magnitude, sign, blue_ratio):
    w, h = 480, 360
    centre = (u * w, v * h)
    photo = aberrated(scene(w, h, seed=4), centre, sign * magnitude, sign * magnitude * blue_ratio)
    found = chromatic_centre(photo)
    if blue_ratio < -0.35:  # opposite scales, over half of them cancelling: never an answer
        assert found is None
        return
    if found is None:  # near the opposite-scale rule, or alpha_r + alpha_b within noise of 0
        assert blue_ratio < 0 or abs(1 + blue_ratio) * magnitude < 4e-4
        return
    assert max(abs(found.cx - centre[0]) / (w / 2), abs(found.cy - centre[1]) / (h / 2)) < 0.1


def test_no_aberration_no_answer():
    grey = scene(640, 480, seed=5)
    ys, _ = np.mgrid[0:480, 0:640]
    tinted = np.stack([grey * 0.9 + 10, grey, grey * 0.8 + 20], axis=2) + (ys[..., None] > 240) * 5.0
    rng = np.random.default_rng(0)
    photo = np.clip(tinted + rng.normal(0, 0.5, tinted.shape), 0, 255).astype(np.uint8)
    assert chromatic_centre(photo) is None


@pytest.mark.parametrize("pixels", [
    np.zeros((0, 0, 3), np.uint8),
    np.zeros((20, 30, 3), np.uint8),
    np.full((200, 300, 3), 128, np.uint8),
    np.zeros((200, 300), np.uint8),
    np.repeat(scene(320, 240, seed=6)[..., None], 3, axis=2).astype(np.uint8),  # monochrome
])
def test_degenerate_photos_give_no_answer(pixels):
    assert chromatic_centre(pixels) is None


def test_the_radial_fit_is_exact_on_clean_shifts():
    rng = np.random.default_rng(7)
    centres = rng.uniform(0, 1000, (200, 2))
    alpha, c = 5e-4, np.array([420.0, 610.0])
    shifts = alpha * (centres - c) + np.array([0.02, -0.01])
    information = np.repeat(np.eye(2)[None] * 1e4, 200, axis=0)
    fit = fit_radial_shift(centres, shifts, information, (500.0, 500.0))
    assert fit is not None
    a, bx, by = fit.parameters
    assert a == pytest.approx(alpha, rel=1e-6)
    assert (bx, by) == pytest.approx((alpha * (500 - 420) + 0.02, alpha * (500 - 610) - 0.01), abs=1e-8)


def test_block_shifts_see_a_uniform_shift():
    grey = scene(320, 240, seed=8)
    shifted = aberrated(grey, (0.0, 0.0), 0.0, 0.0, offset=(0.3, -0.2), noise=0.0)
    centres, shifts, information = block_shifts(shifted[..., 0].astype(np.float32), shifted[..., 1].astype(np.float32))
    assert len(centres) > 20
    weights = information[:, [0, 1], [0, 1]]
    mean = (shifts * weights).sum(axis=0) / weights.sum(axis=0)
    assert mean == pytest.approx((0.3, -0.2), rel=0.4)


def test_the_measurement_joins_the_others_by_inverse_variance():
    class Centre:  # duck-typed: what with_field_centre reads
        cx, cy, sigma_x, sigma_y = 100.0, 50.0, 10.0, 20.0

    located = LocatedPrincipalPoint(120.0, 70.0, 10.0, 20.0)
    combined = with_field_centre(located, None, (640, 480), Centre())
    assert combined is not None
    assert (combined.cx, combined.cy) == pytest.approx((110.0, 60.0))
    assert combined.sigma_x == pytest.approx(10 / math.sqrt(2))
    alone = with_field_centre(None, None, (640, 480), Centre())
    assert alone is not None and (alone.cx, alone.sigma_y) == (100.0, 20.0)


@pytest.mark.skipif(not STRECHA.is_dir(), reason="needs ../shared/data")
def test_a_real_dslr_photo_shows_its_principal_point():
    manifest = json.loads((STRECHA / "manifest.json").read_text())["images"]
    name = sorted(manifest)[0]
    truth = manifest[name]
    photo = load_image(STRECHA / name).pixels
    found = chromatic_centre(photo)
    assert found is not None
    w, h = truth["width"], truth["height"]
    assert max(2 * abs(found.cx - truth["cx"]) / w, 2 * abs(found.cy - truth["cy"]) / h) < 0.15
    crop = chromatic_centre(photo[200:, 300:])  # a crop moves it: the cue follows the optics, not the frame
    assert crop is not None
    errors = (2 * abs(crop.cx - (truth["cx"] - 300)) / (w - 300), 2 * abs(crop.cy - (truth["cy"] - 200)) / (h - 200))
    assert max(errors) < 0.2


def test_an_enlarged_crop_is_placed_by_its_aberration_alone():
    """The paper's edit of a photo with lateral chromatic aberration, its Manhattan frame left out:
    the calibration's staging keeps the photo's chromatic centre, and the crop's principal point
    is placed by it (inside the interval the crop allows), where without it the crop stays
    centred."""
    from wildcam.calibrator import stage_photo
    from wildcam.camera import Intrinsics
    from wildcam.crop_placement import crop_principal_point
    from wildcam.cues.crop_position import crop_lines
    from wildcam.cues.resampling import AxisTrace, ResamplingTrace, undone_geometry
    from wildcam.io import LoadedImage

    w, h, sx, sy = 640, 480, 1.5, 1.4
    original = aberrated(scene(w, h, seed=9), ((w - 1) / 2, (h - 1) / 2), -9e-4, -4e-4, noise=0.3)
    big = cv2.resize(original, (round(w * sx), round(h * sy)), interpolation=cv2.INTER_LINEAR)
    x0, y0 = 40, 150  # the crop: the principal point moves to (c + 0.5) s - 0.5 - offset
    edited = np.ascontiguousarray(big[y0:y0 + h, x0:x0 + w])
    truth = ((w / 2) * big.shape[1] / w - 0.5 - x0, (h / 2) * big.shape[0] / h - 0.5 - y0)
    trace = ResamplingTrace(AxisTrace(big.shape[1] / w, 40.0, True), AxisTrace(big.shape[0] / h, 40.0, True))
    work, _ = stage_photo(LoadedImage(pixels=edited, path=None), "full", trace=trace)
    assert work.chromatic is not None
    assert abs(work.chromatic.cx - truth[0]) < 3 * work.chromatic.sigma_x
    assert abs(work.chromatic.cy - truth[1]) < 3 * work.chromatic.sigma_y
    lines = crop_lines(edited, trace)
    assert lines is not None
    lines = dataclasses.replace(lines, vanishing_points=None)  # as a scene without a Manhattan frame
    _, to_copy = undone_geometry(w, h, trace.scale)
    k = Intrinsics(700.0 * sx, 700.0 * sy, (w - 1) / 2, (h - 1) / 2, w, h)
    centred, note = crop_principal_point(k, lines, np.linalg.inv(to_copy))
    assert not note["used"]
    placed, note = crop_principal_point(k, lines, np.linalg.inv(to_copy), chromatic=work.chromatic)
    assert note["used"] and note["chromatic"]["blocks"][0] > 0
    assert abs(placed.cx - truth[0]) < abs(centred.cx - truth[0]) - 20
    assert abs(placed.cy - truth[1]) < abs(centred.cy - truth[1]) - 20
    for c, (low, high) in ((placed.cx, note["interval_x"]), (placed.cy, note["interval_y"])):
        assert low <= c <= high


def test_camera_full_merges_the_chromatic_centre_into_an_unplaced_principal_point():
    """A crop without an enlargement (no resampling trace): with ``camera="full"`` staging
    measures the chromatic centre and the 4-DoF answer's principal point is drawn towards it;
    the default camera does not pay for it."""
    from wildcam.calibrator import Calibration, stage_photo
    from wildcam.camera import Intrinsics
    from wildcam.crop_placement import with_chromatic_centre
    from wildcam.io import LoadedImage

    w, h = 800, 600
    original = aberrated(scene(w, h, seed=10), ((w - 1) / 2, (h - 1) / 2), -9e-4, -3e-4, noise=0.3)
    crop = LoadedImage(pixels=np.ascontiguousarray(original[120:, 200:]), path=None)  # 600 x 480
    truth = ((w - 1) / 2 - 200, (h - 1) / 2 - 120)
    work, _ = stage_photo(crop, "full", undo_resampling=False)
    assert work.chromatic is not None and work.to_photo is None
    assert stage_photo(crop, "auto", undo_resampling=False)[0].chromatic is None
    assert stage_photo(crop, "full", method="field", undo_resampling=False)[0].chromatic is None
    centred = Intrinsics(500.0, 500.0, 299.5, 239.5, 600, 480)
    result = Calibration(centred, "full", "full", 0.5, None, None, None, None, "fused")
    merged = with_chromatic_centre(result, work.chromatic)
    for before, after, true in ((centred.cx, merged.intrinsics.cx, truth[0]),
                                (centred.cy, merged.intrinsics.cy, truth[1])):
        assert abs(after - true) < abs(before - true) - 20
    note = merged.evidence["principal_point"]
    assert note["used"] and note["before"] == [299.5, 239.5] and merged.chromatic is work.chromatic
    assert (merged.intrinsics.fx, merged.intrinsics.fy) == (500.0, 500.0)


def test_the_calibrator_reports_the_merge(shipped_weights):
    from wildcam.calibrator import Calibrator

    w, h = 800, 600
    original = aberrated(scene(w, h, seed=11), ((w - 1) / 2, (h - 1) / 2), -9e-4, -3e-4, noise=0.3)
    crop = np.ascontiguousarray(original[120:, 200:])
    result = Calibrator().calibrate(crop, "full", undo_resampling=False)
    assert result.camera_model == "full"
    note = result.evidence["principal_point"]
    assert note["used"] and note["chromatic"]["blocks"][0] > 0 and result.chromatic is not None
    json.dumps(result.to_dict())
