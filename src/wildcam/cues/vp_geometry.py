"""Geometry shared by the vanishing-point estimators (:mod:`wildcam.cues.vanishing`).

Closed forms (the focal from two orthogonal vanishing points with a known principal point, the
principal point and focal from three), line segments and their consistency with a vanishing
point, least-squares vanishing points, the normalised frame the estimators work in, and the
vanishing points, scores and residual Jacobians of a Manhattan frame ``(f, R)``.

Consistency of a segment with a VP ``v`` (homogeneous, so VPs at infinity need no special case)
is the distance in pixels of the segment's endpoint from the line joining its midpoint to ``v``
(Tardif 2009), i.e. ``(L / 2) sin(angle)``; a VP inside a segment's span is inconsistent with it.
Names with a leading underscore are internal to :mod:`wildcam.cues`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "fit_vanishing_point",
    "focal_from_orthogonal_vps",
    "orthocentre_and_focal",
    "segment_vp_residuals",
]


def focal_from_orthogonal_vps(v1: np.ndarray, v2: np.ndarray, principal_point: np.ndarray) -> float:
    """Focal length (pixels) from the VPs of two orthogonal directions: ``f^2 = -(v1-c).(v2-c)``.

    Args:
        v1, v2: ``(2,)`` pixels or ``(3,)`` homogeneous pixel coordinates.
        principal_point: ``(2,)`` pixels.

    Returns:
        ``f``, or ``nan`` when ``f^2 <= 0`` or a VP is at infinity (``f`` undetermined).

    >>> focal_from_orthogonal_vps(np.array([600.0, 0.0]), np.array([-100.0, 0.0]), np.zeros(2))
    244.94897427831782
    """
    c = np.asarray(principal_point, dtype=np.float64)
    a, b = (_homogeneous(v) for v in (v1, v2))
    den = a[2] * b[2]
    if abs(den) <= 1e-12 * np.linalg.norm(a) * np.linalg.norm(b):
        return math.nan
    f2 = -float((a[:2] - c * a[2]) @ (b[:2] - c * b[2])) / den
    return math.sqrt(f2) if f2 > 0 else math.nan


def orthocentre_and_focal(v1: np.ndarray, v2: np.ndarray, v3: np.ndarray) -> tuple[np.ndarray, float]:
    """Principal point and focal length from three finite VPs of mutually orthogonal directions.

    The principal point is the orthocentre of the VP triangle (square pixels, no skew).

    Args:
        v1, v2, v3: ``(2,)`` pixels or ``(3,)`` homogeneous.

    Returns:
        ``(c, f)``: ``(2,)`` pixels and pixels; ``(nan, nan)``-filled when a VP is at infinity,
        the triangle is degenerate or not acute.

    >>> s = 200.0 * np.sqrt(3.0) / 2.0  # an equilateral triangle about (10, 20), circumradius 200
    >>> c, f = orthocentre_and_focal(np.array([210.0, 20]), np.array([-90.0, 20 + s]), np.array([-90.0, 20 - s]))
    >>> c.round(6).tolist(), round(f, 6)
    ([10.0, 20.0], 141.421356)
    """
    pts = []
    for v in (v1, v2, v3):
        h = _homogeneous(v)
        if abs(h[2]) <= 1e-12 * np.linalg.norm(h):
            return np.full(2, np.nan), math.nan
        pts.append(h[:2] / h[2])
    p1, p2, p3 = pts
    A = np.stack([p2 - p3, p1 - p3])
    rhs = np.array([p1 @ (p2 - p3), p2 @ (p1 - p3)])
    if abs(np.linalg.det(A)) <= 1e-12 * (np.linalg.norm(A) ** 2 + 1e-300):
        return np.full(2, np.nan), math.nan
    c = np.linalg.solve(A, rhs)
    f2 = -float((p1 - c) @ (p2 - c))
    if not f2 > 0:
        return np.full(2, np.nan), math.nan
    return c, math.sqrt(f2)


def _homogeneous(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).ravel()
    if v.shape == (2,):
        return np.array([v[0], v[1], 1.0])
    if v.shape != (3,):
        raise ValueError(f"a vanishing point must be (2,) or (3,), got shape {v.shape}")
    return v


@dataclass(frozen=True)
class _Segments:
    """Per-segment quantities in the normalised frame (all ``(n, ...)`` float64)."""

    p1: np.ndarray  # (n, 2)
    mid: np.ndarray  # (n, 2)
    half_dir: np.ndarray  # (n, 2) half the segment vector, p2 - mid
    length: np.ndarray  # (n,)
    q: np.ndarray  # (n, 3) p1 x mid (a line through the segment scaled by its half-length)
    line: np.ndarray  # (n, 3) p1 x p2 with unit normal part
    mid_sq: np.ndarray  # (n,) |mid|^2
    mid_half: np.ndarray  # (n,) mid . half_dir
    half_sq: np.ndarray  # (n,) |half_dir|^2


def _prepare(seg_n: np.ndarray) -> _Segments:
    p1, p2 = seg_n[:, :2], seg_n[:, 2:]
    mid = 0.5 * (p1 + p2)
    ones = np.ones((len(seg_n), 1))
    q = np.cross(np.hstack([p1, ones]), np.hstack([mid, ones]))
    line = np.cross(np.hstack([p1, ones]), np.hstack([p2, ones]))
    line /= np.maximum(np.linalg.norm(line[:, :2], axis=1, keepdims=True), 1e-300)
    half = p2 - mid
    half_sq = (half * half).sum(axis=1)
    return _Segments(p1, mid, half, 2.0 * np.sqrt(half_sq), q, line, (mid * mid).sum(axis=1),
                     (mid * half).sum(axis=1), half_sq)


def _residuals(s: _Segments, vps: np.ndarray, signed: bool = False) -> np.ndarray:
    """``(n, k)`` endpoint distances (normalised units) of segments from the lines joining
    their midpoints to each of ``vps`` ``(k, 3)``; ``inf`` where a VP lies inside a segment.

    With ``u = v_xy - v_z m`` (towards the VP from the midpoint ``m``) the distance is
    ``|v . q| / |u|``; the VP projects within the segment when ``|u . h| < |h|^2 |v_z|``.
    Vectorised over VPs, so that hundreds of hypotheses are scored at once.
    """
    vps = np.atleast_2d(vps)
    vxy, vz = vps[:, :2].T, vps[:, 2]
    num = _dot(s.q, vps.T)
    den2 = _dot(s.mid, vxy)
    den2 *= -2.0
    den2 += s.mid_sq[:, None] * vz
    den2 *= vz
    den2 += (vxy * vxy).sum(axis=0)  # |v_xy|^2 - 2 v_z m.v_xy + v_z^2 |m|^2
    proj = _dot(s.half_dir, vxy)
    proj -= s.mid_half[:, None] * vz
    np.abs(proj, out=proj)
    inside = proj < s.half_sq[:, None] * np.abs(vz)
    inside |= den2 <= 1e-24
    r = num if signed else np.abs(num, out=num)
    np.maximum(den2, 1e-24, out=den2)
    np.sqrt(den2, out=den2)
    r /= den2
    r[inside] = np.inf
    return r


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a (n, d) @ b (d, k)`` for small ``d`` without BLAS (whose threads only spin here)."""
    out = a[:, :1] * b[0]
    for i in range(1, a.shape[1]):
        out += a[:, i : i + 1] * b[i]
    return out


def segment_vp_residuals(segments: np.ndarray, vanishing_points: np.ndarray) -> np.ndarray:
    """Consistency of segments with VPs, in pixels.

    Args:
        segments: ``(N, 4)`` ``(x1, y1, x2, y2)`` pixels.
        vanishing_points: ``(k, 3)`` homogeneous pixel coordinates (or ``(k, 2)`` finite).

    Returns:
        ``(N, k)`` distance of each segment's first endpoint from the line through its midpoint
        and the VP (``(L / 2) sin(angle)``), ``inf`` where the VP lies within the segment.

    >>> segment_vp_residuals(np.array([[0.0, 0, 10, 0]]), np.array([[1.0, 0, 0], [20, 10, 1]])).round(3).tolist()
    [[0.0, 2.774]]
    """
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    vps = np.asarray(vanishing_points, dtype=np.float64)
    vps = np.atleast_2d(vps)
    if vps.shape[1] == 2:
        vps = np.hstack([vps, np.ones((len(vps), 1))])
    return _residuals(_prepare(seg), vps)


def fit_vanishing_point(segments: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares VP of segments: the unit ``v`` minimising ``sum w (l_i . v)^2``.

    ``l_i`` is the segment's line scaled by its half-length, so long segments count more and
    the error is roughly the endpoint distance; the VP may be at infinity.

    Args:
        segments: ``(N >= 2, 4)`` pixels.
        weights: optional ``(N,)`` non-negative weights.

    Returns:
        ``(3,)`` homogeneous pixel coordinates, unit norm, ``w >= 0``.

    >>> v = fit_vanishing_point(np.array([[0.0, 0, 10, 10], [0, 20, 10, 15]]))
    >>> (v[:2] / v[2]).round(6).tolist()
    [13.333333, 13.333333]
    """
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    c0 = seg.reshape(-1, 2).mean(axis=0)
    scale = max(float(np.abs(seg.reshape(-1, 2) - c0).max()), 1e-9)
    v_n = _fit_vp(_prepare((seg - np.tile(c0, 2)) / scale), weights)
    T_inv = np.array([[scale, 0.0, c0[0]], [0.0, scale, c0[1]], [0.0, 0.0, 1.0]])
    return _unit(T_inv @ v_n)


def _fit_vp(s: _Segments, weights: np.ndarray | None = None) -> np.ndarray:
    q = s.q if weights is None else s.q * np.sqrt(np.asarray(weights, dtype=np.float64))[:, None]
    _, vecs = np.linalg.eigh(np.einsum("ni,nj->ij", q, q))
    return _unit(vecs[:, 0])


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    v = v / np.where(n > 0, n, 1.0)
    sign = np.where(v[..., 2:3] < 0, -1.0, 1.0)
    return v * sign


def _take(s: _Segments, idx: np.ndarray | slice) -> _Segments:
    return _Segments(*(getattr(s, f.name)[idx] for f in dataclasses.fields(s)))


@dataclass(frozen=True)
class _Normaliser:
    """Pixels to the estimator's units: the origin at the principal point (the image centre unless
    given), half the long side as the unit."""

    width: int
    height: int
    principal_point: tuple[float, float] | None = None

    @property
    def centre(self) -> np.ndarray:
        if self.principal_point is not None:
            return np.array(self.principal_point, dtype=np.float64)
        return np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0])

    @property
    def scale(self) -> float:
        return max(self.width, self.height) / 2.0

    def segments(self, seg: np.ndarray) -> np.ndarray:
        return (seg - np.tile(self.centre, 2)) / self.scale

    def vp_to_pixels(self, v: np.ndarray) -> np.ndarray:
        c, S = self.centre, self.scale
        T_inv = np.array([[S, 0.0, c[0]], [0.0, S, c[1]], [0.0, 0.0, 1.0]])
        return _unit(T_inv @ v)


def _rodrigues(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + math.sin(theta) / theta * k + (1.0 - math.cos(theta)) / theta**2 * (k @ k)


def _rodrigues_batch(w: np.ndarray) -> np.ndarray:
    """``(B, 3, 3)`` rotations ``exp([w_b]x)`` of rotation vectors ``w`` ``(B, 3)``, as
    :func:`_rodrigues` of each."""
    theta = np.sqrt((w * w).sum(axis=1))
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = theta < 1e-12
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(t) / t)[:, None, None]
    b = np.where(small, 0.0, (1.0 - np.cos(t)) / t**2)[:, None, None]
    return np.eye(3) + a * k + b * (k @ k)


def _frames_KR(f: np.ndarray, R: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``(B, 3, 3)`` ``K_b R_b`` (columns: the frame's VPs) of frames of focals ``f`` ``(B,)``,
    rotations ``R`` ``(B, 3, 3)`` and principal points ``c`` ``(B, 2)`` (normalised frame)."""
    KR = R.copy()
    KR[:, :2, :] = f[:, None, None] * R[:, :2, :] + c[:, :, None] * R[:, 2:3, :]
    return KR


def _frame_vps(f: float, R: np.ndarray, c: np.ndarray | None = None) -> np.ndarray:
    """``(3, 3)`` rows = homogeneous VPs ``K R e_k`` (normalised frame)."""
    K = np.array([[f, 0.0, 0.0], [0.0, f, 0.0], [0.0, 0.0, 1.0]])
    if c is not None:
        K[:2, 2] = c
    return (K @ R).T


def _unit_rows(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-300)


def _score_batch(s: _Segments, fs: np.ndarray, Rs: np.ndarray, tau: float) -> np.ndarray:
    """``(h,)`` scores (see :func:`_score`) of frames ``(fs (h,), Rs (h, 3, 3))``."""
    V = Rs.copy()
    V[:, :2, :] *= fs[:, None, None]  # K R with a centred principal point
    vps = np.swapaxes(V, 1, 2).reshape(-1, 3)  # rows: the three VPs of each frame
    r = _residuals(s, vps).reshape(len(s.length), len(fs), 3).min(axis=2)
    return (s.length[:, None] * np.clip(1.0 - (r / tau) ** 2, 0.0, None)).sum(axis=0)


def _score(s: _Segments, vps: np.ndarray, tau: float) -> tuple[float, np.ndarray]:
    """Length-weighted truncated-quadratic support of segments for VPs; and labels (or -1)."""
    contrib, labels = _contributions(s, vps, tau)
    return float(contrib.sum()), labels


def _contributions(s: _Segments, vps: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-segment support ``(n,)`` ``L (1 - r^2 / tau^2)_+`` of the best of ``vps``; labels."""
    r = _residuals(s, vps)
    best = np.argmin(r, axis=1)
    rmin = r[np.arange(len(best)), best]
    return s.length * np.clip(1.0 - (rmin / tau) ** 2, 0.0, None), np.where(rmin < tau, best, -1)


def _frames_labels(s: _Segments, f: np.ndarray, R: np.ndarray, c: np.ndarray,
                   tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``(best, inlier)``, both ``(n, B)``: each segment's nearest VP (0, 1, 2) in each of ``B``
    frames (as :func:`_frames_KR`) and whether its residual is under ``tau`` (the labels of
    :func:`_contributions`, frame by frame)."""
    vps = np.swapaxes(_frames_KR(f, R, c), 1, 2).reshape(-1, 3)
    r = _residuals(s, vps).reshape(len(s.length), len(f), 3)
    best = np.argmin(r, axis=2)
    return best, np.take_along_axis(r, best[..., None], axis=2)[..., 0] < tau


def _frames_residual_jacobian(s: _Segments, lab: np.ndarray, f: np.ndarray, R: np.ndarray,
                              c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_residual_jacobian` (principal point free) of every segment in each of ``B``
    frames at once: ``lab`` ``(n, B)`` the VP (0, 1, 2) each segment is measured against in
    each frame, ``f`` ``(B,)``, ``R`` ``(B, 3, 3)``, ``c`` ``(B, 2)``. Returns the signed
    residuals ``(n, B)`` and the Jacobian ``(n, B, 6)`` with respect to
    ``(log f, w, cx, cy)``."""
    B = len(f)
    KR = _frames_KR(f, R, c)
    frame = np.arange(B)[None, :]
    v = np.swapaxes(KR, 1, 2)[frame, lab]  # (n, B, 3)
    mx, my = s.mid[:, :1], s.mid[:, 1:]
    ux, uy = v[..., 0] - mx * v[..., 2], v[..., 1] - my * v[..., 2]
    den = np.sqrt(ux * ux + uy * uy)
    ok = den > 1e-12
    den = np.where(ok, den, 1.0)
    r = (s.q[:, None, :] * v).sum(axis=2) / den
    drdv = s.q[:, None, :] / den[..., None] - (r / den**2)[..., None] * np.stack([ux, uy, -(mx * ux + my * uy)], axis=2)
    dV = np.zeros((B, 3, 3, 6))  # (frame, VP, component, parameter)
    dV[:, :, 0, 0], dV[:, :, 1, 0] = f[:, None] * R[:, 0, :], f[:, None] * R[:, 1, :]
    for k, cross in enumerate(_AXIS_CROSS):
        dV[:, k, :, 1:4] = -KR @ cross
    dV[:, :, 0, 4] = R[:, 2, :]
    dV[:, :, 1, 5] = R[:, 2, :]
    D = np.swapaxes(drdv, 0, 1)  # (B, n, 3)
    J0, J1, J2 = (np.swapaxes(D @ dV[:, k], 0, 1) for k in range(3))  # (n, B, 6) against each VP
    J = np.where((lab == 0)[..., None], J0, np.where((lab == 1)[..., None], J1, J2))
    ok &= np.isfinite(r)
    return np.where(ok, r, 0.0), np.where(ok[..., None], J, 0.0)


#: ``[e_k]x`` for the three axes: d/dw_j of ``K R exp([w]x) e_k`` at ``w = 0`` is
#: ``K R (e_j x e_k)``, the columns of ``-K R [e_k]x``
_AXIS_CROSS = (
    np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]),
    np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
)


def _residual_jacobian(sub: _Segments, lab: np.ndarray, f: float, R: np.ndarray, c: np.ndarray,
                       with_pp: bool) -> tuple[np.ndarray, np.ndarray]:
    """Signed residuals ``(m,)`` of labelled segments and their analytic Jacobian ``(m, 4 or 6)``
    with respect to ``(log f, rotation increment w (R <- R exp([w]x)), [cx, cy])``."""
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    KR = K @ R  # columns = VPs
    v = KR.T[lab]  # (m, 3)
    mx, my = sub.mid[:, 0], sub.mid[:, 1]
    ux, uy = v[:, 0] - mx * v[:, 2], v[:, 1] - my * v[:, 2]
    den = np.sqrt(ux * ux + uy * uy)
    ok = den > 1e-12
    den = np.where(ok, den, 1.0)
    r = np.einsum("ij,ij->i", sub.q, v) / den
    # dr/dv, (m, 3)
    drdv = sub.q / den[:, None] - (r / den**2)[:, None] * np.stack([ux, uy, -(mx * ux + my * uy)], axis=1)
    # dv_k/dtheta, (3 VPs, 3 components, n_par)
    n_par = 6 if with_pp else 4
    dV = np.zeros((3, 3, n_par))
    dV[:, 0, 0], dV[:, 1, 0] = f * R[0], f * R[1]
    for k, cross in enumerate(_AXIS_CROSS):
        dV[k, :, 1:4] = -KR @ cross
    if with_pp:
        dV[:, 0, 4] = R[2]
        dV[:, 1, 5] = R[2]
    J = np.einsum("mi,mip->mp", drdv, dV[lab])
    ok &= np.isfinite(r)
    return np.where(ok, r, 0.0), np.where(ok[:, None], J, 0.0)
