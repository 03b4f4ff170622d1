"""Refining two photos' focal lengths from their feature matches (two-view self-calibration).

Per-image calibrations are independent, so two photos of one scene get focal errors that do not
agree; to the essential matrix a focal *mismatch* looks like a zoom, and the translation suffers
(see :func:`wildcam.apps.two_view.shared_intrinsics`). The matches themselves constrain the
focal lengths: a fundamental matrix ``F`` has 7 degrees of freedom, an essential matrix 5, so
with known principal points ``F`` generically fixes both focals (Bougnoux 1998), and in the
common near-degenerate configurations (optical axes nearly coplanar, e.g. upright cameras at
one height) it still fixes one combination of them.

:func:`refine_focals` combines the two sources as a posterior over ``(log f1, log f2)``:

* **data:** for each candidate pair, the essential matrix ``E`` that best explains the matches
  under ``(K1, K2)`` gives ``F' = K2^-T E K1^-1``, and the matches' Sampson distances to ``F'``
  are scored with a robust (Cauchy) loss of scale ``sigma_px``; the sum is divided by ``temper``
  (300 by default: errors of the assumed principal point and of lens distortion are shared by
  all matches, so they are not independent evidence; the value was chosen on the Strecha pairs
  of ``bench_pose.py``). This is the profile likelihood of the focals. ``E`` is fitted by
  Gauss-Newton on a quadratic model of the matches' cost about the robust ``F``
  (:func:`_cost_model`, :func:`_best_fundamentals`): the matches pin some directions of ``F``
  and leave others loose, and the fit moves ``F`` along the loose ones. Until session 30 ``E``
  was the nearest essential matrix to ``K2^T F K1`` in the Frobenius norm, which weighs every
  direction alike and so penalised focals that the matches allow (on the 40 Strecha pairs:
  focal error median / 90th percentile 3.2 % / 14.7 % -> 2.1 % / 6.9 %, AUC@20 81.4 -> 83.6);
* **prior:** each image's calibrated focal with its log-space sigma (``Calibration.focal_sigma``
  or the FoV prior's 0.35), independent by default. Optionally a prior on the pair: with
  probability ``same_camera_probability`` the two photos come from one camera (their fields of
  view agree within ``SAME_CAMERA_SIGMA``), otherwise they are unrelated
  (``OTHER_CAMERA_SIGMA``). It is off by default (probability 0). Measured (session 10, with the
  Frobenius data term) with ``bench_pose.py`` (AUC@20 on the Strecha pairs), the former default (0.5 for photos of one
  size, 0.1 otherwise) against 0: pairs of one camera 83.4 vs 83.1; pairs whose second photo
  was zoomed (``--zoom 0.55,0.85``), where it pulls two fields of view together, 76.4 vs 81.0;
  cropped pairs (``--crop 0.6``) 28.6 vs 30.2. With the profile data term (session 30) 0.5 gave
  87.9 on pairs of one camera but 60.7 on the zoomed pairs (the profile is less sure of a
  focal ratio than the projection was), so it stays off. Photos known to share a camera should say so
  (``same_camera``; ``wildcam pose`` also reads it from EXIF).

The search is a log-spaced grid over +-3 prior sigmas, then a zoom around its few best local
minima. With ``same_camera`` the two focals are one unknown. The principal points and each K's
aspect ``fy / fx`` are kept. When a homography explains the matches (a planar scene, a pure
rotation) the matches say nothing about the focals and the given K are returned unchanged.

>>> refined = refine_focals(pts1, pts2, K1, K2, sigma1=0.2, sigma2=0.2)   # doctest: +SKIP
>>> refined.K1.fx, refined.K2.fx                                          # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..camera import Intrinsics

__all__ = ["FocalRefinement", "refine_focals", "fundamental_matrix"]

#: log-space spread of the field-of-view difference of one camera (zoom and rounding) ...
SAME_CAMERA_SIGMA = 0.02
#: ... and of two unrelated cameras
OTHER_CAMERA_SIGMA = 0.5


@dataclass(frozen=True)
class FocalRefinement:
    """The two focal lengths after the matches were taken into account.

    Attributes:
        K1, K2: the refined intrinsics (focals scaled, principal points and aspects kept).
        scale1, scale2: ``f_refined / f_given`` per image.
        sigma1, sigma2: log-space standard deviations of the refined focals (from the posterior's
            spread on the grid).
        n_inliers: matches consistent with the fundamental matrix.
        data_weight: how much the matches narrowed the answer, in ``[0, 1]``: 0 when the
            posterior is the prior, 1 when the prior did not matter.
        skipped: why the focals were left as given (None when they were refined): a homography
            explains the matches as well as the fundamental matrix does (a planar scene or a
            pure rotation, where the matches carry no focal information).
        same_camera_probability: the pair prior's probability of one camera (1 with
            ``same_camera``).
    """

    K1: Intrinsics
    K2: Intrinsics
    scale1: float
    scale2: float
    sigma1: float
    sigma2: float
    n_inliers: int
    data_weight: float
    skipped: str | None = None
    same_camera_probability: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "skipped": self.skipped,
            "scale1": self.scale1,
            "scale2": self.scale2,
            "sigma1": self.sigma1,
            "sigma2": self.sigma2,
            "inliers": self.n_inliers,
            "data_weight": self.data_weight,
            "same_camera_probability": self.same_camera_probability,
        }


def fundamental_matrix(
    pts1: np.ndarray, pts2: np.ndarray, *, threshold_px: float = 1.0, seed: int = 0, max_iters: int = 10000
) -> tuple[np.ndarray, np.ndarray] | None:
    """Robust fundamental matrix of pixel matches (OpenCV USAC MAGSAC++, seeded).

    Returns:
        ``(F (3, 3), inliers (N,) bool)`` with ``x2^T F x1 = 0``, or None when none fits.
    """
    if len(pts1) < 8:
        return None
    params = cv2.UsacParams()
    params.sampler = cv2.SAMPLING_UNIFORM
    params.score = cv2.SCORE_METHOD_MAGSAC
    params.loMethod = cv2.LOCAL_OPTIM_SIGMA
    params.final_polisher = cv2.MAGSAC
    params.confidence = 0.9999
    params.threshold = float(threshold_px)
    params.maxIterations = int(max_iters)
    params.randomGeneratorState = int(seed) & 0xFFFFFFFF
    F, mask = cv2.findFundamentalMat(np.ascontiguousarray(pts1), np.ascontiguousarray(pts2), params)
    if F is None or F.shape != (3, 3) or mask is None:
        return None
    return F.astype(np.float64), mask.ravel() > 0


def _sampson_signed(Fs: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """``(M, N)`` signed Sampson distances (pixels) of homogeneous matches ``(N, 3)`` to ``Fs (M, 3, 3)``."""
    Fx1 = np.einsum("mij,nj->mni", Fs, x1)
    Ftx2 = np.einsum("mji,nj->mni", Fs, x2)
    num = np.einsum("ni,mni->mn", x2, Fx1)
    den = Fx1[..., 0] ** 2 + Fx1[..., 1] ** 2 + Ftx2[..., 0] ** 2 + Ftx2[..., 1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def _sampson_sq(Fs: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """``(M, N)`` squared Sampson distances (pixels^2) of homogeneous matches ``(N, 3)``."""
    return _sampson_signed(Fs, x1, x2) ** 2


@dataclass(frozen=True)
class _CostModel:
    """The matches' robust cost near ``F0`` as a quadratic in ``d = F / <F, F0> - F0`` (the
    fundamental matrix scaled onto the plane tangent to the unit sphere at ``F0``; Sampson
    distances do not change with the scale of ``F``): ``cost ~ const + 2 g.d + d^T H d``.

    Attributes:
        F0: (3, 3) the robust fundamental matrix, unit Frobenius norm.
        H: (9, 9) Gauss-Newton information ``J^T W J`` of the Sampson residuals.
        g: (9,) gradient term ``J^T W r0``.
    """

    F0: np.ndarray
    H: np.ndarray
    g: np.ndarray


def _cost_model(F: np.ndarray, x1: np.ndarray, x2: np.ndarray, sigma_px: float) -> _CostModel:
    """Linearise the matches' signed Sampson residuals ``(N,)`` about ``F`` (central differences
    in its 9 entries) with the Cauchy loss's weights ``1 / (1 + r^2 / sigma_px^2)``."""
    F0 = F / np.linalg.norm(F)
    r0 = _sampson_signed(F0[None], x1, x2)[0]
    step = 1e-6
    deltas = step * np.eye(9).reshape(9, 3, 3)
    J = (_sampson_signed(F0 + deltas, x1, x2) - _sampson_signed(F0 - deltas, x1, x2)).T / (2.0 * step)
    w = 1.0 / (1.0 + (r0 / sigma_px) ** 2)
    return _CostModel(F0, J.T @ (w[:, None] * J), J.T @ (w * r0))


def _rotations(w: np.ndarray) -> np.ndarray:
    """``(M, 3, 3)`` rotation matrices of axis-angle vectors ``w (M, 3)`` (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1)[:, None, None]
    S = np.zeros((len(w), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * S + b * (S @ S)


#: generators of rotations about x, y, z
_GENERATORS = np.array([[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                        [[0, -1, 0], [1, 0, 0], [0, 0, 0]]], dtype=np.float64)
_ESSENTIAL_D = np.diag([1.0, 1.0, 0.0])


def _best_fundamentals(model: _CostModel, K1s: np.ndarray, K2s: np.ndarray, iterations: int = 6) -> np.ndarray:
    """``(M, 3, 3)`` fundamental matrices ``K2^-T E K1^-1`` with, per candidate ``(K1s[m], K2s[m])``
    (each ``(M, 3, 3)``), the essential matrix ``E`` that minimises the quadratic cost model.

    ``E = U diag(1, 1, 0) V^T`` with ``U, V`` rotations, started from the Frobenius projection of
    ``K2^T F0 K1`` and moved by Gauss-Newton steps ``U <- U exp([a]x)``, ``V <- V exp([b]x)`` with
    ``b_z = 0`` (a common rotation about z leaves ``E`` as it is): five degrees of freedom. A step
    that does not lower the cost is halved up to four times, else not taken.
    """
    M = len(K1s)
    K1_inv = np.linalg.inv(K1s)
    K2_inv_t = np.linalg.inv(np.transpose(K2s, (0, 2, 1)))
    U, _, V_t = np.linalg.svd(np.transpose(K2s, (0, 2, 1)) @ model.F0 @ K1s)
    V = np.transpose(V_t, (0, 2, 1))
    U = U * np.sign(np.linalg.det(U))[:, None, None]  # rotations (a sign flip of U or V keeps E up to sign)
    V = V * np.sign(np.linalg.det(V))[:, None, None]
    f0 = model.F0.ravel()

    def tangent(Fs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d, F / <F, F0> flattened, <F, F0>)`` of ``Fs (M, 3, 3)``."""
        flat = Fs.reshape(M, 9)
        dot = flat @ f0
        dot = np.where(np.abs(dot) < 1e-12, 1e-12, dot)
        return flat / dot[:, None] - f0, flat, dot

    def cost(d: np.ndarray) -> np.ndarray:
        return 2.0 * d @ model.g + np.einsum("mi,ij,mj->m", d, model.H, d)

    def fundamentals(U: np.ndarray, V: np.ndarray) -> np.ndarray:
        return K2_inv_t @ (U @ _ESSENTIAL_D @ np.transpose(V, (0, 2, 1))) @ K1_inv

    for _ in range(iterations):
        Vt = np.transpose(V, (0, 2, 1))
        d0, flat, dot = tangent(fundamentals(U, V))
        base = cost(d0)
        # derivatives of F in the five parameters at 0: dE/da_k = U G_k D V^T, dE/db_k = -U D G_k V^T
        dE = [U @ G @ _ESSENTIAL_D @ Vt for G in _GENERATORS] + [-(U @ _ESSENTIAL_D @ G @ Vt) for G in _GENERATORS[:2]]
        dF = np.stack([(K2_inv_t @ e @ K1_inv).reshape(M, 9) for e in dE], axis=2)  # (M, 9, 5)
        # d(F / <F, f0>) = dF / dot - F <dF, f0> / dot^2
        Jd = dF / dot[:, None, None] - flat[:, :, None] * (np.einsum("mik,i->mk", dF, f0) / dot[:, None] ** 2)[:, None]
        JH = np.transpose(Jd, (0, 2, 1)) @ model.H
        A = JH @ Jd
        A = A + (1e-9 * np.trace(A, axis1=1, axis2=2) / 5.0 + 1e-12)[:, None, None] * np.eye(5)  # never singular
        rhs = -(np.transpose(Jd, (0, 2, 1)) @ (model.g + d0 @ model.H)[:, :, None])
        step = np.linalg.solve(A, rhs)[..., 0]
        for _halving in range(5):
            a = step[:, :3]
            b = np.column_stack([step[:, 3:], np.zeros(M)])
            U_new, V_new = U @ _rotations(a), V @ _rotations(b)
            better = cost(tangent(fundamentals(U_new, V_new))[0]) < base
            if better.all():
                break
            step = np.where(better[:, None], step, 0.5 * step)
        U = np.where(better[:, None, None], U_new, U)
        V = np.where(better[:, None, None], V_new, V)
    return fundamentals(U, V)


def _pair_prior(gap: np.ndarray, same: float) -> np.ndarray:
    """Negative log prior of log field-of-view differences ``gap``: one camera with probability
    ``same`` (spread ``SAME_CAMERA_SIGMA``), else two (``OTHER_CAMERA_SIGMA``); 0 at ``gap = 0``."""

    def mixture(g: np.ndarray) -> np.ndarray:
        one = same * np.exp(-0.5 * (g / SAME_CAMERA_SIGMA) ** 2) / SAME_CAMERA_SIGMA
        two = (1.0 - same) * np.exp(-0.5 * (g / OTHER_CAMERA_SIGMA) ** 2) / OTHER_CAMERA_SIGMA
        return one + two

    return -np.log(mixture(gap) / mixture(np.zeros(1)))


def _scaled_K(K: Intrinsics, scale: np.ndarray) -> np.ndarray:
    """``(M, 3, 3)`` copies of ``K`` with both focals multiplied by ``scale (M,)``."""
    out = np.repeat(K.K[None], len(scale), axis=0)
    out[:, 0, 0] *= scale
    out[:, 1, 1] *= scale
    return out


def refine_focals(
    pts1: Any,
    pts2: Any,
    K1: Intrinsics,
    K2: Intrinsics,
    *,
    sigma1: float,
    sigma2: float,
    same_camera: bool = False,
    same_camera_probability: float = 0.0,
    threshold_px: float = 1.0,
    sigma_px: float = 0.5,
    temper: float = 300.0,
    max_points: int = 1000,
    homography_ratio: float = 0.85,
    seed: int = 0,
) -> FocalRefinement | None:
    """Posterior focal lengths of two views given their matches and per-image priors.

    Args:
        pts1, pts2: ``(N, 2)`` matched pixels in image 1 and image 2.
        K1, K2: the per-image calibrations (prior focal, principal point, aspect).
        sigma1, sigma2: their log-space focal standard deviations (e.g. 0.35 for a FoV guess).
        same_camera: the two photos share one focal length (scales are tied and the prior is the
            product of both).
        same_camera_probability: without ``same_camera``, the prior probability that they come
            from one camera (see the module); 0 (default): independent calibrations.
        threshold_px: inlier threshold of the fundamental-matrix RANSAC.
        sigma_px: scale of the robust (Cauchy) Sampson loss in pixels.
        temper: the data log-likelihood is divided by this (the matches are not independent
            evidence about K).
        max_points: at most this many inliers (evenly spaced) enter the score.
        homography_ratio: leave the focals as given (``skipped``) when a homography has at least
            this share of the fundamental matrix's inliers.
        seed: the RANSAC's random state.

    Returns:
        The refinement, or None when no fundamental matrix fits (then keep the given K).
    """
    pts1 = np.asarray(pts1, dtype=np.float64).reshape(-1, 2)
    pts2 = np.asarray(pts2, dtype=np.float64).reshape(-1, 2)
    if pts1.shape != pts2.shape:
        raise ValueError(f"pts1 and pts2 differ in shape: {pts1.shape} vs {pts2.shape}")
    if not (np.isfinite(pts1).all() and np.isfinite(pts2).all()):
        raise ValueError("the matches contain non-finite coordinates")
    for name, s in (("sigma1", sigma1), ("sigma2", sigma2)):
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"{name} must be positive and finite, got {s}")
    if not 0.0 <= same_camera_probability < 1.0:
        raise ValueError(f"same_camera_probability must be in [0, 1), got {same_camera_probability}")
    reported_probability = 1.0 if same_camera else same_camera_probability
    # log field-of-view difference of the given K: log(f1 / L1) - log(f2 / L2), L the long side
    fov_gap = math.log(K1.fx / max(K1.size)) - math.log(K2.fx / max(K2.size))
    fit = fundamental_matrix(pts1, pts2, threshold_px=threshold_px, seed=seed)
    if fit is None:
        return None
    F, inliers = fit
    n_inliers = int(inliers.sum())
    if n_inliers < 8:
        return None
    # point transfer error is 2-D where the epipolar distance is 1-D: a wider threshold for H
    H, h_mask = cv2.findHomography(pts1, pts2, cv2.USAC_MAGSAC, 2.0 * threshold_px, confidence=0.9999, maxIters=10000)
    if H is not None and h_mask is not None and h_mask.sum() >= homography_ratio * n_inliers:
        reason = (f"a homography explains {int(h_mask.sum())} of the {n_inliers} epipolar inliers "
                  "(planar scene or pure rotation)")
        return FocalRefinement(K1, K2, 1.0, 1.0, sigma1, sigma2, n_inliers, 0.0, skipped=reason,
                               same_camera_probability=reported_probability)
    idx = np.flatnonzero(inliers)
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).round().astype(int)]
    x1 = np.column_stack([pts1[idx], np.ones(len(idx))])
    x2 = np.column_stack([pts2[idx], np.ones(len(idx))])
    model = _cost_model(F, x1, x2, sigma_px)

    def neg_log_posterior(u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(data, prior)`` negative log terms of the log-scales ``u1, u2`` (each ``(M,)``)."""
        data = np.empty(len(u1))
        for start in range(0, len(u1), 256):
            part = slice(start, start + 256)
            Fs = _best_fundamentals(model, _scaled_K(K1, np.exp(u1[part])), _scaled_K(K2, np.exp(u2[part])))
            r2 = _sampson_sq(Fs, x1, x2)
            data[part] = np.log1p(r2 / sigma_px**2).sum(axis=1)
        prior = 0.5 * (u1 / sigma1) ** 2 + 0.5 * (u2 / sigma2) ** 2
        if not same_camera and same_camera_probability > 0:
            prior = prior + _pair_prior(fov_gap + u1 - u2, same_camera_probability)
        return data / temper, prior

    # In the shared case the second scale follows the first: K2's focal equals K1's.
    tie = math.log(K1.fx / K2.fx) if same_camera else 0.0
    if same_camera:
        prior_sd = 1.0 / math.hypot(1.0 / sigma1, 1.0 / sigma2)
        centre = (-tie / sigma2**2) * prior_sd**2  # prior mean of u1
        half = min(1.0, 3.0 * prior_sd)
        n = 121
        step1 = step2 = 2.0 * half / (n - 1)
    else:
        half1, half2 = min(1.0, 3.0 * sigma1), min(1.0, 3.0 * sigma2)
        n = 41
        step1, step2 = 2.0 * half1 / (n - 1), 2.0 * half2 / (n - 1)

    def grid(c1: float, c2: float, k: int, d1: float, d2: float) -> tuple[np.ndarray, np.ndarray]:
        """``k`` (tied) or ``k x k`` points spaced ``d1, d2`` about ``(c1, c2)``."""
        a = c1 + d1 * (np.arange(k) - (k - 1) / 2)
        if same_camera:
            return a, a + tie
        b = c2 + d2 * (np.arange(k) - (k - 1) / 2)
        g1, g2 = np.meshgrid(a, b, indexing="ij")
        return g1.ravel(), g2.ravel()

    # coarse grid, then zoom in (x4 per level) around the few best local minima: the data term
    # is a narrow valley along the focal combinations the matches fix
    u1, u2 = grid(centre, centre + tie, n, step1, step2) if same_camera else grid(0.0, 0.0, n, step1, step2)
    data, prior = neg_log_posterior(u1, u2)
    total = data + prior
    area = np.full(len(u1), step1 if same_camera else step1 * step2)
    order = np.argsort(total)
    starts: list[int] = []
    for i in order:
        if all(abs(u1[i] - u1[j]) > 2.5 * step1 or abs(u2[i] - u2[j]) > 2.5 * step2 for j in starts):
            starts.append(int(i))
        if len(starts) == 4:
            break
    k = 9
    for i in starts:
        c1, c2, d1, d2 = u1[i], u2[i], step1 / 2, step2 / 2
        for _level in range(5):
            z1, z2 = grid(c1, c2, k, d1, d2)
            zd, zp = neg_log_posterior(z1, z2)
            zt = zd + zp
            j = int(np.argmin(zt))
            u1, u2, total = np.concatenate([u1, z1]), np.concatenate([u2, z2]), np.concatenate([total, zt])
            area = np.concatenate([area, np.full(len(z1), d1 if same_camera else d1 * d2)])
            c1, c2, d1, d2 = z1[j], z2[j], d1 / 4, d2 / 4
    best = int(np.argmin(total))

    # posterior spread from every evaluated point, weighted by its cell size
    weights = area * np.exp(-(total - total.min()))
    weights /= weights.sum()
    mean1, mean2 = (weights * u1).sum(), (weights * u2).sum()
    sd1 = math.sqrt(max((weights * (u1 - mean1) ** 2).sum(), 0.0)) + 1e-4
    sd2 = math.sqrt(max((weights * (u2 - mean2) ** 2).sum(), 0.0)) + 1e-4
    shrink = sd1 / prior_sd if same_camera else max(sd1 / sigma1, sd2 / sigma2)
    s1, s2 = math.exp(u1[best]), math.exp(u2[best])
    return FocalRefinement(
        K1=Intrinsics(K1.fx * s1, K1.fy * s1, K1.cx, K1.cy, K1.width, K1.height),
        K2=Intrinsics(K2.fx * s2, K2.fy * s2, K2.cx, K2.cy, K2.width, K2.height),
        scale1=s1,
        scale2=s2,
        sigma1=sd1,
        sigma2=sd2,
        n_inliers=n_inliers,
        data_weight=float(min(1.0, max(0.0, 1.0 - shrink))),
        same_camera_probability=reported_probability,
    )
