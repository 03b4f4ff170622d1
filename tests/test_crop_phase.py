"""The crop offset of an enlarged photo from its interpolation phase (``wildcam.cues.crop_phase``)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.camera import RESIZE_CONVENTIONS, Intrinsics, resize_transform
from wildcam.cues.crop_phase import CropOffsets, crop_offsets, offset_residuals, window_for
from wildcam.cues.crop_position import place_at_points, place_principal_point
from wildcam.cues.resampling import detect_resampling
from wildcam.cues.resampling_signals import axis_lines
from wildcam.data.augment import crop, resize_to, resize_with_convention


def texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A slightly blurred random grey texture, ``(height, width)`` uint8: detail at every phase."""
    noise = (rng.random((height, width)) * 255).astype(np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), 0.8)


def enlarged_crop(image: np.ndarray, enlarged: tuple[int, int], offset: tuple[int, int]) -> np.ndarray:
    """``image`` resized (OpenCV bilinear) to ``enlarged = (width, height)`` and cropped back to its
    own size at ``offset = (x0, y0)``."""
    h, w = image.shape[:2]
    big = cv2.resize(image, enlarged, interpolation=cv2.INTER_LINEAR)
    x0, y0 = offset
    return big[y0:y0 + h, x0:x0 + w]


def test_the_true_offset_is_found_when_no_other_offset_shares_its_phases():
    rng = np.random.default_rng(0)
    image = texture(rng, 96, 200)
    n = 301  # gcd(200, 301) = 1: every offset runs through its own phases
    edited = enlarged_crop(image, (n, 96), (57, 0))
    found = crop_offsets(edited.astype(np.float32), n / 200)
    assert found is not None and found.enlarged_side == n and found.original_side == 200
    assert found.best_offset == 57
    assert found.convention == "half_pixel" and len(found.models) == 1  # no other reading comes near
    assert len(found.best.offsets) == n - 200 + 1 and found.log_likelihood.max() == 0.0
    others = np.delete(found.best.log_likelihood, 57)
    assert others.max() < -3.0  # no other offset comes close
    assert found.residual_ratio > 10.0


@pytest.mark.parametrize("convention", ["half_pixel", "align_corners", "paper_code"])
def test_each_resize_convention_is_read_as_itself(convention):
    """An enlargement made by each convention (in floating point, rounded once) is read with it,
    at the true size and offset, and gives the principal point its map ``T`` gives."""
    rng = np.random.default_rng(8)
    image = texture(rng, 96, 200)
    n, offset = 301, 57
    big, T = resize_with_convention(image, n, 96, convention)
    edited = big[:, offset:offset + 200].astype(np.float32)
    factor = 1.0 / RESIZE_CONVENTIONS[convention].step(200, n)  # what the trace reads
    found = crop_offsets(edited, factor)
    assert found is not None and found.convention == convention
    assert found.enlarged_side == n and found.best_offset == offset
    c0 = 99.5
    best = found.principal_points(c0)[int(np.argmax(found.log_likelihood))]
    assert best == pytest.approx(T[0, 0] * c0 + T[0, 2] - offset, abs=1e-9)


def test_offsets_a_whole_period_apart_cannot_be_told_apart():
    rng = np.random.default_rng(1)
    image = texture(rng, 64, 160)
    n = 240  # gcd(160, 240) = 80: the phases repeat every 3 enlarged pixels
    edited = enlarged_crop(image, (n, 64), (31, 0))
    found = crop_offsets(edited.astype(np.float32), 1.5)
    assert found is not None
    best = np.flatnonzero(found.best.log_likelihood > -1e-6)
    assert 31 in best and np.all(best % 3 == 31 % 3)


def test_the_size_search_corrects_a_factor_read_a_pixel_off():
    rng = np.random.default_rng(2)
    image = texture(rng, 80, 180)
    n = 263
    edited = enlarged_crop(image, (n, 80), (40, 0))
    found = crop_offsets(edited.astype(np.float32), (n + 1) / 180)
    assert found is not None and found.enlarged_side == n and found.best_offset == 40
    assert crop_offsets(edited.astype(np.float32), (n + 3) / 180, size_search=0).enlarged_side == n + 3


def test_no_answer_without_room_to_crop_for_a_narrow_photo_or_for_flat_lines():
    lines = texture(np.random.default_rng(6), 10, 100).astype(np.float32)
    assert crop_offsets(lines, 1.0) is None and crop_offsets(lines, math.nan) is None
    assert crop_offsets(lines, 1.001, size_search=0) is None  # round(100.1) = 100: no room
    assert crop_offsets(lines[:, :20], 1.5) is None
    assert crop_offsets(np.full((10, 100), 7.0, np.float32), 1.5) is None


def test_residuals_are_rounding_at_the_true_pair_and_large_elsewhere():
    rng = np.random.default_rng(3)
    image = texture(rng, 48, 128).astype(np.float64)
    n, offset = 187, 22
    big = cv2.resize(image, (n, 48), interpolation=cv2.INTER_LINEAR)  # float: no rounding at all
    signal = big[:, offset:offset + 128].T
    residual = offset_residuals(signal - signal.mean(), n, 128)
    assert residual[offset] < 1e-3 * np.median(residual)


def test_the_principal_points_are_those_the_edit_gives():
    rng = np.random.default_rng(4)
    image = np.dstack([texture(rng, 120, 160)] * 3)
    truth = Intrinsics(150.0, 150.0, 79.5, 59.5, 160, 120)
    big, big_k, _ = resize_to(image, truth, 229, 171)
    edited, edited_k, _ = crop(big, big_k, 37, 25, 160, 120)  # phases 0.7, 0.4: not the whole photo's grid
    trace = detect_resampling(edited)
    assert trace.x.detected and trace.y.detected
    for axis, true_c, found in ((0, edited_k.cx, trace.x.offsets), (1, edited_k.cy, trace.y.offsets)):
        assert isinstance(found, CropOffsets)
        best = found.principal_points((truth.cx, truth.cy)[axis])[np.argmax(found.log_likelihood)]
        assert best == pytest.approx(true_c, abs=1e-9)
    (cx, cy), _ = place_principal_point(None, trace.scale, (160, 120), (160, 120), (79.5, 59.5),
                                        (trace.x.offsets, trace.y.offsets))
    assert cx == pytest.approx(edited_k.cx, abs=2.0) and cy == pytest.approx(edited_k.cy, abs=2.0)
    # read for another original size, the offsets are not used: the interval's middle
    (cx_other, _), (interval_x, _) = place_principal_point(None, trace.scale, (160, 120), (150, 120), (74.5, 59.5),
                                                           (trace.x.offsets, trace.y.offsets))
    assert cx_other == pytest.approx(sum(interval_x) / 2)


def test_a_measurement_chooses_among_aliases():
    points = np.array([10.0, 110.0, 210.0])
    assert place_at_points(points, np.zeros(3), 190.0, 10.0) == pytest.approx(210.0, abs=0.1)
    assert place_at_points(points, np.array([0.0, -50.0, -50.0]), 190.0, 30.0) == pytest.approx(10.0, abs=1.0)
    assert place_at_points(points, np.zeros(3), 190.0, math.nan) == pytest.approx(110.0)


def test_genuine_and_whole_photo_traces_carry_no_offsets():
    rng = np.random.default_rng(5)
    photo = texture(rng, 200, 260)
    assert detect_resampling(photo).x.offsets is None
    whole = cv2.resize(photo, (390, 300), interpolation=cv2.INTER_LINEAR)  # the whole photo enlarged: no crop
    trace = detect_resampling(whole)
    assert not trace.detected and trace.x.offsets is None
    assert detect_resampling(enlarged_crop(photo, (390, 300), (20, 30)), crop_phase=False).x.offsets is None


@settings(max_examples=20, deadline=None)
@given(side0=st.integers(64, 140), stretch=st.floats(1.1, 1.9), where=st.floats(0.0, 1.0), seed=st.integers(0, 99),
       convention=st.sampled_from(sorted(RESIZE_CONVENTIONS)))
def test_the_true_offset_always_scores_as_well_as_the_best(side0, stretch, where, seed, convention):
    """Every offset, the interval's ends included (the design is not clamped to the original, so
    an end offset, whose first or last column the resize clamped, loses nothing), under every
    convention (``half_pixel`` by OpenCV, the others in floating point): the true reading is kept,
    its true offset fits as well as its best, and it gives the true principal point. Across
    readings the truth may lose to a twin, another convention at the same step whose offset
    samples within a few thousandths of a pixel of the same phases (its principal point a few
    pixels away): 8-bit noise decides between them."""
    rng = np.random.default_rng(seed)
    resize = RESIZE_CONVENTIONS[convention]
    n = resize.resized_side(side0, stretch)
    offset = round(where * (n - side0))
    image = texture(rng, 40, side0)
    if convention == "half_pixel":
        big, T = cv2.resize(image, (n, 40), interpolation=cv2.INTER_LINEAR), resize_transform(n / side0, 1.0)
    else:
        big, T = resize_with_convention(image, n, 40, convention)
    found = crop_offsets(axis_lines(big[:, offset:offset + side0], 1), 1.0 / resize.step(side0, n))
    if side0 < 2 * window_for(side0, n):  # too narrow for the window a small factor needs
        return
    assert found is not None
    true = [m for m in found.models if (m.convention, m.enlarged_side) == (convention, n)]
    assert len(true) == 1
    assert true[0].log_likelihood[offset] > true[0].log_likelihood.max() - 1.0
    truth = T[0, 0] * (side0 - 1) / 2 + T[0, 2] - offset
    assert true[0].principal_points((side0 - 1) / 2, side0)[offset] == pytest.approx(truth, abs=1e-9)


def test_the_calibration_places_an_edited_real_photo_by_its_phase(shipped_weights):
    """The paper's edit of a real photo (tests/data): with the phase the placed principal point
    lies within 0.02 half-sides of the truth across, on three draws where the scene's cues alone
    (``crop_phase=False``, which the placement then reports) left it 0.04-0.09 off in session 43."""
    from pathlib import Path

    from wildcam.calibrator import Calibrator
    from wildcam.data.augment import random_resize_crop
    from wildcam.io import load_image

    photo = load_image(Path(__file__).parent / "data" / "tum_office.jpg")
    genuine = Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)
    calibrator = Calibrator()
    for seed in (0, 2, 5):
        edited, truth, _ = random_resize_crop(photo.pixels, genuine, np.random.default_rng(seed))
        result = calibrator.calibrate(edited, "full")
        assert result.evidence["principal_point"]["crop_phase"] == [True, True]
        assert abs(result.intrinsics.cx - truth.cx) / 320.0 < 0.02
        without = calibrator.calibrate(edited, "full", trace=detect_resampling(edited, crop_phase=False))
        assert without.evidence["principal_point"]["crop_phase"] == [False, False]


@pytest.mark.parametrize("kernel", ["opencv", "pillow"])
def test_a_bicubic_enlargement_is_told_from_a_bilinear_one_and_read_as_bicubic(kernel):
    from PIL import Image

    rng = np.random.default_rng(7)
    image = texture(rng, 80, 200)
    n, offset = 311, 45
    if kernel == "opencv":
        big = cv2.resize(image, (n, 80), interpolation=cv2.INTER_CUBIC)
    else:
        big = np.asarray(Image.fromarray(image).resize((n, 80), Image.BICUBIC))
    edited = big[:, offset:offset + 200].astype(np.float32)
    found = crop_offsets(edited, n / 200)
    assert found is not None and found.kernel == {"opencv": "bicubic", "pillow": "bicubic_a05"}[kernel]
    assert found.enlarged_side == n and found.best_offset == offset
    assert crop_offsets(edited, n / 200, kernel="bilinear").kernel == "bilinear"  # as the other axis asks
    bilinear = enlarged_crop(image, (n, 80), (offset, 0)).astype(np.float32)
    found = crop_offsets(bilinear, n / 200)
    assert found is not None and found.kernel == "bilinear" and found.best_offset == offset
