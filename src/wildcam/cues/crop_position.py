"""Where the crop of an enlarged photo put its principal point.

The paper's edit enlarges a photo by ``(sx, sy)`` and crops it back at an offset nobody recorded.
The resampling trace (:mod:`wildcam.cues.resampling`) gives the factors; the offset ``o`` moves
the principal point, per axis and in the photo's pixels, within the interval the crop allows::

    c = (c0 + 0.5) s - 0.5 - o,    o between 0 and  s * side0 - side

(``c0``, ``side0``: the original's principal point and size; ``side``: the photo's;
:func:`crop_interval`). A crop placed uniformly at random makes every point of the interval
equally likely, so with nothing else known the best guess is its middle: a crop centred in the
enlarged frame.

The photo's vanishing points say more. Shrunk back by the trace's factors the photo is a crop of
the original at the original's scale, so at the original's focal its Manhattan directions are
orthogonal only around the true principal point
(:func:`~wildcam.cues.vp_principal_point.principal_point_given_focal`). The segments come from the
enlarged photo itself, mapped onto the shrunk-back copy (:func:`crop_segments`; a resize keeps
lines straight, and the photo has more pixels than the copy); :func:`crop_lines` keeps them with
their Manhattan frame, found once for placing the crop at several focals (the fused one, a known
original's). :func:`place_in_interval` combines
that normal likelihood with the uniform prior: the answer is the posterior mean, a truncated
normal's, which stays inside the interval and tends to its middle where the vanishing points are
vague. The learned field's own principal point (its 4-DoF solve) is a second, vaguer
measurement, and the photo's lateral chromatic aberration, which is centred on the lens's
optical axis and moves with the crop (:mod:`wildcam.cues.chromatic`), a third where it shows
(:func:`with_field_centre`).

The enlargement's own interpolation says more still: its phase along each axis
(:mod:`wildcam.cues.crop_phase`, :attr:`~wildcam.cues.resampling.AxisTrace.offsets`) gives a
likelihood of every integer offset, sharp but with aliases spread over the interval (offsets
whose phases coincide or nearly do). :func:`place_principal_point` then places the axis among
the principal points those offsets give (:func:`place_at_points`), weighted by that likelihood
and by the measurement above, which picks between the aliases.

Measured on the paper's edits (``bench_calibration.py`` sampling, 30 photos per benchmark folder, the
122 traced on both axes), as the worse axis's error in half the side, mean over folders: the
interval's middle 0.361; the located point clipped to the interval 0.311 at the true focal,
0.355 at the calibration's focal; the posterior mean with the fit's sigma doubled
(:data:`SIGMA_INFLATION`) 0.287 and 0.319; with the field's principal point as well 0.273 and
0.301.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .chromatic import ChromaticCentre
from .crop_phase import CropOffsets
from .lines import detect_line_segments
from .resampling import ResamplingTrace, undone_geometry
from .vanishing import VanishingPointResult, estimate_from_segments
from .vp_principal_point import principal_point_given_focal

__all__ = [
    "FIELD_CENTRE_SIGMA",
    "SIGMA_INFLATION",
    "CropLines",
    "CropSegments",
    "LocatedPrincipalPoint",
    "crop_interval",
    "crop_lines",
    "crop_segments",
    "crop_vanishing_points",
    "locate_principal_point",
    "place_at_points",
    "place_in_interval",
    "place_principal_point",
    "with_field_centre",
]

#: the principal point fit's posterior sigma ignores what its model leaves out (a scene only
#: roughly Manhattan, segments that bend, a focal that is itself estimated), so it is widened by
#: this factor. Measured among 1, 1.5, 2, 3, 4, 8 (leave-one-folder-out on the measurement above):
#: at the true focal six of seven folds picked 2 and one 3 (0.287 and 0.289 over all folders); at
#: the calibration's focal all picked 3 (0.317; 2 gave 0.319). ``bench_restore.py`` at 30 photos
#: per folder, mIoU over seeds 0 / 1 / 2 / 3: clipped to the interval (factor 0) 0.712 / 0.645 /
#: 0.669 / 0.663, factor 1 0.701 / 0.654 / 0.676 / 0.677, 2 0.710 / 0.660 / 0.678 / 0.685,
#: 3 0.706 / 0.659 / 0.674 / 0.675. Adding the spread of the answers at the focal +- its sigma
#: measured the same (0.318 at factor 2) at three times the cost.
SIGMA_INFLATION = 2.0
#: :func:`place_in_interval` integrates on a grid of this many points when the interval spans at
#: most ``_GRID_MAX_WIDTH`` sigmas (a step of at most 1/40 sigma), else uses the closed form
_GRID_POINTS = 2049
_GRID_MAX_WIDTH = 50.0
#: the learned field's principal point (its 4-DoF solve) as a second measurement: its standard
#: deviation in half-sides. On genuine photos the field's principal point errs by 0.19 of the
#: half-side on the worse axis (``bench_calibration.py``, ``full`` e_b), more on the smaller
#: shrunk-back copies. On the measurement above, combined with the vanishing points' at the
#: calibration's focal: 0.2 / 0.3 / 0.5 / 0.8 / none gave 0.308 / 0.303 / 0.303 / 0.308 /
#: 0.319 (leave-one-folder-out 0.304, picking 0.3 or 0.5); 0.4 gives 0.301, and 0.273 at the
#: true focal (0.287 without the field)
FIELD_CENTRE_SIGMA = 0.4


@dataclass(frozen=True)
class CropSegments:
    """An enlarged photo's line segments on its shrunk-back copy.

    Attributes:
        segments: ``(N, 4)`` float ``x1, y1, x2, y2`` in the copy's pixels.
        copy_size: ``(width, height)`` of the copy.
        to_copy: 3x3 map from the photo's pixels to the copy's.
    """

    segments: np.ndarray
    copy_size: tuple[int, int]
    to_copy: np.ndarray


@dataclass(frozen=True)
class CropLines:
    """An enlarged photo's line evidence, found once and reused to place its crop at several
    focal lengths (the fused one, a known original's).

    Attributes:
        segments: :func:`crop_segments` of the photo.
        vanishing_points: :func:`crop_vanishing_points` of them; None when they have no
            Manhattan frame.
    """

    segments: CropSegments
    vanishing_points: VanishingPointResult | None


@dataclass(frozen=True)
class LocatedPrincipalPoint:
    """Where the vanishing points put the principal point, in the photo's pixels, with the
    standard deviations of that answer (pixels)."""

    cx: float
    cy: float
    sigma_x: float
    sigma_y: float


def crop_segments(pixels: np.ndarray, trace: ResamplingTrace) -> CropSegments | None:
    """The photo's line segments mapped onto its copy shrunk back by ``trace``'s factors; None
    when an axis shows no enlargement (the crop's frame is then not known) or the copy would be
    under 2 pixels on a side.

    Args:
        pixels: ``(H, W[, 3])`` uint8 photo as given.
        trace: its resampling trace.
    """
    if not (trace.x.detected and trace.y.detected):
        return None
    (width, height), to_copy = undone_geometry(pixels.shape[1], pixels.shape[0], trace.scale)
    if min(width, height) < 2:
        return None
    segments = detect_line_segments(pixels).reshape(-1, 2, 2)
    segments = segments * np.diag(to_copy)[:2] + to_copy[:2, 2]
    return CropSegments(segments.reshape(-1, 4).astype(np.float64), (width, height), to_copy)


def crop_vanishing_points(crop: CropSegments, *, seed: int = 0) -> VanishingPointResult | None:
    """The Manhattan frame of :func:`crop_segments`' segments on the copy
    (:func:`~wildcam.cues.vanishing.estimate_from_segments`), or None without one."""
    width, height = crop.copy_size
    vp = estimate_from_segments(crop.segments, width, height, seed=seed)
    return vp if vp.intrinsics is not None else None


def crop_lines(pixels: np.ndarray, trace: ResamplingTrace, *, seed: int = 0) -> CropLines | None:
    """:class:`CropLines` of a photo (its segments on the shrunk-back copy and their Manhattan
    frame); None when :func:`crop_segments` gives none."""
    segments = crop_segments(pixels, trace)
    return None if segments is None else CropLines(segments, crop_vanishing_points(segments, seed=seed))


def locate_principal_point(lines: CropLines, focal: float, focal_sigma: float | None = None
                           ) -> LocatedPrincipalPoint | None:
    """The principal point that makes the copy's Manhattan directions orthogonal at ``focal``,
    in the photo's pixels, with the fit's sigma widened by :data:`SIGMA_INFLATION`; None when
    the scene has no usable Manhattan frame.

    Args:
        lines: :func:`crop_lines` of the photo.
        focal: the copy's focal length in pixels (square pixels: the original's focal).
        focal_sigma: None when ``focal`` is known (restore Case 1); else its log-space sigma,
            and the focal is fitted too (:func:`~wildcam.cues.vp_principal_point.principal_point_given_focal`).
    """
    vp, crop = lines.vanishing_points, lines.segments
    if vp is None:
        return None
    pp = principal_point_given_focal(vp, focal, focal_sigma=focal_sigma)
    if pp is None:
        return None
    scale = np.diag(crop.to_copy)[:2]
    centre = (np.array([pp.cx, pp.cy]) - crop.to_copy[:2, 2]) / scale
    sigma = np.array([pp.sigma_x, pp.sigma_y]) * SIGMA_INFLATION / scale
    return LocatedPrincipalPoint(float(centre[0]), float(centre[1]), float(sigma[0]), float(sigma[1]))


def with_field_centre(
    located: LocatedPrincipalPoint | None, field_centre: tuple[float, float] | None, size: tuple[int, int],
    chromatic: ChromaticCentre | None = None,
) -> LocatedPrincipalPoint | None:
    """The vanishing points' principal point combined with the learned field's (its 4-DoF solve,
    photo pixels) and the photo's lateral chromatic aberration's
    (:func:`~wildcam.cues.chromatic.chromatic_centre`), each axis the inverse-variance mean; the
    field's sigma is :data:`FIELD_CENTRE_SIGMA` half-sides of ``size = (width, height)``, the
    others carry their own. Any may be None.
    """
    measurements = []
    if located is not None:
        measurements.append((np.array([located.cx, located.cy]), np.array([located.sigma_x, located.sigma_y])))
    if field_centre is not None and all(math.isfinite(c) for c in field_centre):
        half = np.array(size, dtype=np.float64) / 2.0
        measurements.append((np.array(field_centre, dtype=np.float64), FIELD_CENTRE_SIGMA * half))
    if chromatic is not None:
        measurements.append((np.array([chromatic.cx, chromatic.cy]), np.array([chromatic.sigma_x, chromatic.sigma_y])))
    if not measurements:
        return None
    weights = [1.0 / sigma**2 for _, sigma in measurements]
    total = np.sum(weights, axis=0)
    centre = np.sum([w * c for w, (c, _) in zip(weights, measurements, strict=True)], axis=0) / total
    sigma = 1.0 / np.sqrt(total)
    return LocatedPrincipalPoint(float(centre[0]), float(centre[1]), float(sigma[0]), float(sigma[1]))


def crop_interval(scale: float, side: int, original_side: int, original_centre: float) -> tuple[float, float]:
    """``(low, high)``: where, on one axis and in the photo's pixels, a photo of ``side`` pixels
    cut from the original (``original_side`` pixels, principal point ``original_centre``)
    enlarged by ``scale`` can have its principal point (see the module docstring). A photo
    larger than the enlarged original (padding) gives the same interval the other way round.

    >>> crop_interval(1.5, 640, 640, 319.5)   # the middle is the photo's centre
    (159.5, 479.5)
    """
    centred = (original_centre + 0.5) * scale - 0.5
    spare = scale * original_side - side
    return centred - max(spare, 0.0), centred - min(spare, 0.0)


def place_principal_point(
    measured: LocatedPrincipalPoint | None,
    scale: tuple[float, float],
    size: tuple[int, int],
    original_size: tuple[int, int],
    original_centre: tuple[float, float],
    offsets: tuple[CropOffsets | None, CropOffsets | None] = (None, None),
) -> tuple[tuple[float, float], tuple[tuple[float, float], tuple[float, float]]]:
    """``((cx, cy), (interval_x, interval_y))``: per axis, :func:`crop_interval` of a photo of
    ``size`` cut from an original of ``original_size`` (principal point ``original_centre``)
    enlarged by ``scale``, and :func:`place_in_interval` of ``measured`` in it (the middle
    without a measurement). All ``(x, y)``, pixels. An axis with ``offsets`` (its interpolation
    phase's likelihood of each crop offset, :attr:`~wildcam.cues.resampling.AxisTrace.offsets`,
    for an original of ``original_size``) is placed among the principal points those offsets give
    instead (:func:`place_at_points`).

    >>> place_principal_point(None, (1.5, 1.0), (640, 480), (640, 480), (319.5, 239.5))
    ((319.5, 239.5), ((159.5, 479.5), (239.5, 239.5)))
    """
    at = ((measured.cx, measured.sigma_x), (measured.cy, measured.sigma_y)) if measured else ((None, None),) * 2
    intervals = tuple(
        crop_interval(s, side, side0, c0) for s, side, side0, c0 in zip(scale, size, original_size, original_centre,
                                                                        strict=True)
    )
    cx, cy = (
        place_in_interval(low, high, *axis_at) if not _fits(phase, side0) else
        place_at_points(phase.principal_points(c0), phase.log_likelihood, *axis_at)
        for (low, high), axis_at, phase, side0, c0 in zip(intervals, at, offsets, original_size, original_centre,
                                                          strict=True)
    )
    return (cx, cy), (intervals[0], intervals[1])


def _fits(offsets: CropOffsets | None, original_side: int) -> bool:
    """Whether ``offsets`` were read for an original of ``original_side`` pixels."""
    return offsets is not None and offsets.original_side == original_side


def place_at_points(points: np.ndarray, log_prior: np.ndarray, at: float | None = None,
                    sigma: float | None = None) -> float:
    """The posterior mean of a point that is one of ``points`` (pixels), with log prior
    probabilities ``log_prior`` (unnormalised), given a normal measurement ``at +- sigma``
    (none: the prior's mean).

    >>> place_at_points(np.array([0.0, 10.0, 20.0]), np.zeros(3))
    10.0
    >>> place_at_points(np.array([0.0, 10.0, 20.0]), np.zeros(3), 19.0, 1.0)
    20.0
    """
    log_weight = np.asarray(log_prior, dtype=np.float64).copy()
    if at is not None and sigma is not None and math.isfinite(at) and math.isfinite(sigma) and sigma > 0:
        log_weight -= 0.5 * ((points - at) / sigma) ** 2
    weight = np.exp(log_weight - log_weight.max())
    return float(np.sum(weight * points) / np.sum(weight))


def place_in_interval(low: float, high: float, at: float | None = None, sigma: float | None = None) -> float:
    """The posterior mean of a point uniformly distributed on ``[low, high]`` given a normal
    measurement ``at +- sigma``: the mean of that truncated normal. Without a measurement the
    interval's middle; with ``sigma`` 0 the nearest point; a measurement many sigmas outside
    gives a point just inside the nearest end.

    >>> place_in_interval(0.0, 10.0)
    5.0
    >>> place_in_interval(0.0, 10.0, 4.0, 1e-6), round(place_in_interval(0.0, 10.0, 30.0, 1.0), 3)
    (4.0, 9.95)
    >>> round(place_in_interval(0.0, 10.0, 4.0, 1e3), 3)   # a vague measurement: the middle
    5.0
    """
    if high < low:
        raise ValueError(f"empty interval [{low}, {high}]")
    if at is None or sigma is None or not (math.isfinite(at) and math.isfinite(sigma)):
        return (low + high) / 2.0
    if sigma <= 0 or high == low:
        return min(max(at, low), high)
    if (high - low) / sigma <= _GRID_MAX_WIDTH:
        # the interval spans few sigmas: integrate on a grid, in logs relative to the interval's
        # start (the closed form cancels catastrophically when both ends lie far in one tail)
        u = np.linspace(0.0, high - low, _GRID_POINTS)
        log_density = -0.5 * ((u - (at - low)) / sigma) ** 2
        weights = np.exp(log_density - log_density.max())
        weights[[0, -1]] *= 0.5  # the trapezoid rule
        return float(low + np.sum(weights * u) / np.sum(weights))
    a, b = (low - at) / sigma, (high - at) / sigma
    mass = _normal_cdf(b) - _normal_cdf(a)
    if mass < 1e-12:  # a sharp measurement many sigmas outside: its nearest end
        return min(max(at, low), high)
    mean = at + sigma * (_normal_pdf(a) - _normal_pdf(b)) / mass
    return min(max(mean, low), high)


def _normal_pdf(z: float) -> float:
    return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)


def _normal_cdf(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))
