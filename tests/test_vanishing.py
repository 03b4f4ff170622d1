"""Vanishing-point focal estimator: closed forms, synthetic Manhattan scenes, real photos."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam import Intrinsics
from wildcam.cues.lines import detect_line_segments, segment_lengths
from wildcam.cues.vanishing import (
    VanishingPointOptions,
    detect_vanishing_points,
    estimate_from_segments,
    estimate_from_vanishing_points,
    fit_vanishing_point,
    focal_from_orthogonal_vps,
    orthocentre_and_focal,
    segment_vp_residuals,
)
from wildcam.cues.vp_principal_point import (
    _fit_principal_points,
    _fit_problem,
    camera_roll,
    principal_point_given_focal,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "calibrated"  # as in conftest.py
W, H = 640, 480


# ---------------------------------------------------------------------------- scene helpers
def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-from-world rotation ``R_z(roll) R_x(pitch) R_y(yaw)`` (radians)."""
    cy, sy, cp, sp, cr, sr = (f(a) for a in (yaw, pitch, roll) for f in (math.cos, math.sin))
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return rz @ rx @ ry


def box_scene_segments(
    K: np.ndarray, R: np.ndarray, rng: np.random.Generator, *, n_boxes: int = 8, noise: float = 0.0,
    clutter: int = 0, width: int = W, height: int = H,
) -> np.ndarray:
    """``(N, 4)`` image segments of the edges of random world-axis-aligned boxes in front of a
    camera ``x = K R X`` (edges clipped to the image), plus ``clutter`` random segments."""
    segs = []
    for _ in range(n_boxes):
        centre = R.T @ rng.uniform([-4, -3, 4], [4, 3, 12])
        half = rng.uniform(0.3, 1.5, 3)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half + centre
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(corners[i] != corners[j]) != 1:
                    continue
                pts = corners[i] + np.linspace(0, 1, 400)[:, None] * (corners[j] - corners[i])
                cam = pts @ R.T
                ok = cam[:, 2] > 0.1
                pix = cam @ K.T
                pix = pix[:, :2] / np.where(ok, pix[:, 2], 1.0)[:, None]
                ok &= (pix[:, 0] >= 0) & (pix[:, 0] <= width - 1) & (pix[:, 1] >= 0) & (pix[:, 1] <= height - 1)
                idx = np.flatnonzero(ok)
                if len(idx) < 2:
                    continue
                runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
                run = max(runs, key=len)
                if len(run) >= 2:
                    segs.append([*pix[run[0]], *pix[run[-1]]])
    segs = np.array(segs).reshape(-1, 4)
    segs = segs[segment_lengths(segs) > 15]
    segs = segs + rng.normal(0.0, noise, segs.shape) if noise else segs
    if clutter:
        p = rng.uniform([0, 0], [width, height], (clutter, 2))
        a = rng.uniform(0, math.pi, clutter)
        length = rng.uniform(15, 80, clutter)
        segs = np.vstack([segs, np.hstack([p, p + length[:, None] * np.stack([np.cos(a), np.sin(a)], 1)])])
    return segs


def camera(f: float, cx: float = (W - 1) / 2, cy: float = (H - 1) / 2) -> np.ndarray:
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def vp_angle_deg(a: np.ndarray, b: np.ndarray, K: np.ndarray) -> float:
    """Angle between the 3D directions of two homogeneous pixel VPs."""
    da, db = np.linalg.solve(K, a), np.linalg.solve(K, b)
    c = abs(da @ db) / (np.linalg.norm(da) * np.linalg.norm(db))
    return math.degrees(math.acos(min(1.0, c)))


# ---------------------------------------------------------------------------- closed forms
@settings(max_examples=60, deadline=None)
@given(
    f=st.floats(200.0, 3000.0),
    angles=st.tuples(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), st.floats(-3.1, 3.1)),
    c=st.tuples(st.floats(-200.0, 200.0), st.floats(-200.0, 200.0)),
)
def test_focal_from_two_orthogonal_vps_is_exact(f, angles, c):
    K = camera(f, 320.0 + c[0], 240.0 + c[1])
    R = rotation(*angles)
    v = (K @ R).T  # rows: the VPs of the three world axes
    for i, j in ((0, 1), (0, 2), (1, 2)):
        # both VPs (nearly) at infinity relative to their size: f is undetermined, and the
        # function says so (NaN) below 1e-12; a margin above that, it must be exact
        conditioning = abs(v[i, 2] * v[j, 2]) / (np.linalg.norm(v[i]) * np.linalg.norm(v[j]))
        got = focal_from_orthogonal_vps(v[i] * 3.7, -v[j], K[:2, 2])  # any homogeneous scale
        if conditioning <= 1e-12:
            assert math.isnan(got)
        elif conditioning > 1e-9:
            assert got == pytest.approx(f, rel=1e-6)


def test_focal_from_two_vps_far_away_is_declined():
    """Hypothesis found this: a camera turned by 0.001 and 0.004 rad puts the x and y axes' VPs
    ~2e6 and ~5e5 px away; the pair's focal is then undetermined and reported as NaN (the test's
    old absolute threshold on the VPs' third coordinate called it well conditioned)."""
    K = camera(2003.0, 320.0, 240.0)
    v = (K @ rotation(0.0010267319771566363, 0.00390625, 0.0)).T
    assert math.isnan(focal_from_orthogonal_vps(v[0] * 3.7, -v[1], K[:2, 2]))
    assert focal_from_orthogonal_vps(v[0], v[2], K[:2, 2]) == pytest.approx(2003.0, rel=1e-9)


def test_focal_from_vps_at_infinity_or_obtuse_is_nan():
    c = np.array([320.0, 240.0])
    assert math.isnan(focal_from_orthogonal_vps(np.array([1.0, 0.0, 0.0]), np.array([500.0, 240.0, 1.0]), c))
    # both VPs on the same side of the principal point: f^2 < 0
    assert math.isnan(focal_from_orthogonal_vps(np.array([900.0, 240.0]), np.array([1200.0, 240.0]), c))


@settings(max_examples=40, deadline=None)
@given(
    f=st.floats(200.0, 1500.0),
    angles=st.tuples(st.floats(0.3, 1.2), st.floats(0.3, 1.2), st.floats(-3.1, 3.1)),
    c=st.tuples(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)),
)
def test_orthocentre_recovers_principal_point_and_focal(f, angles, c):
    K = camera(f, 320.0 + c[0], 240.0 + c[1])
    v = (K @ rotation(*angles)).T
    if np.min(np.abs(v[:, 2])) < 0.05:  # keep the triangle finite and well conditioned
        return
    pp, got = orthocentre_and_focal(*v)
    np.testing.assert_allclose(pp, K[:2, 2], atol=1e-6 * f)
    assert got == pytest.approx(f, rel=1e-6)


def test_orthocentre_declines_with_a_vp_at_infinity():
    pp, f = orthocentre_and_focal(np.array([1.0, 0.0, 0.0]), np.array([0.0, 500.0]), np.array([10.0, -300.0]))
    assert np.all(np.isnan(pp)) and math.isnan(f)


def test_fit_vanishing_point_finite_and_at_infinity():
    rng = np.random.default_rng(1)
    vp = np.array([900.0, -150.0])
    starts = rng.uniform(0, 600, (6, 2))
    segs = np.hstack([starts, starts + 0.3 * (vp - starts)])
    v = fit_vanishing_point(segs)
    np.testing.assert_allclose(v[:2] / v[2], vp, rtol=1e-8)
    parallel = np.hstack([starts, starts + np.array([100.0, 50.0])])
    v = fit_vanishing_point(parallel)
    assert abs(v[2]) < 1e-9 and abs(v[0] * 50.0 - v[1] * 100.0) < 1e-9


def test_segment_residuals_handle_infinity_and_vp_inside_segment():
    seg = np.array([[0.0, 0.0, 100.0, 0.0]])
    r = segment_vp_residuals(seg, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [500.0, 0.0, 1.0], [50.0, 0.0, 1.0]]))
    assert r[0, 0] == pytest.approx(0.0, abs=1e-12)  # parallel to a VP at infinity
    assert r[0, 1] == pytest.approx(50.0)  # perpendicular: (L / 2) sin 90
    assert r[0, 2] == pytest.approx(0.0, abs=1e-12)
    assert np.isinf(r[0, 3])  # a VP inside the segment cannot be its vanishing point


# ---------------------------------------------------------------------------- synthetic scenes
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_scene_recovers_exact_vps_and_focal(seed):
    rng = np.random.default_rng(seed)
    f = rng.uniform(350, 1100)
    K, R = camera(f), rotation(rng.uniform(0.3, 0.7), rng.uniform(-0.4, -0.2), rng.uniform(-0.15, 0.15))
    segs = box_scene_segments(K, R, rng)
    res = estimate_from_segments(segs, W, H, seed=0)
    assert res.intrinsics is not None and res.intrinsics.is_simple()
    assert res.focal == pytest.approx(f, rel=1e-4)
    assert res.confidence > 0.7, res.reason
    true_vps = (K @ R).T
    for v in res.vanishing_points:  # each recovered VP is one of the true ones
        assert min(vp_angle_deg(v, t, K) for t in true_vps) < 0.01
    # labels refer to rows of vanishing_points
    r = segment_vp_residuals(res.segments, res.vanishing_points)
    lab = res.labels >= 0
    assert np.all(r[lab, res.labels[lab]] < 2.0 / 320 * W)
    assert res.n_inliers == lab.sum() == len(segs)


def test_noisy_scenes_with_clutter_recover_focal_within_one_percent():
    errors = []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        f = rng.uniform(300, 1200)
        K = camera(f)
        R = rotation(rng.uniform(-0.8, 0.8), rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2))
        res = estimate_from_segments(box_scene_segments(K, R, rng, noise=0.5, clutter=20), W, H, seed=0)
        if res.confidence > 0.5:
            errors.append(abs(res.focal - f) / f)
    assert len(errors) >= 6
    assert np.median(errors) < 0.01
    assert max(errors) < 0.05


def test_rendered_line_drawing_recovers_focal():
    rng = np.random.default_rng(7)
    f = 520.0
    K, R = camera(f), rotation(0.6, -0.3, 0.05)
    segs = box_scene_segments(K, R, rng, n_boxes=10)
    image = np.full((H, W, 3), 255, np.uint8)
    for x1, y1, x2, y2 in segs:
        p1 = (round(x1 * 16), round(y1 * 16))
        p2 = (round(x2 * 16), round(y2 * 16))
        cv2.line(image, p1, p2, (0, 0, 0), 1, cv2.LINE_AA, shift=4)  # sub-pixel end points
    res = estimate_from_vanishing_points(image, seed=0)
    assert res.intrinsics is not None
    assert abs(res.focal - f) / f < 0.02
    assert res.confidence > 0.5, res.reason


def test_fronto_parallel_view_does_not_pretend():
    """Looking straight at a facade: two VPs at infinity, the third at the principal point;
    f is unobservable, so the answer must be declined or carry a low confidence."""
    rng = np.random.default_rng(3)
    K = camera(600.0)
    res = estimate_from_segments(box_scene_segments(K, np.eye(3), rng, noise=0.3), W, H, seed=0)
    assert res.intrinsics is None or res.confidence < 0.3, (res.focal, res.confidence)
    assert res.reason


def test_one_vp_at_infinity_still_gives_focal():
    """Level camera turned about the vertical: the vertical VP is at infinity, the two horizontal
    ones are finite and fix f."""
    rng = np.random.default_rng(4)
    f = 700.0
    K, R = camera(f), rotation(0.7, 0.0, 0.0)
    res = estimate_from_segments(box_scene_segments(K, R, rng, noise=0.3, n_boxes=10), W, H, seed=0)
    assert abs(res.focal - f) / f < 0.02
    assert res.confidence > 0.5
    assert np.min(np.abs(res.vanishing_points[:, 2])) < 1e-6  # reported as a point at infinity


def test_unstructured_images_get_low_confidence():
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    gradient = np.tile(np.linspace(0, 255, W, dtype=np.uint8)[None, :, None], (H, 1, 3))
    blobs = cv2.GaussianBlur(noise, (0, 0), 6)
    for image in (noise, gradient, blobs, np.zeros((H, W), np.uint8)):
        res = estimate_from_vanishing_points(image, seed=0)
        assert res.confidence < 0.2, res
        if res.intrinsics is None:
            assert res.reason and math.isnan(res.focal)
    res = estimate_from_segments(np.zeros((0, 4)), W, H)
    assert res.intrinsics is None and res.n_segments == 0 and "too few" in res.reason


def test_random_segments_get_low_confidence():
    rng = np.random.default_rng(5)
    p = rng.uniform([0, 0], [W, H], (150, 2))
    a = rng.uniform(0, math.pi, 150)
    segs = np.hstack([p, p + rng.uniform(20, 120, (150, 1)) * np.stack([np.cos(a), np.sin(a)], 1)])
    assert estimate_from_segments(segs, W, H, seed=0).confidence < 0.2


def test_seeded_and_pure():
    rng = np.random.default_rng(9)
    K, R = camera(800.0), rotation(0.5, -0.2, 0.1)
    segs = box_scene_segments(K, R, rng, noise=0.5, clutter=30)
    a = estimate_from_segments(segs, W, H, seed=3)
    b = estimate_from_segments(segs.copy(), W, H, seed=3)
    assert a.focal == b.focal and a.confidence == b.confidence
    np.testing.assert_array_equal(a.labels, b.labels)
    state = np.random.get_state()[1].copy()
    estimate_from_segments(segs, W, H, seed=4)
    np.testing.assert_array_equal(np.random.get_state()[1], state)  # global RNG untouched


def test_options_are_validated():
    with pytest.raises(ValueError, match="valid options"):
        estimate_from_segments(np.zeros((0, 4)), W, H, not_an_option=1)
    with pytest.raises(ValueError):
        estimate_from_segments(np.zeros((3, 3)), W, H)
    assert VanishingPointOptions().replace(max_side=320).max_side == 320


def test_detect_vanishing_points_finds_the_scene_vps():
    rng = np.random.default_rng(2)
    K, R = camera(600.0), rotation(0.5, -0.3, 0.1)
    segs = box_scene_segments(K, R, rng, noise=0.3)
    vps, inliers = detect_vanishing_points(segs, W, H, seed=0)
    assert len(vps) >= 3 and len(inliers) == len(vps)
    true_vps = (K @ R).T
    for t in true_vps:
        assert min(vp_angle_deg(v, t, K) for v in vps[:3]) < 0.5


# ---------------------------------------------------------------------------- line segments
def test_segments_are_reported_in_original_pixels():
    """A filled rectangle in a 1600x1200 image: its edges are at y = 299.5 and 899.5 whatever
    the detection scale (pixel (0, 0) is the centre of the top-left pixel)."""
    image = np.zeros((1200, 1600), np.uint8)
    image[300:900, 400:1200] = 255
    segs = detect_line_segments(image)  # detected at 640 x 480
    horizontal = segs[np.abs(segs[:, 1] - segs[:, 3]) < 1]
    ys = np.sort(horizontal[:, [1, 3]].mean(axis=1))
    np.testing.assert_allclose(ys[[0, -1]], [299.5, 899.5], atol=0.3)
    vertical = segs[np.abs(segs[:, 0] - segs[:, 2]) < 1]
    xs = np.sort(vertical[:, [0, 2]].mean(axis=1))
    np.testing.assert_allclose(xs[[0, -1]], [399.5, 1199.5], atol=0.3)


def test_short_and_border_segments_are_dropped():
    image = np.zeros((480, 640), np.uint8)
    image[100:105, 100:110] = 255  # tiny
    image[:, :3] = 255  # image frame (e.g. padding)
    image[200:400, 200:500] = 255
    segs = detect_line_segments(image)
    assert len(segs) == 4
    assert np.all(segment_lengths(segs) > 100)
    assert detect_line_segments(np.zeros((50, 60, 3), np.uint8)).shape == (0, 4)


# ---------------------------------------------------------------------------- real photos
def _real_images(folder: str, count: int) -> list[tuple[np.ndarray, dict]]:
    from PIL import Image, ImageOps

    path = DATA / folder
    if not (path / "manifest.json").exists():
        pytest.skip(f"{path} is absent")
    entries = json.loads((path / "manifest.json").read_text())["images"]
    names = sorted(entries)
    names = [names[i] for i in np.linspace(0, len(names) - 1, count).round().astype(int)]
    out = []
    for name in names:
        with Image.open(path / name) as im:
            out.append((np.asarray(ImageOps.exif_transpose(im).convert("RGB")), entries[name]))
    return out


@pytest.mark.parametrize("folder,count", [("strecha_mvs", 8), ("tum_fr3_long_office", 6), ("eth3d_office", 6)])
def test_real_structured_photos(folder, count):
    errors, confident = [], []
    for image, entry in _real_images(folder, count):
        res = estimate_from_vanishing_points(image, seed=0)
        assert 0.0 <= res.confidence <= 1.0
        if res.intrinsics is None:
            continue
        assert isinstance(res.intrinsics, Intrinsics) and res.intrinsics.size == (entry["width"], entry["height"])
        e = max(abs(res.focal - entry["fx"]) / entry["fx"], abs(res.focal - entry["fy"]) / entry["fy"])
        errors.append(e)
        if res.confidence >= 0.5:
            confident.append(e)
    assert len(errors) >= count - 1
    assert np.median(errors) < 0.15
    if confident:
        assert np.mean(confident) < 0.10


def test_three_finite_vps_give_the_principal_point():
    """Three-point perspective, noise-free: the orthocentre is well determined and reported;
    the centred variant is kept."""
    rng = np.random.default_rng(11)
    f, cx, cy = 450.0, 339.5, 224.5
    K, R = camera(f, cx, cy), rotation(0.6, -0.5, 0.1)
    res = estimate_from_segments(box_scene_segments(K, R, rng, n_boxes=12), W, H, seed=0)
    assert res.intrinsics is not None and res.intrinsics_centred is not None
    assert (res.intrinsics.cx, res.intrinsics.cy) == pytest.approx((cx, cy), abs=0.5)
    assert res.focal == pytest.approx(f, rel=1e-3)
    assert res.intrinsics_centred.is_simple()


# ------------------------------------------------------------- principal point, focal known
@pytest.mark.parametrize("angles", [(0.6, -0.5, 0.1), (0.5, -0.12, 0.05)])
def test_principal_point_given_the_focal_is_exact_on_clean_scenes(angles):
    """An off-centre principal point (a crop's) is recovered at the known focal, also in a
    near two-point perspective, where the free orthocentre is not determined."""
    rng = np.random.default_rng(3)
    f, cx, cy = 520.0, 419.5, 179.5
    K = camera(f, cx, cy)
    res = estimate_from_segments(box_scene_segments(K, rotation(*angles), rng, n_boxes=12), W, H, seed=0)
    pp = principal_point_given_focal(res, f, prior_sigma=1.0)
    assert pp is not None and pp.n_segments > 30
    assert (pp.cx, pp.cy) == pytest.approx((cx, cy), abs=1.0)
    assert max(pp.sigma_x, pp.sigma_y) < 5.0


def test_principal_point_given_the_focal_under_noise_and_clutter():
    """Noisy segments and clutter: far closer to the truth than the centre is, and within a few
    of its reported sigmas."""
    errors, centre_errors = [], []
    for seed in range(4):
        rng = np.random.default_rng(20 + seed)
        f, cx, cy = 480.0, 319.5 + rng.uniform(-120, 120), 239.5 + rng.uniform(-90, 90)
        K = camera(f, cx, cy)
        segs = box_scene_segments(K, rotation(0.7, -0.3 + 0.1 * seed, 0.05), rng, noise=0.7, clutter=60)
        pp = principal_point_given_focal(estimate_from_segments(segs, W, H, seed=0), f)
        assert pp is not None
        errors.append(math.hypot(pp.cx - cx, pp.cy - cy))
        centre_errors.append(math.hypot(319.5 - cx, 239.5 - cy))
        assert abs(pp.cx - cx) < 4 * pp.sigma_x + 2 and abs(pp.cy - cy) < 4 * pp.sigma_y + 2
    assert np.mean(errors) < np.mean(centre_errors) / 3


def test_principal_point_with_an_uncertain_focal_corrects_the_focal():
    """Given a focal 15 % short, a fixed-focal fit bends the principal point to it; with the
    focal's uncertainty (``focal_sigma``), three well-placed vanishing points refit the focal and
    put the point back near the truth. A vanishing focal sigma is the fixed fit."""
    rng = np.random.default_rng(3)
    f, cx, cy = 520.0, 419.5, 179.5
    res = estimate_from_segments(box_scene_segments(camera(f, cx, cy), rotation(0.6, -0.5, 0.1), rng, n_boxes=12),
                                 W, H, seed=0)
    fixed = principal_point_given_focal(res, 0.85 * f, prior_sigma=1.0)
    free = principal_point_given_focal(res, 0.85 * f, prior_sigma=1.0, focal_sigma=0.3)
    assert fixed is not None and free is not None

    def error(pp) -> float:
        return math.hypot(pp.cx - cx, pp.cy - cy)

    assert error(fixed) > 10 and error(free) < 2.0
    assert fixed.focal == pytest.approx(0.85 * f) and free.focal == pytest.approx(f, rel=0.005)
    assert free.sigma_x > 0 and free.sigma_y > 0
    pinned = principal_point_given_focal(res, 0.85 * f, prior_sigma=1.0, focal_sigma=1e-6)
    assert pinned is not None and (pinned.cx, pinned.cy) == pytest.approx((fixed.cx, fixed.cy), abs=0.05)
    with pytest.raises(ValueError, match="focal_sigma"):
        principal_point_given_focal(res, f, focal_sigma=0.0)


@pytest.mark.parametrize("priors", [{}, {"focal_sigma": 0.3}, {"roll_sigma": 0.05}])
def test_principal_point_starts_fitted_together_are_each_fitted_alone(priors):
    """The fit runs its starts as one batch: each start's steps and convergence are its own, so
    the batch gives what each start gives alone, to rounding (a noisy, cluttered scene at a
    focal 15 % short, where the starts settle in different basins). Starts far outside the
    frame are left out: there a near-singular fit amplifies rounding until the rotations part."""
    rng = np.random.default_rng(21)
    K = camera(480.0, 400.0, 180.0)
    segs = box_scene_segments(K, rotation(0.7, -0.2, 0.05), rng, noise=0.7, clutter=60)
    res = estimate_from_segments(segs, W, H, seed=0)
    _, s, f, R, mean, _ = _fit_problem(res, 0.85 * 480.0, None, 0.5)
    starts = np.array([[0.0, 0.0], [0.6, 0.0], [-0.6, 0.3], [0.0, -0.9], [1.2, -0.6]])
    args = (mean, 0.5, VanishingPointOptions().inlier_threshold, 8, priors.get("focal_sigma"), priors.get("roll_sigma"))
    together = _fit_principal_points(s, f, R, starts, *args)
    assert all(fit is not None for fit in together)
    assert len({round(float(fit.c[0]), 3) for fit in together}) >= 4  # not one basin for all
    for start, fit in zip(starts, together, strict=True):
        (alone,) = _fit_principal_points(s, f, R, start[None], *args)
        assert alone is not None
        np.testing.assert_allclose(fit.c, alone.c, atol=1e-12)
        np.testing.assert_allclose(fit.R, alone.R, atol=1e-12)
        np.testing.assert_allclose(fit.sd, alone.sd, rtol=1e-9)
        assert fit.n_inliers == alone.n_inliers
        assert fit.f == pytest.approx(alone.f, rel=1e-12) and fit.noise2 == pytest.approx(alone.noise2, rel=1e-9)


def test_camera_roll_of_a_rotation():
    """The roll is the image-plane lean of the most vertical Manhattan direction, whatever the
    yaw and pitch, and the same for either sign or order of the frame's columns."""
    for yaw, pitch, roll in ((0.0, 0.0, 0.0), (0.7, -0.45, 0.0), (0.3, 0.4, 0.08), (-1.2, -0.2, -0.15)):
        R = rotation(yaw, pitch, roll)
        assert camera_roll(R) == pytest.approx(-roll, abs=1e-9)
        assert camera_roll(-R[:, [2, 0, 1]]) == pytest.approx(-roll, abs=1e-9)


def _two_direction_scene(seed: int, noise: float) -> tuple[np.ndarray, float, float, float]:
    """``(segments, f, cx, cy)``: a level camera pitched by 0.45 rad seeing only the vertical
    and one horizontal direction of its boxes (the other one's edges dropped), an off-centre
    principal point."""
    rng = np.random.default_rng(40 + seed)
    f, cx, cy = 480.0, 319.5 + rng.uniform(-120, 120), 239.5 + rng.uniform(-90, 90)
    K, R = camera(f, cx, cy), rotation(0.05 * seed, -0.45, 0.0)
    segs = box_scene_segments(K, R, rng, n_boxes=10, noise=noise)
    nearest = np.argmin(segment_vp_residuals(segs, (K @ R).T), axis=1)
    return segs[nearest != 0], f, cx, cy


def test_a_roll_prior_places_the_principal_point_of_a_two_direction_scene():
    """With two Manhattan directions the known focal leaves the principal point on a curve; a
    level camera's vertical vanishing point lies straight below (or above) it, so the roll
    prior fixes it: the mean error falls from ~70 px to ~12 px on these scenes (8 seeds). The
    unconstrained third direction no longer breaks the sigma (a singular matrix before)."""
    plain, level = [], []
    for seed in range(8):
        segs, f, cx, cy = _two_direction_scene(seed, 0.5)
        res = estimate_from_segments(segs, W, H, seed=0)
        a = principal_point_given_focal(res, f)
        b = principal_point_given_focal(res, f, roll_sigma=math.radians(2.0))
        assert a is not None and b is not None and math.isfinite(a.sigma_x) and math.isfinite(b.sigma_y)
        plain.append(math.hypot(a.cx - cx, a.cy - cy))
        level.append(math.hypot(b.cx - cx, b.cy - cy))
    assert np.mean(level) < 20.0 and np.mean(level) < np.mean(plain) / 3
    with pytest.raises(ValueError, match="roll_sigma"):
        principal_point_given_focal(res, f, roll_sigma=0.0)


def test_principal_point_prior_and_declines():
    rng = np.random.default_rng(5)
    K = camera(500.0, 380.0, 200.0)
    res = estimate_from_segments(box_scene_segments(K, rotation(0.6, -0.4, 0.1), rng), W, H, seed=0)
    tight = principal_point_given_focal(res, 500.0, prior=(300.0, 260.0), prior_sigma=1e-4)
    assert tight is not None and (tight.cx, tight.cy) == pytest.approx((300.0, 260.0), abs=0.5)
    flat = estimate_from_segments(np.zeros((0, 4)), W, H)
    assert principal_point_given_focal(flat, 500.0) is None
    with pytest.raises(ValueError, match="focal"):
        principal_point_given_focal(res, float("nan"))
    with pytest.raises(ValueError, match="prior_sigma"):
        principal_point_given_focal(res, 500.0, prior_sigma=0.0)


# ------------------------------------------------------------- focal at a given principal point
def test_the_focal_is_fitted_at_a_given_principal_point():
    """A crop's principal point is off its centre: fitted at the centre, two-VP focals are off;
    fitted at the true point (``principal_point``) they are exact, and the answer reports that
    point. The same as shifting the segments so that the point is the centre."""
    rng = np.random.default_rng(21)
    f, cx, cy = 480.0, 420.0, 170.0
    K, R = camera(f, cx, cy), rotation(0.5, -0.3, 0.05)
    segs = box_scene_segments(K, R, rng, n_boxes=10)
    centred = estimate_from_segments(segs, W, H, seed=0, free_principal_point_sigma=0.0)  # no orthocentre
    at_point = estimate_from_segments(segs, W, H, seed=0, principal_point=(cx, cy), free_principal_point_sigma=0.0)
    assert centred.intrinsics is not None and at_point.intrinsics is not None
    assert abs(math.log(centred.focal / f)) > 0.02
    assert at_point.focal == pytest.approx(f, rel=1e-4)
    assert (at_point.intrinsics.cx, at_point.intrinsics.cy) == (cx, cy)
    assert (at_point.intrinsics_centred.cx, at_point.intrinsics_centred.cy) == (cx, cy)
    for v in at_point.vanishing_points:  # the VPs are reported in the image's pixels
        assert min(vp_angle_deg(v, t, K) for t in (K @ R).T) < 0.01
    shift = np.tile([(W - 1) / 2 - cx, (H - 1) / 2 - cy], 2)
    shifted = estimate_from_segments(segs + shift, W, H, seed=0, free_principal_point_sigma=0.0)
    assert shifted.focal == pytest.approx(at_point.focal, rel=1e-9)
    assert shifted.confidence == pytest.approx(at_point.confidence, rel=1e-9)
    with pytest.raises(ValueError, match="finite"):
        estimate_from_segments(segs, W, H, principal_point=(math.nan, 0.0))
