"""The vanishing-point geometry's batched pieces against their one-frame forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from wildcam.cues.vp_geometry import (
    _contributions,
    _frame_vps,
    _frames_labels,
    _frames_residual_jacobian,
    _prepare,
    _residual_jacobian,
    _rodrigues,
    _rodrigues_batch,
)


def _random_frames(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` frames: focals ``(B,)`` (normalised units), rotations ``(B, 3, 3)``, principal points ``(B, 2)``."""
    f = np.exp(rng.uniform(np.log(0.5), np.log(3.0), count))
    R = _rodrigues_batch(rng.normal(0.0, 1.0, (count, 3)))
    c = rng.uniform(-0.3, 0.3, (count, 2))
    return f, R, c


def _random_segments(rng: np.random.Generator, count: int):
    """``count`` segments with endpoints in ``[-1, 1]^2`` (the normalised frame)."""
    p1 = rng.uniform(-1.0, 1.0, (count, 2))
    p2 = p1 + rng.normal(0.0, 0.1, (count, 2))
    return _prepare(np.hstack([p1, p2]))


def _signed_residuals(s, lab: np.ndarray, f: float, R: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The residual the Jacobians differentiate, written out: ``q . v / |v_xy - v_z m|`` against
    each segment's labelled VP ``v = K R e_lab``."""
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    v = (K @ R).T[lab]
    u = v[:, :2] - s.mid * v[:, 2:]
    return (s.q * v).sum(axis=1) / np.linalg.norm(u, axis=1)


def test_batched_rotations_are_the_one_by_one_rotations() -> None:
    rng = np.random.default_rng(0)
    w = np.vstack([np.zeros(3), [1e-14, 0.0, 0.0], rng.normal(0.0, 1.5, (20, 3))])
    batch = _rodrigues_batch(w)
    for wb, Rb in zip(w, batch, strict=True):
        np.testing.assert_allclose(Rb, _rodrigues(wb), atol=1e-14)
        np.testing.assert_allclose(Rb @ Rb.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rb) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(4))
def test_frames_labels_are_each_frames_contributions_labels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = _random_segments(rng, 300)
    f, R, c = _random_frames(rng, 5)
    tau = 0.01
    best, inlier = _frames_labels(s, f, R, c, tau)
    assert best.shape == inlier.shape == (300, 5)
    for b in range(5):
        _, labels = _contributions(s, _frame_vps(float(f[b]), R[b], c[b]), tau)
        np.testing.assert_array_equal(np.where(inlier[:, b], best[:, b], -1), labels)
    assert inlier.any()  # the check saw inliers


@pytest.mark.parametrize("seed", range(4))
def test_frames_jacobian_is_the_finite_difference_and_the_one_frame_jacobian(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = _random_segments(rng, 60)
    B = 3
    f, R, c = _random_frames(rng, B)
    lab = rng.integers(0, 3, (60, B))
    r, J = _frames_residual_jacobian(s, lab, f, R, c)
    assert r.shape == (60, B) and J.shape == (60, B, 6)
    h = 1e-6
    for b in range(B):
        one_r, one_J = _residual_jacobian(s, lab[:, b], float(f[b]), R[b], c[b], True)
        np.testing.assert_allclose(r[:, b], one_r, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(J[:, b], one_J, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(r[:, b], _signed_residuals(s, lab[:, b], f[b], R[b], c[b]), rtol=1e-10, atol=1e-12)
        for p in range(6):  # (log f, w_x, w_y, w_z, cx, cy)
            step = np.zeros(6)
            step[p] = h

            def at(d: np.ndarray, b: int = b) -> np.ndarray:
                return _signed_residuals(s, lab[:, b], f[b] * np.exp(d[0]), R[b] @ _rodrigues(d[1:4]), c[b] + d[4:])

            numeric = (at(step) - at(-step)) / (2.0 * h)
            np.testing.assert_allclose(J[:, b, p], numeric, rtol=1e-5, atol=1e-6)
