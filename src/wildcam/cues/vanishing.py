"""Focal length from vanishing points under the Manhattan-world assumption (training-free).

Pipeline (:func:`estimate_from_vanishing_points`):

1. line segments (:func:`wildcam.cues.lines.detect_line_segments`), in original pixels;
2. candidate vanishing points (VPs) by sequential RANSAC over segment pairs, each refined by
   least squares (:func:`fit_vanishing_point`);
3. Manhattan-frame hypotheses ``(f, R)``: every pair of candidate VPs gives, with a centred
   principal point ``c``, the closed form ``f^2 = -(v1 - c) . (v2 - c)``
   (:func:`focal_from_orthogonal_vps`) when both are finite, and a sweep of focal lengths
   (the pair made orthonormal) that also covers VPs at infinity and third directions too weak
   to be candidates; each hypothesis is scored on the segments against its three VPs;
4. the best distinct hypotheses are refined by robust Gauss-Newton (Tukey IRLS) over
   ``(log f, rotation)`` on the segment residuals; the Jacobian gives the standard deviation of
   ``f``, its sensitivity to the (assumed) principal point, which directions ``f`` rests on,
   and whether a free principal point (the orthocentre of the VP triangle,
   :func:`orthocentre_and_focal`) is well determined, in which case it is refined too;
5. a confidence in ``[0, 1]``: the product of a conditioning term (the chance, for a Gaussian
   error of that standard deviation, that ``f`` is within ``focal_tolerance``), the support of
   the weakest direction ``f`` rests on, the share of segment length explained and the
   agreement with competing local optima (see :class:`VanishingPointOptions`).

Consistency of a segment with a VP ``v`` (homogeneous, so VPs at infinity need no special
case) is the distance in pixels of the segment's endpoint from the line joining its midpoint
to ``v`` (Tardif 2009), i.e. ``(L / 2) sin(angle)``; a VP inside a segment's span is
inconsistent with it.

Example: segments pointing at the three VPs of a camera with ``f = 500`` px.

>>> R = np.array([[0.8, 0.0, 0.6], [-0.36, 0.8, 0.48], [-0.48, -0.6, 0.64]])  # camera <- world
>>> vps = (np.array([[500.0, 0, 319.5], [0, 500, 239.5], [0, 0, 1]]) @ R).T
>>> starts = np.random.default_rng(0).uniform([0, 0], [640, 480], (30, 2))
>>> ends = [p + 0.15 * (v[:2] / v[2] - p) for p, v in zip(starts, np.repeat(vps, 10, axis=0))]
>>> res = estimate_from_segments(np.hstack([starts, ends]), 640, 480)
>>> round(res.focal, 3), res.n_inliers, res.confidence > 0.5
(500.0, 30, True)

Coordinates: pixels follow :mod:`wildcam.camera`. Internally everything is computed in a
normalised frame ``p_n = (p - c0) / S`` with ``c0 = ((W - 1) / 2, (H - 1) / 2)`` and
``S = max(W, H) / 2``, so homogeneous vectors are well scaled. The geometry the steps share
(closed forms, segment residuals, that frame, a Manhattan frame's scores and Jacobians) is in
:mod:`wildcam.cues.vp_geometry`; the principal point that makes a Manhattan frame orthogonal at a
known focal is in :mod:`wildcam.cues.vp_principal_point`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import Intrinsics
from .lines import detect_line_segments
from .vp_geometry import (  # the public closed forms are re-exported; the rest is internal to cues
    _contributions,
    _fit_vp,
    _frame_vps,
    _Normaliser,
    _prepare,
    _residual_jacobian,
    _residuals,
    _rodrigues,
    _score,
    _score_batch,
    _Segments,
    _take,
    _unit,
    _unit_rows,
    fit_vanishing_point,
    focal_from_orthogonal_vps,
    orthocentre_and_focal,
    segment_vp_residuals,
)

__all__ = [
    "VanishingPointOptions",
    "VanishingPointResult",
    "estimate_from_vanishing_points",
    "estimate_from_segments",
    "detect_vanishing_points",
    "fit_vanishing_point",
    "segment_vp_residuals",
    "focal_from_orthogonal_vps",
    "orthocentre_and_focal",
]


# ---------------------------------------------------------------------------- options / result
@dataclass(frozen=True)
class VanishingPointOptions:
    """Settings of :func:`estimate_from_vanishing_points`; all have principled defaults.

    Attributes:
        max_side: long side (pixels) of the grey image the segments are detected on.
        min_length: shortest segment kept, as a fraction of the image diagonal.
        border: segments hugging an image edge within this fraction of the long side are
            dropped (frames of padded or undistorted images).
        max_segments: only the longest this many segments are used.
        inlier_threshold: endpoint-to-VP-line distance (fraction of the image's long side) up
            to which a segment supports a VP; ``1/320`` is 2 px at a 640-px long side, about
            three times LSD's localisation noise.
        ransac_iterations: segment pairs drawn per candidate VP.
        max_candidates: candidate VPs found by sequential RANSAC.
        min_support: fewest segments a candidate VP needs.
        min_segments: fewer usable segments than this and the estimator declines.
        fov_range: plausible field of view across the image's long side, degrees.
        focal_sweep: focal lengths tried per pair of candidate VPs besides the closed form.
        refine_top: hypotheses refined by Gauss-Newton (the best is kept, the others are
            competitors for the agreement term of the confidence).
        principal_point_sigma: prior spread of a real camera's principal point about the image
            centre (fraction of the long side); how far it could move ``f`` enters the
            confidence.
        noise_inflation: factor on the Gauss-Newton standard deviation of ``f`` (segments of
            one edge are not independent; real scenes are not exactly Manhattan).
        focal_tolerance: relative focal error deemed acceptable: that term of the confidence is
            the probability, for a Gaussian error of the estimated sigma, of staying within it.
        support_scale: a direction ``f`` depends on, supported by ``n`` segments, contributes
            ``1 - exp(-n / support_scale)`` to the confidence (clutter aligns by chance with a
            few segments per VP).
        min_explained_share: below this share of the segments' length explained by the frame,
            the confidence is scaled down proportionally (clutter, non-Manhattan scenes).
        decisive_share: a competing frame is ignored when, over the segments the two score
            differently, the best one's net advantage is at least this share of the total.
        free_principal_point_sigma: the orthocentre (free principal point) is reported when its
            inflated standard deviation is below this fraction of the long side.
    """

    max_side: int = 640
    min_length: float = 0.025
    border: float = 0.015
    max_segments: int = 400
    inlier_threshold: float = 1.0 / 320.0
    ransac_iterations: int = 128
    max_candidates: int = 6
    min_support: int = 4
    min_segments: int = 12
    fov_range: tuple[float, float] = (12.0, 140.0)
    refine_top: int = 3
    focal_sweep: int = 12
    principal_point_sigma: float = 0.02
    noise_inflation: float = 3.0
    focal_tolerance: float = 0.05
    support_scale: float = 10.0
    min_explained_share: float = 0.3
    decisive_share: float = 0.5
    free_principal_point_sigma: float = 0.01

    def replace(self, **overrides: object) -> VanishingPointOptions:
        """Copy with some fields changed; an unknown name raises ``ValueError``."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown}; valid options are {sorted(names)}")
        return dataclasses.replace(self, **overrides)


@dataclass(frozen=True)
class VanishingPointResult:
    """Outcome of :func:`estimate_from_vanishing_points`.

    Attributes:
        intrinsics: square-pixel camera (``fx = fy = focal``); principal point centred (or where
            :func:`estimate_from_segments` was given one) unless a well-conditioned three-VP
            orthocentre was found. ``None`` when the method declines.
        focal: focal length in pixels (``nan`` when declined).
        confidence: in ``[0, 1]``; low when the scene gives no usable Manhattan structure.
        vanishing_points: ``(k, 3)`` homogeneous pixel coordinates of the Manhattan VPs (rows,
            unit norm; ``(x, y, w)`` is the pixel ``(x / w, y / w)``, ``w = 0`` at infinity),
            most supported first; ``(0, 3)`` when declined.
        n_segments: segments used.
        n_inliers: segments explained by the three Manhattan directions.
        reason: why it declined or why the confidence is low; ``""`` otherwise.
        intrinsics_centred: the estimate of the centred model (at the given principal point, if
            any; the same as ``intrinsics`` unless the orthocentre was used; its focal may then
            differ slightly).
        rotation: ``(3, 3)`` camera-from-Manhattan rotation of the centred model, columns are
            the directions of ``vanishing_points`` (``None`` when declined).
        focal_rel_sigma: estimated relative standard deviation of ``focal`` (noise and
            principal-point sensitivity together).
        labels: ``(n_segments,)`` int, the Manhattan direction of each segment or ``-1``.
        segments: ``(n_segments, 4)`` the segments used, pixels.
        confidence_terms: the factors of ``confidence`` (``conditioning``, ``support``,
            ``share``, ``agreement``) and what they came from (``sigma_noise`` and
            ``sigma_principal_point``: relative sigmas of ``f``; ``support_segments``;
            ``explained_share``; ``rival_focal``: pixels, nan without a rival).
    """

    intrinsics: Intrinsics | None
    focal: float
    confidence: float
    vanishing_points: np.ndarray
    n_segments: int
    n_inliers: int
    reason: str = ""
    intrinsics_centred: Intrinsics | None = None
    rotation: np.ndarray | None = None
    focal_rel_sigma: float = math.inf
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    confidence_terms: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------- candidate VPs
def _sequential_ransac(
    s: _Segments, tau: float, rng: np.random.Generator, opts: VanishingPointOptions
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Candidate VPs ``[(v (3,), inlier indices), ...]`` in the normalised frame."""
    n = len(s.length)
    active = np.ones(n, dtype=bool)
    found: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(opts.max_candidates):
        idx = np.flatnonzero(active)
        if len(idx) < max(2, opts.min_support):
            break
        p = s.length[idx] / s.length[idx].sum()
        a = rng.choice(idx, opts.ransac_iterations, p=p)
        b = rng.choice(idx, opts.ransac_iterations, p=p)
        vps = np.cross(s.line[a], s.line[b])
        norm = np.linalg.norm(vps, axis=1)
        ok = (a != b) & (norm > 1e-6)  # the two lines must differ
        if not ok.any():
            break
        vps = vps[ok] / norm[ok, None]
        sub = _take(s, idx)
        longest = _take(s, idx[:200])  # segments are sorted by length: rank on the longest
        r = _residuals(longest, vps)
        scores = (longest.length[:, None] * np.clip(1.0 - (r / tau) ** 2, 0.0, None)).sum(axis=0)
        v = vps[int(np.argmax(scores))]
        inl = np.zeros(0, dtype=np.int64)
        for _refine in range(3):
            inl = idx[_residuals(sub, v[None])[:, 0] < tau]
            if len(inl) < 2:
                break
            v = _fit_vp(_take(s, inl), s.length[inl])
        inl = idx[_residuals(sub, v[None])[:, 0] < tau]
        if len(inl) < opts.min_support:
            break
        found.append((v, inl))
        active[inl] = False
    return found


def detect_vanishing_points(
    segments: np.ndarray,
    width: int,
    height: int,
    *,
    seed: int = 0,
    options: VanishingPointOptions | None = None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Calibration-free candidate VPs by sequential RANSAC over segment pairs.

    Args:
        segments: ``(N, 4)`` pixels.
        width, height: image size in pixels (sets the normalisation and the threshold).

    Returns:
        ``(k, 3)`` homogeneous pixel VPs (unit norm), most supported first, and for each the
        indices (into ``segments``) of its inliers; a segment supports at most one VP.
    """
    opts = options or VanishingPointOptions()
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]), kind="stable")
    norm = _Normaliser(width, height)
    s = _prepare(norm.segments(seg[order]))
    found = _sequential_ransac(s, 2.0 * opts.inlier_threshold, np.random.default_rng(seed), opts)
    vps = np.array([norm.vp_to_pixels(v) for v, _ in found]).reshape(-1, 3)
    return vps, [np.sort(order[inl]) for _, inl in found]


# ---------------------------------------------------------------------------- Manhattan frame


def _hypotheses(vps: list[np.ndarray], f_bounds: tuple[float, float], n_sweep: int) -> tuple[np.ndarray, np.ndarray]:
    """Manhattan frames ``(f (h,), R (h, 3, 3))`` from pairs of candidate VPs (normalised frame,
    centred principal point).

    Each pair gives the closed form ``f^2 = -v1 . v2`` when both VPs are finite and it lies in
    ``f_bounds``, and a sweep of ``n_sweep`` log-spaced focal lengths over ``f_bounds`` (the
    pair is then made orthonormal symmetrically), which also serves pairs with a VP at infinity
    whose third direction was too weak to be a candidate.
    """
    grid = np.geomspace(f_bounds[0], f_bounds[1], n_sweep) if n_sweep > 0 else np.zeros(0)
    fs, Rs = [], []
    for i in range(len(vps)):
        for j in range(i + 1, len(vps)):
            v1, v2 = vps[i], vps[j]
            den = v1[2] * v2[2]
            f2 = -(v1[0] * v2[0] + v1[1] * v2[1]) / den if abs(den) > 1e-12 else -1.0
            closed = [math.sqrt(f2)] if f_bounds[0] ** 2 <= f2 <= f_bounds[1] ** 2 else []
            f = np.concatenate([closed, grid])
            if len(f):
                fs.append(f)
                Rs.append(_pair_frames(v1, v2, f))
    if not fs:
        return np.zeros(0), np.zeros((0, 3, 3))
    fs, Rs = np.concatenate(fs), np.concatenate(Rs)
    proper = np.abs(np.linalg.det(Rs) - 1.0) < 1e-6  # drops pairs of (nearly) equal directions
    return fs[proper], Rs[proper]


def _pair_frames(v1: np.ndarray, v2: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations whose first two columns are the nearest orthonormal pair to the
    directions ``K^-1 v1``, ``K^-1 v2`` for each focal length ``f`` ``(F,)``."""
    d1 = _unit(np.stack([np.full_like(f, v1[0]), np.full_like(f, v1[1]), f * v1[2]], axis=1))
    d2 = _unit(np.stack([np.full_like(f, v2[0]), np.full_like(f, v2[1]), f * v2[2]], axis=1))
    d2 = d2 * np.where(np.einsum("ij,ij->i", d1, d2) < 0, -1.0, 1.0)[:, None]
    u = _unit_rows(d1 + d2)
    w = _unit_rows(d1 - d2)
    a, b = (u + w) / math.sqrt(2.0), (u - w) / math.sqrt(2.0)
    return np.stack([a, b, np.cross(a, b)], axis=2)


@dataclass(frozen=True)
class _Fit:
    f: float
    R: np.ndarray
    c: np.ndarray  # principal point, normalised (zeros = centred)
    score: float
    labels: np.ndarray
    sigma_logf: float  # Gauss-Newton standard deviation of log f (pp fixed)
    pp_gradient: np.ndarray  # (2,) d log f / d c  (normalised units)
    sigma_c: float  # standard deviation of a free principal point (largest axis, normalised)
    contrib: np.ndarray  # (n,) per-segment support
    sigma_logf_without: np.ndarray  # (3,) sigma of log f without the segments of direction k
    sigma_logf_free_pp: float  # sigma of log f when the principal point is free too


def _refine(s: _Segments, f: float, R: np.ndarray, tau: float, f_bounds: tuple[float, float],
            free_pp: bool = False, c0: np.ndarray | None = None, iterations: int = 6,
            covariance: bool = True) -> _Fit:
    """Robust Gauss-Newton (Tukey IRLS) over ``(log f, rotation[, c])`` on segment residuals.
    Without ``covariance`` the fit's sigmas are left infinite (:func:`_fit_at` fills them)."""
    c = np.zeros(2) if c0 is None else np.array(c0, dtype=np.float64)
    n_par = 6 if free_pp else 4
    labels = np.full(len(s.length), -1)
    for _ in range(iterations):
        _, labels = _score(s, _frame_vps(f, R, c), tau)
        inl = np.flatnonzero(labels >= 0)
        if len(inl) < n_par + 2:
            break
        sub, lab = _take(s, inl), labels[inl]
        r0, J = _residual_jacobian(sub, lab, f, R, c, free_pp)
        w = sub.length * np.clip(1.0 - (r0 / tau) ** 2, 0.0, None) ** 2
        w /= max(w.mean(), 1e-300)
        H = np.einsum("mi,m,mj->ij", J, w, J)
        g = np.einsum("mi,m->i", J, w * r0)
        step = -np.linalg.solve(H + 1e-9 * np.trace(H) * np.eye(n_par) + 1e-12 * np.eye(n_par), g)
        step[0] = np.clip(step[0], -0.3, 0.3)
        f = float(np.clip(f * math.exp(step[0]), *f_bounds))
        R = R @ _rodrigues(step[1:4])
        if free_pp:
            c = c + np.clip(step[4:6], -0.1, 0.1)
        if np.abs(step).max() < 1e-5:
            break
    return _fit_at(s, f, R, c, tau, n_par, covariance)


def _fit_at(s: _Segments, f: float, R: np.ndarray, c: np.ndarray, tau: float, n_par: int,
            covariance: bool = True) -> _Fit:
    """The :class:`_Fit` of a refined frame ``(f, R, c)``: its support, and with ``covariance``
    the Gauss-Newton sigmas (``n_par`` parameters were fitted)."""
    contrib, labels = _contributions(s, _frame_vps(f, R, c), tau)
    score = float(contrib.sum())
    sigma_logf, grad, sigma_c = math.inf, np.full(2, np.inf), math.inf
    without = np.full(3, np.inf)
    sigma_logf_pp = math.inf
    inl = np.flatnonzero(labels >= 0)
    if covariance and len(inl) >= 8:
        sub, lab = _take(s, inl), labels[inl]
        r0, J = _residual_jacobian(sub, lab, f, R, c, True)
        w = sub.length * np.clip(1.0 - (r0 / tau) ** 2, 0.0, None) ** 2
        w /= max(w.mean(), 1e-300)
        sigma2 = float((w * r0**2).sum() / max(w.sum() - n_par, 1.0))
        H = np.einsum("mi,m,mj->ij", J, w, J)
        try:
            Hr = H[:4, :4]
            cov_r = np.linalg.inv(Hr)
            sigma_logf = math.sqrt(max(sigma2 * cov_r[0, 0], 0.0))
            grad = -(cov_r @ H[:4, 4:])[0]  # d log f / d c with the rotation re-fitted
            cov = np.linalg.inv(H)
            sigma_c = math.sqrt(max(sigma2 * float(np.linalg.eigvalsh(cov[4:, 4:]).max()), 0.0))
            sigma_logf_pp = math.sqrt(max(sigma2 * cov[0, 0], 0.0))
        except np.linalg.LinAlgError:
            pass
        for k in range(3):
            keep = lab != k
            Jk = J[keep, :4]
            Hk = np.einsum("mi,m,mj->ij", Jk, w[keep], Jk)
            if np.linalg.cond(Hk) < 1e12:
                without[k] = math.sqrt(max(sigma2 * np.linalg.inv(Hk)[0, 0], 0.0))
    return _Fit(f, R, c, score, labels, sigma_logf, grad, sigma_c, contrib, without, sigma_logf_pp)


def _same_frame(f1: float, R1: np.ndarray, f2: float, R2: np.ndarray, rtol: float = 0.03) -> bool:
    """Two frames equal up to axis permutation and sign, with close focal lengths."""
    M = np.abs(R1.T @ R2)
    return bool(abs(math.log(f1 / f2)) < rtol and np.all(M.max(axis=1) > math.cos(math.radians(3.0))))


# ---------------------------------------------------------------------------- entry points
def estimate_from_vanishing_points(
    image: np.ndarray,
    *,
    seed: int = 0,
    options: VanishingPointOptions | None = None,
    **overrides: object,
) -> VanishingPointResult:
    """Square-pixel intrinsics of a photo from its Manhattan vanishing points.

    Args:
        image: ``(H, W, 3)`` RGB or ``(H, W)`` grey, uint8.
        seed: seed of the local random generator (results are deterministic per seed).
        options: settings; keyword ``overrides`` replace single fields of it.

    Returns:
        A :class:`VanishingPointResult`; ``intrinsics`` is ``None`` when it declines.
    """
    opts = (options or VanishingPointOptions()).replace(**overrides)
    image = np.asarray(image)
    if image.ndim not in (2, 3) or min(image.shape[:2]) < 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")
    height, width = image.shape[:2]
    segments = detect_line_segments(image, max_side=opts.max_side, min_length=opts.min_length, border=opts.border)
    return estimate_from_segments(segments, width, height, seed=seed, options=opts)


def estimate_from_segments(
    segments: np.ndarray,
    width: int,
    height: int,
    *,
    seed: int = 0,
    options: VanishingPointOptions | None = None,
    principal_point: tuple[float, float] | None = None,
    **overrides: object,
) -> VanishingPointResult:
    """The Manhattan-frame stage of :func:`estimate_from_vanishing_points` on given segments.

    Args:
        segments: ``(N, 4)`` ``(x1, y1, x2, y2)`` in pixels of a ``width`` x ``height`` image.
        seed, options, overrides: as in :func:`estimate_from_vanishing_points`.
        principal_point: ``(cx, cy)`` in pixels, where the focal is fitted instead of the image
            centre (a crop's placed principal point); ``intrinsics_centred`` then has it, and the
            confidence's principal-point term is its spread about that point.
    """
    opts = (options or VanishingPointOptions()).replace(**overrides)
    if int(width) != width or int(height) != height or width < 2 or height < 2:
        raise ValueError(f"image size must be integral and at least 2x2, got {width}x{height}")
    width, height = int(width), int(height)
    if principal_point is not None:
        principal_point = (float(principal_point[0]), float(principal_point[1]))
        if not all(math.isfinite(v) for v in principal_point):
            raise ValueError(f"principal_point must be finite, got {principal_point}")
    seg = np.asarray(segments, dtype=np.float64)
    if seg.size % 4:
        raise ValueError(f"segments must be (N, 4), got shape {seg.shape}")
    seg = seg.reshape(-1, 4)
    seg = seg[np.all(np.isfinite(seg), axis=1)]
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    order = np.argsort(-lengths, kind="stable")
    seg = seg[order[lengths[order] > 0]][: opts.max_segments]
    n = len(seg)

    def decline(reason: str) -> VanishingPointResult:
        return VanishingPointResult(None, math.nan, 0.0, np.zeros((0, 3)), n, 0, reason, segments=seg,
                                    labels=np.full(n, -1))

    if n < opts.min_segments:
        return decline(f"too few line segments ({n} < {opts.min_segments})")
    norm = _Normaliser(width, height, principal_point)
    s = _prepare(norm.segments(seg))
    tau = 2.0 * opts.inlier_threshold  # normalised units are half the long side
    rng = np.random.default_rng(seed)
    f_bounds = (1.0 / math.tan(math.radians(opts.fov_range[1]) / 2.0),
                1.0 / math.tan(math.radians(opts.fov_range[0]) / 2.0))

    candidates = _sequential_ransac(s, tau, rng, opts)
    fs, Rs = _hypotheses([v for v, _ in candidates], f_bounds, opts.focal_sweep)
    if len(fs) == 0:
        return decline(f"no Manhattan frame fits {len(candidates)} candidate vanishing point(s)")
    scores = _score_batch(_take(s, slice(0, 200)), fs, Rs, tau)  # the longest segments rank them
    fits: list[_Fit] = []
    tried: list[tuple[float, np.ndarray]] = []
    for h in np.argsort(-scores, kind="stable"):
        if len(fits) >= opts.refine_top or len(tried) >= 3 * opts.refine_top:
            break
        if any(_same_frame(fs[h], Rs[h], f, R, 0.1) for f, R in tried):
            continue
        tried.append((fs[h], Rs[h]))
        fit = _refine(s, fs[h], Rs[h], tau, f_bounds, iterations=6 if not fits else 4, covariance=False)
        if not any(_same_frame(fit.f, fit.R, other.f, other.R) for other in fits):
            fits.append(fit)
    fits.sort(key=lambda fit: -fit.score)
    best = _fit_at(s, fits[0].f, fits[0].R, fits[0].c, tau, 4)  # only the best one's sigmas are read
    return _result(best, fits[1:], s, seg, norm, tau, f_bounds, opts)


def _free_principal_point(best: _Fit, weakest: int, s: _Segments, tau: float, f_bounds: tuple[float, float],
                          opts: VanishingPointOptions) -> _Fit | None:
    """The fit with a free principal point (the orthocentre of the three VPs) when it is well
    determined, plausible and explains the segments at least as well; else ``None``.

    Its conditioning is judged at the free optimum: at the centred one, a wrong centre inflates
    the residuals and so the apparent uncertainty.
    """
    if weakest < opts.min_support or not best.sigma_c < 0.25:  # three finite, supported VPs
        return None
    free = _refine(s, best.f, best.R, tau, f_bounds, free_pp=True)
    ok = (
        opts.noise_inflation * free.sigma_c < 2.0 * opts.free_principal_point_sigma
        and bool(np.all(np.abs(free.c) < 0.25))
        and abs(math.log(free.f / best.f)) < 0.2
        and free.score >= best.score
    )
    return free if ok else None


def _confidence(best: _Fit, free: _Fit | None, others: list[_Fit], s: _Segments, labels: np.ndarray,
                counts: np.ndarray, order: np.ndarray, norm: _Normaliser,
                opts: VanishingPointOptions) -> tuple[float, dict[str, float], list[str]]:
    """Confidence in ``[0, 1]``, its terms and the reasons it is low (see the module docstring)."""
    # conditioning: relative sigma of f from noise (inflated) and from the principal point
    # (its prior spread through d log f / dc; or, when it was estimated, the joint marginal)
    sigma_noise = opts.noise_inflation * best.sigma_logf
    sigma_pp = float(np.linalg.norm(best.pp_gradient)) * 2.0 * opts.principal_point_sigma
    rel_sigma = math.hypot(sigma_noise, sigma_pp)
    if free is not None:
        rel_sigma = opts.noise_inflation * free.sigma_logf_free_pp
    if not math.isfinite(rel_sigma):
        rel_sigma = math.inf
    # the chance that |log f error| < focal_tolerance for a Gaussian error of that sigma
    c_sigma = math.erf(opts.focal_tolerance / (math.sqrt(2.0) * rel_sigma)) if rel_sigma > 0 else 1.0
    # f rests on the directions without which it would be much less certain; the weakest of
    # them must be more than a chance alignment of clutter.
    essential = best.sigma_logf_without[order] > 2.0 * best.sigma_logf
    n_support = int(counts[essential].min()) if essential.any() else int(counts[1])
    c_support = 1.0 - math.exp(-n_support / opts.support_scale)
    share = float(s.length[labels >= 0].sum() / max(s.length.sum(), 1e-300))
    c_share = min(1.0, share / opts.min_explained_share)
    # competing local optima: the share of the evidence they dispute that the best one wins
    # (1: all of it, 0: a tie) decides whether their different f matters.
    c_agree, rival = 1.0, None
    for other in others:
        diff = best.contrib - other.contrib
        decisive = float(diff.sum() / max(np.abs(diff).sum(), 1e-300))
        tie = min(max(1.0 - decisive / opts.decisive_share, 0.0), 1.0)
        spread = 1.0 - math.exp(-0.5 * (math.log(other.f / best.f) / opts.focal_tolerance) ** 2)
        if 1.0 - tie * spread < c_agree:
            c_agree, rival = 1.0 - tie * spread, other
    confidence = float(np.clip(c_sigma * c_support * c_share * c_agree, 0.0, 1.0))
    terms = {
        "conditioning": c_sigma, "support": c_support, "share": c_share, "agreement": c_agree,
        "sigma_noise": sigma_noise, "sigma_principal_point": sigma_pp, "sigma_total": rel_sigma,
        "support_segments": float(n_support), "explained_share": share,
        "rival_focal": rival.f * norm.scale if rival is not None else math.nan,
    }
    reasons = []
    if c_sigma < 0.5:
        reasons.append(f"focal length ill-conditioned (relative sigma {rel_sigma:.2f})")
    if c_support < 0.5:
        reasons.append(f"f rests on a weakly supported direction ({n_support} segments)")
    if c_share < 0.5:
        reasons.append(f"few segments follow a Manhattan frame ({share:.0%} of their length)")
    if rival is not None and c_agree < 0.5:
        reasons.append(f"a competing frame gives f = {rival.f * norm.scale:.1f} px")
    return confidence, terms, reasons


def _result(best: _Fit, others: list[_Fit], s: _Segments, seg: np.ndarray, norm: _Normaliser, tau: float,
            f_bounds: tuple[float, float], opts: VanishingPointOptions) -> VanishingPointResult:
    labels = best.labels
    counts = np.array([(labels == k).sum() for k in range(3)])
    order = np.argsort(-counts, kind="stable")  # directions by support
    R = best.R[:, order]
    labels = np.where(labels >= 0, np.argsort(order)[np.clip(labels, 0, 2)], -1)
    counts = counts[order]

    free = _free_principal_point(best, int(counts[2]), s, tau, f_bounds, opts)
    confidence, terms, reasons = _confidence(best, free, others, s, labels, counts, order, norm, opts)

    S, centre = norm.scale, norm.centre
    focal = best.f * S
    centred = Intrinsics(focal, focal, centre[0], centre[1], norm.width, norm.height)
    intrinsics = centred
    if free is not None:
        c_px = centre + free.c * S
        intrinsics = Intrinsics(free.f * S, free.f * S, c_px[0], c_px[1], norm.width, norm.height)
    vps = np.array([norm.vp_to_pixels(v) for v in _frame_vps(best.f, R)])
    return VanishingPointResult(
        intrinsics=intrinsics,
        focal=intrinsics.fx,
        confidence=confidence,
        vanishing_points=vps,
        n_segments=len(seg),
        n_inliers=int(counts.sum()),
        reason="; ".join(reasons),
        intrinsics_centred=centred,
        rotation=R,
        focal_rel_sigma=terms["sigma_total"],
        labels=labels,
        segments=seg,
        confidence_terms=terms,
    )
