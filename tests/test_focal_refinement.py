"""Two-view focal refinement: the matches' fundamental matrix combined with per-image priors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wildcam.apps.focal_refinement import refine_focals
from wildcam.camera import Intrinsics


def rotation(axis, degrees: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    return cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(degrees))[0]


def project(K: Intrinsics, X: np.ndarray) -> np.ndarray:
    x = X @ K.K.T
    return x[:, :2] / x[:, 2:]


K1 = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
K2 = Intrinsics(700.0, 700.0, 399.5, 299.5, 800, 600)


def matches(rng, R, t, n=500, noise_px=0.5, planar=False):
    X = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(4, 10, n)])
    if planar:
        X[:, 2] = 6.0 + 0.3 * X[:, 0]
    x1, x2 = project(K1, X), project(K2, X @ R.T + t)
    return x1 + rng.normal(0, noise_px, x1.shape), x2 + rng.normal(0, noise_px, x2.shape)


def guesses(e1: float, e2: float) -> tuple[Intrinsics, Intrinsics]:
    return Intrinsics(K1.fx * e1, K1.fy * e1, K1.cx, K1.cy, 640, 480), Intrinsics(
        K2.fx * e2, K2.fy * e2, K2.cx, K2.cy, 800, 600
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_general_motion_fixes_both_focals(seed):
    rng = np.random.default_rng(seed)
    x1, x2 = matches(rng, rotation([0.3, 1.0, 0.2], 20), np.array([-1.0, 0.2, 0.1]))
    g1, g2 = guesses(1.15, 0.9)
    r = refine_focals(x1, x2, g1, g2, sigma1=0.3, sigma2=0.3, seed=seed)
    assert r is not None and r.skipped is None and r.n_inliers > 450
    assert abs(r.K1.fx / K1.fx - 1) < 0.05 and abs(r.K2.fx / K2.fx - 1) < 0.05  # from 15 % and 10 % off
    assert r.K1.cx == g1.cx and r.K2.cy == g2.cy and r.K1.fy == pytest.approx(r.K1.fx)
    assert r.data_weight > 0.3 and r.sigma1 < 0.3  # the data are tempered (x 1/300): the prior still counts


def test_upright_cameras_fix_the_focal_ratio():
    """Optical axes in one plane (a rotation about y, motion in x-z): the matches fix only a
    combination of the focals; the ratio comes out right and the prior sets the rest."""
    rng = np.random.default_rng(3)
    x1, x2 = matches(rng, rotation([0.0, 1.0, 0.0], 20), np.array([-1.0, 0.0, 0.2]))
    g1, g2 = guesses(1.15, 0.9)
    r = refine_focals(x1, x2, g1, g2, sigma1=0.3, sigma2=0.3)
    assert r is not None and r.skipped is None
    assert r.K1.fx / r.K2.fx == pytest.approx(K1.fx / K2.fx, rel=0.03)


def test_tight_priors_keep_the_given_focals():
    rng = np.random.default_rng(4)
    x1, x2 = matches(rng, rotation([0.3, 1.0, 0.2], 20), np.array([-1.0, 0.2, 0.1]))
    g1, g2 = guesses(1.15, 0.9)
    r = refine_focals(x1, x2, g1, g2, sigma1=1e-3, sigma2=1e-3)
    assert r.scale1 == pytest.approx(1.0, abs=0.004) and r.scale2 == pytest.approx(1.0, abs=0.004)


def test_same_camera_ties_the_focals():
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(-3, 3, 400), rng.uniform(-2, 2, 400), rng.uniform(4, 10, 400)])
    R, t = rotation([0.3, 1.0, 0.2], 20), np.array([-1.0, 0.2, 0.1])
    x1, x2 = project(K1, X), project(K1, X @ R.T + t)
    g1 = Intrinsics(560.0, 560.0, K1.cx, K1.cy, 640, 480)
    g2 = Intrinsics(470.0, 470.0, K1.cx, K1.cy, 640, 480)
    r = refine_focals(x1, x2, g1, g2, sigma1=0.3, sigma2=0.3, same_camera=True)
    assert r.K1.fx == pytest.approx(r.K2.fx) and r.K1.fx == pytest.approx(K1.fx, rel=0.03)


def test_planar_scene_is_left_alone_and_bad_input_raises():
    rng = np.random.default_rng(6)
    x1, x2 = matches(rng, rotation([0.3, 1.0, 0.2], 15), np.array([-1.0, 0.2, 0.1]), planar=True)
    g1, g2 = guesses(1.15, 0.9)
    r = refine_focals(x1, x2, g1, g2, sigma1=0.3, sigma2=0.3)
    assert r is not None and "homography" in r.skipped and (r.K1, r.K2) == (g1, g2)
    assert refine_focals(x1[:5], x2[:5], g1, g2, sigma1=0.3, sigma2=0.3) is None
    with pytest.raises(ValueError, match="sigma1"):
        refine_focals(x1, x2, g1, g2, sigma1=0.0, sigma2=0.3)
    with pytest.raises(ValueError, match="non-finite"):
        refine_focals(np.full_like(x1, np.nan), x2, g1, g2, sigma1=0.3, sigma2=0.3)
    with pytest.raises(ValueError, match="differ in shape"):
        refine_focals(x1, x2[:-1], g1, g2, sigma1=0.3, sigma2=0.3)


def test_pair_prior_is_zero_at_agreement_and_grows_with_the_gap():
    from wildcam.apps.focal_refinement import _pair_prior

    gaps = np.array([0.0, 0.01, 0.05, 0.2, 1.0])
    values = _pair_prior(gaps, 0.5)
    assert values[0] == pytest.approx(0.0) and np.all(np.diff(values) > 0)
    assert np.allclose(_pair_prior(gaps, 1e-12), 0.5 * (gaps / 0.5) ** 2, atol=1e-6)  # two unrelated cameras


def test_a_same_camera_prior_pulls_weakly_matched_photos_together():
    rng = np.random.default_rng(7)
    X = np.column_stack([rng.uniform(-3, 3, 80), rng.uniform(-2, 2, 80), rng.uniform(4, 10, 80)])
    R, t = rotation([0.3, 1.0, 0.2], 20), np.array([-1.0, 0.2, 0.1])
    x1 = project(K1, X) + rng.normal(0, 2.0, (80, 2))
    x2 = project(K1, X @ R.T + t) + rng.normal(0, 2.0, (80, 2))
    g1 = Intrinsics(540.0, 540.0, K1.cx, K1.cy, 640, 480)
    g2 = Intrinsics(480.0, 480.0, K1.cx, K1.cy, 640, 480)
    apart = refine_focals(x1, x2, g1, g2, sigma1=0.15, sigma2=0.15, threshold_px=6.0)  # default: independent
    pulled = refine_focals(x1, x2, g1, g2, sigma1=0.15, sigma2=0.15, same_camera_probability=0.5, threshold_px=6.0)
    gap = lambda r: abs(np.log(r.K1.fx / r.K2.fx))  # noqa: E731
    assert gap(pulled) < 0.5 * gap(apart)
    assert pulled.to_dict()["same_camera_probability"] == 0.5 and apart.same_camera_probability == 0.0
    with pytest.raises(ValueError, match="same_camera_probability"):
        refine_focals(x1, x2, g1, g2, sigma1=0.15, sigma2=0.15, same_camera_probability=1.0)


def test_the_essential_fit_explains_the_matches_at_the_true_focals():
    """At the true K the profile's essential matrix fits the matches about as well as the free
    fundamental matrix does, and better than the Frobenius-nearest essential matrix; exact
    matches are fitted exactly."""
    from wildcam.apps.focal_refinement import _best_fundamentals, _cost_model, _sampson_sq, fundamental_matrix

    rng = np.random.default_rng(8)
    R, t = rotation([0.3, 1.0, 0.2], 20), np.array([-1.0, 0.2, 0.1])
    x1, x2 = matches(rng, R, t, noise_px=0.5)
    F, inliers = fundamental_matrix(x1, x2)
    h1, h2 = (np.column_stack([x[inliers], np.ones(inliers.sum())]) for x in (x1, x2))
    K1s, K2s = K1.K[None], K2.K[None]
    fitted = _best_fundamentals(_cost_model(F, h1, h2, 0.5), K1s, K2s)
    E = K2.K.T @ F @ K1.K
    U, _, Vt = np.linalg.svd(E)
    nearest = np.linalg.inv(K2.K.T) @ U @ np.diag([1.0, 1.0, 0.0]) @ Vt @ np.linalg.inv(K1.K)
    cost = {name: float(np.log1p(_sampson_sq(Fs, h1, h2) / 0.25).sum())
            for name, Fs in (("free", F[None]), ("fitted", fitted), ("nearest", nearest[None]))}
    assert cost["fitted"] < cost["nearest"]
    assert cost["fitted"] - cost["free"] < 0.05 * cost["free"]

    # exact matches: the profile cost is ~0 at the true focals and grows away from them
    exact1, exact2 = matches(np.random.default_rng(9), R, t, noise_px=0.0)
    F, _ = fundamental_matrix(exact1, exact2)
    e1, e2 = (np.column_stack([x, np.ones(len(x))]) for x in (exact1, exact2))
    scales = np.array([(a, b) for a in (0.95, 1.0, 1.05) for b in (0.95, 1.0, 1.05)])
    K1s, K2s = (np.repeat(K.K[None], len(scales), axis=0) for K in (K1, K2))
    K1s[:, :2, :2] *= scales[:, 0, None, None]
    K2s[:, :2, :2] *= scales[:, 1, None, None]
    profile = np.log1p(_sampson_sq(_best_fundamentals(_cost_model(F, e1, e2, 0.5), K1s, K2s), e1, e2) / 0.25).sum(1)
    assert int(np.argmin(profile)) == 4 and profile[4] < 1e-3 and np.delete(profile, 4).min() > 1.0
