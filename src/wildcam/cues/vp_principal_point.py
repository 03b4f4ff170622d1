"""The principal point that makes a photo's Manhattan directions orthogonal at a known focal.

:func:`principal_point_given_focal` refines the Manhattan frame that
:func:`~wildcam.cues.vanishing.estimate_from_vanishing_points` found with the focal fixed (or held
near a given value) and the principal point free: the crop placement of an enlarged photo
(:mod:`wildcam.cues.crop_position`) rests on it. :func:`camera_roll` gives a Manhattan frame's roll.
Coordinates and the normalised frame are those of :mod:`wildcam.cues.vanishing`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .vanishing import VanishingPointOptions, VanishingPointResult
from .vp_geometry import (
    _frame_vps,
    _frames_labels,
    _frames_residual_jacobian,
    _Normaliser,
    _prepare,
    _residuals,
    _rodrigues_batch,
    _Segments,
)

__all__ = ["PrincipalPointEstimate", "camera_roll", "principal_point_given_focal"]

#: inlier bands of :func:`principal_point_given_focal`, in multiples of the options'
#: ``inlier_threshold``, widest first
_PP_ANNEALING = (8.0, 4.0, 2.0, 1.0)
#: the prior's standard deviation on the principal point (half long sides) by default: about the
#: spread of a crop's principal point in the paper's edits
_PP_PRIOR_SIGMA = 0.3
#: starting principal points of :func:`principal_point_given_focal`, in prior sigmas from the
#: prior mean: the fit from the centre can settle in a wrong basin
_PP_STARTS = tuple(np.array(p, dtype=np.float64) for p in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)))


@dataclass(frozen=True)
class PrincipalPointEstimate:
    """The principal point of :func:`principal_point_given_focal`.

    Attributes:
        cx, cy: pixels.
        sigma_x, sigma_y: posterior standard deviations, pixels.
        n_segments: the segments that pointed at the three vanishing points at the end.
        focal: the focal of the fit, pixels: the given one, or the fitted one with
            ``focal_sigma``.
    """

    cx: float
    cy: float
    sigma_x: float
    sigma_y: float
    n_segments: int
    focal: float = math.nan


def principal_point_given_focal(
    result: VanishingPointResult,
    focal: float,
    *,
    prior: tuple[float, float] | None = None,
    prior_sigma: float = _PP_PRIOR_SIGMA,
    iterations: int = 8,
    focal_sigma: float | None = None,
    roll_sigma: float | None = None,
) -> PrincipalPointEstimate | None:
    """The principal point that makes a photo's Manhattan directions orthogonal at a known focal.

    With the focal fixed, the vanishing points constrain the principal point far better than with
    it free (the orthocentre, which :func:`~wildcam.cues.vanishing.estimate_from_segments` uses
    only when well determined): two orthogonal VPs put it on a circle, a third or a prior fixes
    it. This is
    robust Gauss-Newton (Tukey IRLS, as the focal's own refinement) over ``(rotation, c)`` on
    the segment residuals of ``result``'s Manhattan frame, with a Gaussian prior on ``c``.

    Measured on shrunk-back crops of the paper's edits (12 photos per benchmark folder, the true
    focal given), as the worse-axis error of the principal point in half the side: 0.387 for the
    crop's centre, 0.339 for this on the crop's own segments and 0.292 on the enlarged photo's
    segments mapped onto the crop (:func:`wildcam.apps.restore.locate_crop_principal_point`).

    The fit starts at the prior's mean and one prior sigma to each side (:data:`_PP_STARTS`) and
    keeps the start with the best robust posterior.

    Args:
        result: :func:`~wildcam.cues.vanishing.estimate_from_vanishing_points` of the photo (its
            ``rotation`` and ``segments`` are used).
        focal: square-pixel focal length in pixels.
        prior: prior mean ``(cx, cy)`` in pixels (default: the image centre).
        prior_sigma: prior standard deviation in units of half the long side (0.3: about the
            spread of a crop's principal point in the paper's edits).
        iterations: Gauss-Newton steps at most.
        focal_sigma: None (default): ``focal`` is exact. Else the focal is fitted too, with a
            log-normal prior of this log-space standard deviation about ``focal`` (an estimated
            focal: three well-placed vanishing points then correct it rather than bend the
            principal point to it, and the answer's sigma includes its uncertainty).
        roll_sigma: None (default): no prior on the rotation. Else a Gaussian prior, this
            standard deviation in radians, on the camera's roll: the angle in the image plane
            between the most vertical Manhattan direction and the image's y axis
            (:func:`camera_roll`). Photos are mostly taken level, and for a tilted camera a
            level one puts the vertical vanishing point straight above or below the principal
            point, which fixes ``cx``. Not used by the crop placement: measured at 3 degrees
            (rolls of real photos in ``shared/data``: mostly within 3, some 10-20), restore Case 1
            mIoU moved +0.008 / -0.001 / +0.004 over three draws of 30 per folder, and edited
            ``--camera full`` e_b 0.275 -> 0.277 (docs/model_history.md, "Session 15").

    Returns:
        The estimate, or None when ``result`` has no Manhattan frame or fewer than 8 segments
        support it.
    """
    if not (math.isfinite(focal) and focal > 0):
        raise ValueError(f"focal must be positive and finite, got {focal}")
    if not (math.isfinite(prior_sigma) and prior_sigma > 0):
        raise ValueError(f"prior_sigma must be positive and finite, got {prior_sigma}")
    if focal_sigma is not None and not (math.isfinite(focal_sigma) and focal_sigma > 0):
        raise ValueError(f"focal_sigma must be positive and finite, got {focal_sigma}")
    if roll_sigma is not None and not (math.isfinite(roll_sigma) and roll_sigma > 0):
        raise ValueError(f"roll_sigma must be positive and finite, got {roll_sigma}")
    if result.rotation is None or result.intrinsics is None or len(result.segments) < 8:
        return None
    norm, s, f, R, mean, starts = _fit_problem(result, focal, prior, prior_sigma)
    tau = VanishingPointOptions().inlier_threshold
    fits = _fit_principal_points(s, f, R, starts, mean, prior_sigma, tau, iterations, focal_sigma, roll_sigma)
    found = [fit for fit in fits if fit is not None]
    if not found:
        return None
    # one noise scale for all: each start's own would favour a fit of fewer, tighter segments
    noise2 = found[0].noise2
    best = min(found, key=lambda fit: _pp_objective(s, fit.f, fit.R, fit.c, mean, prior_sigma, tau, noise2)
               + (0.0 if focal_sigma is None else 0.5 * (math.log(fit.f / f) / focal_sigma) ** 2)
               + (0.0 if roll_sigma is None else 0.5 * (camera_roll(fit.R) / roll_sigma) ** 2))
    sd = best.sd * norm.scale
    c_px = norm.centre + best.c * norm.scale
    return PrincipalPointEstimate(float(c_px[0]), float(c_px[1]), float(sd[0]), float(sd[1]), best.n_inliers,
                                  float(best.f * norm.scale))


class _FitProblem(NamedTuple):
    """What :func:`_fit_principal_points` is given, in the normalised frame of ``norm``."""

    norm: _Normaliser
    s: _Segments  # the Manhattan frame's segments
    f: float  # the focal
    R: np.ndarray  # (3, 3) the frame's rotation, where every start begins
    mean: np.ndarray  # (2,) the prior's mean
    starts: np.ndarray  # (B, 2) the starting principal points (:data:`_PP_STARTS` about the mean)


def _fit_problem(result: VanishingPointResult, focal: float, prior: tuple[float, float] | None,
                 prior_sigma: float) -> _FitProblem:
    """:func:`principal_point_given_focal`'s arguments (``result`` with a Manhattan frame, focal
    in pixels, the prior's mean in pixels or None for the centre) in the fit's normalised units."""
    width, height = result.intrinsics.size
    norm = _Normaliser(width, height)
    s = _prepare(norm.segments(np.asarray(result.segments, dtype=np.float64)))
    mean = np.zeros(2) if prior is None else (np.asarray(prior, dtype=np.float64) - norm.centre) / norm.scale
    return _FitProblem(norm, s, focal / norm.scale, np.array(result.rotation, dtype=np.float64), mean,
                       mean + np.stack(_PP_STARTS) * prior_sigma)


class _PointFit(NamedTuple):
    """One start of :func:`principal_point_given_focal`, in normalised units."""

    c: np.ndarray  # (2,) principal point
    sd: np.ndarray  # (2,) its posterior standard deviations
    n_inliers: int
    noise2: float  # residual variance of the last step
    R: np.ndarray  # (3, 3) camera-from-Manhattan rotation
    f: float  # the focal (the given one unless it was fitted)


def _fit_principal_points(s: _Segments, f: float, R: np.ndarray, starts: np.ndarray, mean: np.ndarray,
                          prior_sigma: float, tau: float, iterations: int, focal_sigma: float | None = None,
                          roll_sigma: float | None = None) -> list[_PointFit | None]:
    """The fits of :func:`principal_point_given_focal` from each of ``starts`` ``(B, 2)`` at once
    (one start each, vectorised over the starts; each start's steps are its own): None for a
    start that is left with under 8 inliers. With ``focal_sigma`` the focal is fitted too, with
    a log-normal prior about ``f``; with ``roll_sigma`` the camera's roll has a zero-mean prior
    (:func:`_roll_jacobian`)."""
    B = len(starts)
    free = focal_sigma is not None
    n_par = 6 if free else 5
    fs, Rs, cs = np.full(B, float(f)), np.repeat(R[None], B, axis=0), np.array(starts, dtype=np.float64)
    H = np.zeros((B, n_par, n_par))
    n, noise2 = np.zeros(B, dtype=np.int64), np.ones(B)
    alive = np.ones(B, dtype=bool)
    for scale in _PP_ANNEALING:  # a wide inlier band first: the centred frame's labels are off
        band = scale * tau
        active = alive.copy()
        for _ in range(iterations):
            best, inlier = _frames_labels(s, fs[active], Rs[active], cs[active], band)
            idx = np.flatnonzero(active)
            counts = inlier.sum(axis=0)
            enough = counts >= 8
            alive[idx[~enough]] = active[idx[~enough]] = False
            idx, best, inlier, counts = idx[enough], best[:, enough], inlier[:, enough], counts[enough]
            if not len(idx):
                break
            n[idx] = counts
            r0, J = _frames_residual_jacobian(s, best, fs[idx], Rs[idx], cs[idx])  # outliers: weight 0 below
            if not free:
                J = J[..., 1:]  # the focal is known: (rotation, c)
            w = s.length[:, None] * np.clip(1.0 - (r0 / band) ** 2, 0.0, None) ** 2 * inlier
            noise2[idx] = (w * r0**2).sum(axis=0) / np.maximum(w.sum(axis=0), 1e-300) + 1e-12  # residual variance
            Jw = np.transpose(J * w[..., None], (1, 2, 0))  # (B, n_par, n)
            Hb = Jw @ np.transpose(J, (1, 0, 2)) / noise2[idx, None, None]
            g = (Jw @ r0.T[..., None])[..., 0] / noise2[idx, None]
            Hb[:, -2:, -2:] += np.eye(2) / prior_sigma**2
            g[:, -2:] += (cs[idx] - mean) / prior_sigma**2
            if free:
                Hb[:, 0, 0] += 1.0 / focal_sigma**2
                g[:, 0] += np.log(fs[idx] / f) / focal_sigma**2
            if roll_sigma is not None:
                for j, b in enumerate(idx):
                    roll, J_roll = _roll_jacobian(Rs[b])
                    Hb[j, -5:-2, -5:-2] += np.outer(J_roll, J_roll) / roll_sigma**2
                    g[j, -5:-2] += J_roll * roll / roll_sigma**2
            # a direction without segments leaves a rotation free
            Hb += 1e-9 * np.trace(Hb, axis1=1, axis2=2)[:, None, None] * np.eye(n_par)
            step = -np.linalg.solve(Hb, g[..., None])[..., 0]
            H[idx] = Hb
            if free:
                fs[idx] *= np.exp(np.clip(step[:, 0], -0.3, 0.3))
            Rs[idx] = Rs[idx] @ _rodrigues_batch(step[:, -5:-2])
            cs[idx] += np.clip(step[:, -2:], -0.1, 0.1)
            active[idx[np.abs(step).max(axis=1) < 1e-6]] = False
            if not active.any():
                break
    fits: list[_PointFit | None] = []
    for b in range(B):
        if not alive[b]:
            fits.append(None)
            continue
        sd = np.sqrt(np.clip(np.diag(np.linalg.inv(H[b]))[-2:], 0.0, None))  # the last step's regularised H
        fits.append(_PointFit(cs[b], sd, int(n[b]), float(noise2[b]), Rs[b], float(fs[b])))
    return fits


def camera_roll(R: np.ndarray) -> float:
    """The roll of a camera in a Manhattan world, radians: the angle in the image plane between
    the image's y axis and the most vertical Manhattan direction (the column of the
    camera-from-Manhattan rotation ``R``, ``(3, 3)``, with the largest ``|y|``), signed so that
    it is small for a level camera whatever its pitch; ``atan2(d_x, d_y)`` with ``d_y > 0``.

    >>> round(math.degrees(camera_roll(np.eye(3))), 6)
    0.0
    >>> tilted = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    >>> round(math.degrees(camera_roll(tilted)), 3)  # the y column leans by atan(0.1)
    5.711
    """
    return _roll_jacobian(R)[0]


def _roll_jacobian(R: np.ndarray) -> tuple[float, np.ndarray]:
    """``(roll, d roll / d w)``: :func:`camera_roll` and its derivative ``(3,)`` with respect
    to the rotation increment ``w`` of ``R <- R exp([w]x)``."""
    k = int(np.argmax(np.abs(R[1])))
    sign = 1.0 if R[1, k] >= 0 else -1.0
    d = sign * R[:, k]
    norm2 = max(d[0] ** 2 + d[1] ** 2, 1e-12)
    droll_dd = np.array([d[1], -d[0], 0.0]) / norm2
    e = np.zeros(3)
    e[k] = 1.0
    cross = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    # d/dw of R exp([w]x) e_k at w = 0 is R (w x e_k) = -R [e_k]x w
    return math.atan2(d[0], d[1]), droll_dd @ (-sign * R @ cross)


def _pp_objective(s: _Segments, f: float, R: np.ndarray, c: np.ndarray, mean: np.ndarray, prior_sigma: float,
                  tau: float, noise2: float) -> float:
    """The robust (Tukey) negative log posterior of a principal point ``c`` and rotation ``R``
    at the focal ``f``, each segment at its nearest Manhattan direction, noise variance
    ``noise2`` (normalised units)."""
    r = np.abs(_residuals(s, _frame_vps(f, R, c))).min(axis=1)
    rho = (tau**2 / 6.0) * (1.0 - np.clip(1.0 - (r / tau) ** 2, 0.0, None) ** 3)
    return float((s.length * rho).sum() / noise2 + 0.5 * ((c - mean) ** 2).sum() / prior_sigma**2)
