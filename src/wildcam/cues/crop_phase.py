"""Where an enlarged photo was cropped, read from the phase of its interpolation.

The paper's edit enlarges a photo of ``side0`` pixels to ``n`` (a factor ``n / side0``) and crops
``side`` pixels back at an integer offset ``o``. With a linear kernel each column ``t`` of the
enlarged frame (OpenCV's pixel centres) is a mix of the original's columns around
``u = (t + 0.5) side0 / n - 0.5``, weighted by ``frac(u)``. So the photo's columns lie in the
span of a known design matrix, for the true ``(n, o)`` only: its columns ``x`` are the enlarged
frame's ``o + x``, whose weights run through the phases ``frac(u)`` in an order only that offset
gives. The least-squares residual of the photo's lines in that span is 8-bit rounding for the
true pair and grows with the phase error of a wrong one.

:func:`crop_offsets` scores every offset the crop allows at the few sizes ``n`` next to the
resampling trace's factor (:mod:`wildcam.cues.resampling`), on windows of :func:`window_for`
columns: the residual of a window depends only on the phase of its middle (and the step
``side0 / n``), so a table of each window's residual by phase, interpolated, scores every offset
and size. Resizing tools place their samples differently (OpenCV's half-pixel centres,
PyTorch's ``align_corners``, the paper's own code; :data:`~wildcam.camera.RESIZE_CONVENTIONS`):
a convention and size that do not match the photo make its phases drift across the windows, so
each is scored, and those that fit as well (two conventions that share a step do) are kept side
by side. What it cannot tell apart: offsets ``n / gcd(n, side0)`` apart give the same phases
(whole aliases), and offsets whose phases differ by less than the kernel's rounding (OpenCV's
bilinear weights are multiples of 1/2048) or the noise of a JPEG re-save score alike. The answer
is therefore a likelihood over the offsets, for the crop's placement to combine with the scene's
evidence (:func:`wildcam.cues.crop_position.place_principal_point`), not a single offset.

The phase is read with the bilinear kernel, or with one of two bicubics where one explains the
photo better (:func:`best_kernel`). Other kernels, a shrink or a re-save make the scores
flatter (:attr:`CropOffsets.log_likelihood` is tempered by how far the best fit stands out,
:data:`EFFECTIVE_SAMPLES`), so the placement then leans on its other cues.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..camera import RESIZE_CONVENTIONS, ResizeConvention

__all__ = [
    "COARSE_BINS",
    "EFFECTIVE_SAMPLES",
    "FINE_BINS",
    "CONVENTION_PRIOR",
    "GATE_CANDIDATES",
    "KEEP_LOG_LIKELIHOOD",
    "KEEP_MIN_EXCESS",
    "MAX_SAMPLES",
    "MAX_WINDOW",
    "KERNELS",
    "SIZE_SEARCH",
    "WINDOW",
    "CropOffsets",
    "ResizeModel",
    "crop_offsets",
    "best_kernel",
    "offset_residuals",
    "window_for",
]

#: columns per window of :func:`offset_residuals` (the residual projector's size), at least; a
#: window of ``L`` enlarged columns spans about ``L / s + 2`` original ones, so it leaves a
#: residual only when that is fewer than ``L``: :func:`window_for` widens it for small factors
WINDOW = 16
#: the widest window :func:`window_for` gives (enlargements under about 1.07 get it though they
#: need more; their crop has little room to move). The cost grows with its cube, but 48 lost
#: 0.3 of the true offset's mean log posterior on quality-90 edits (the fit of :data:`EFFECTIVE_SAMPLES`)
MAX_WINDOW = 64
#: at most this many lines (rows for the x axis) are fitted, evenly spaced
MAX_SAMPLES = 256
#: per convention, the enlarged sizes within ``SIZE_SEARCH`` of the one whose step is
#: ``1 / factor`` are tried (the trace's factor gives OpenCV's size exactly on 90 % of the paper's
#: edits' axes, within one pixel on 95 %)
SIZE_SEARCH = 1
#: phases per pixel of the tables :func:`crop_offsets` interpolates each window's residual in:
#: the coarse one, at the trace's step, ranks the conventions and sizes; the fine one, at the
#: best one's own step, gives the likelihood (a phase 1 / 512 px off costs about 1e-3 grey
#: levels squared on a photo's typical gradient, under 8-bit rounding's 1 / 12)
COARSE_BINS = 64
FINE_BINS = 256
#: a reading is read on the fine table and kept (:class:`CropOffsets`) unless its least residual
#: on the coarse table gives it a log-likelihood under ``-KEEP_LOG_LIKELIHOOD`` there (tempered by
#: the coarse table's best reading, as :data:`EFFECTIVE_SAMPLES`), and is at least
#: ``1 + KEEP_MIN_EXCESS`` times the best's (the coarse table's phase steps raise a sharp fit's
#: residual unevenly: a property test found the true reading 1.005 times a twin's) and at most twice
KEEP_LOG_LIKELIHOOD = 50.0
KEEP_MIN_EXCESS = 0.5
#: the log-likelihood of an offset is ``-N / 2`` times its residual's excess over the best
#: offset's, relative to the best's: a Gaussian model of the residual with the best fit's
#: variance, tempered, since 8-bit rounding and a JPEG re-save are neither independent nor
#: Gaussian. ``N = EFFECTIVE_SAMPLES * (ratio - 1)``, ``ratio`` the median offset's residual over
#: the best's: a fit that stands out from the typical offset is trusted more; but never more than
#: the fit's residual degrees of freedom (since session 44: on a small photo a sharp fit made the
#: truth 150 log units less likely than a twin reading a few thousandths of a pixel off in
#: phase). Fitted on folders no
#: benchmark uses (``tum_fr2_desk``, ``chessboard_opencv``, ``phone_fox``, ``cubefaces``; 10
#: photos each, the paper's edit, unsaved and saved at JPEG quality 90): the mean log posterior
#: of the true offset is -0.94 / -2.44 (unsaved / quality 90), against -1.53 / -2.63 for the best
#: constant ``N`` (300) and about -5.5 for a uniform guess. Edits enlarged with OpenCV's bicubic
#: kernel read with the bilinear model measured no better than the uniform guess (session 43);
#: read with the bicubic one (session 44, ``scripts/measure_crop_phase.py --draws 2``) the mean
#: log mass of the true principal point is -2.89 on 151 axes, where the bilinear-only phase read
#: 35 of them at -5.40 (bilinear edits: -1.72 on 148 axes before, -1.73 on 149 now)
EFFECTIVE_SAMPLES = 1000.0
#: :func:`best_kernel` compares the kernels at the bilinear fit's ``GATE_CANDIDATES`` best
#: offsets, on the bicubic's :func:`window_for`. That stops at :data:`MAX_WINDOW`: under about 1.1
#: a bicubic design nearly fills it (few residual degrees of freedom), so the comparison there is
#: coarse. Leaving those axes unread instead measured slightly worse (restore Case 1 at 10 per
#: folder 0.854 -> 0.851)
GATE_CANDIDATES = 8
#: enlarged-frame phases whose projectors are built at once (memory: ``3 x 256 x 64^2 x 8`` bytes)
_PHASE_CHUNK = 256
#: ridge on the design's normal equations (weights are at most 1): keeps a window whose phases
#: use one source column fewer than the widest regular
_RIDGE = 1e-6


#: the prior probability of each resize convention (:data:`~wildcam.camera.RESIZE_CONVENTIONS`)
#: among bilinear enlargements. Read with the wrong convention the phases drift across the photo:
#: on edits made as the paper's code makes them (``paper_code``), the ``half_pixel`` model alone
#: lowered restore Case 1's mIoU at 30 per folder from 0.742 without the phase to 0.660 (all three
#: conventions: 0.871; session 44). Where two
#: conventions share a step their offsets explain the phases alike and both are kept; the prior
#: then weighs them (equal priors measured the same on the folders no benchmark uses)
CONVENTION_PRIOR: dict[str, float] = {"half_pixel": 0.5, "align_corners": 0.25, "paper_code": 0.25}


@dataclass(frozen=True)
class ResizeModel:
    """One reading of an axis's resize: its convention, enlarged size and the tempered
    log-likelihood of each crop offset it allows (:func:`crop_offsets`)."""

    convention: str
    enlarged_side: int
    log_likelihood: np.ndarray

    @property
    def offsets(self) -> np.ndarray:
        """``(K,)`` int: the offsets ``0 .. n - side`` the crop allows, in the enlarged frame's pixels."""
        return np.arange(len(self.log_likelihood))

    def principal_points(self, original_centre: float, original_side: int) -> np.ndarray:
        """``(K,)`` the photo's principal point for each offset, pixels: the photo column ``x``
        that samples the original (``original_side`` pixels) at ``original_centre``, ``u(o + x) = c0``."""
        resize = RESIZE_CONVENTIONS[self.convention]
        step = resize.step(original_side, self.enlarged_side)
        return (original_centre - resize.beta) / step - resize.alpha - self.offsets


@dataclass(frozen=True)
class CropOffsets:
    """The likelihood of each crop offset along one axis (:func:`crop_offsets`), over every
    resize reading that fits nearly as well as the best (:class:`ResizeModel`; resize tools that
    differ in convention but share a step explain the phases alike, so their offsets are kept
    side by side, weighted by :data:`CONVENTION_PRIOR`).

    Attributes:
        original_side: ``side0``, the genuine frame's side the factor refers to.
        models: the readings kept, the best first; their log-likelihoods are 0 at the best offset
            of all.
        residual_ratio: the best reading's median offset's residual over its best's (1: the
            phase says nothing).
        kernel: the enlargement's kernel the phase was read with (:data:`KERNELS`).
    """

    original_side: int
    models: tuple[ResizeModel, ...]
    residual_ratio: float
    kernel: str = "bilinear"

    @property
    def log_likelihood(self) -> np.ndarray:
        """``(K,)``: every kept reading's offsets' log-likelihoods, one after the other."""
        return np.concatenate([m.log_likelihood for m in self.models])

    def principal_points(self, original_centre: float) -> np.ndarray:
        """``(K,)``: the photo's principal point for each entry of :attr:`log_likelihood`, pixels."""
        return np.concatenate([m.principal_points(original_centre, self.original_side) for m in self.models])

    @property
    def best(self) -> ResizeModel:
        """The reading of the best offset."""
        return self.models[0]

    @property
    def enlarged_side(self) -> int:
        """``n`` of the best reading."""
        return self.best.enlarged_side

    @property
    def convention(self) -> str:
        """The convention of the best reading (:data:`~wildcam.camera.RESIZE_CONVENTIONS`)."""
        return self.best.convention

    @property
    def best_offset(self) -> int:
        """The offset of highest likelihood."""
        return int(np.argmax(self.best.log_likelihood))


def _cubic(a: float) -> Callable[[np.ndarray], np.ndarray]:
    """The cubic convolution kernel with parameter ``a`` (Keys 1981), support 2."""
    def weight(x: np.ndarray) -> np.ndarray:
        x = np.abs(x)
        near = ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
        far = ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
        return np.where(x <= 1.0, near, np.where(x < 2.0, far, 0.0))
    return weight


def _triangle(x: np.ndarray) -> np.ndarray:
    return np.maximum(0.0, 1.0 - np.abs(x))


#: the enlargement kernels :func:`offset_residuals` models: ``name -> (support, weight function)``.
#: Bilinear (OpenCV's and Pillow's for enlarging, and the paper's edit) is the one whose phase is
#: read; the two bicubics (OpenCV's ``a = -0.75``, Pillow's and most editors' ``a = -0.5``) tell
#: a bicubic enlargement, whose phase the bilinear model would misread, from a bilinear one
KERNELS: dict[str, tuple[int, Callable[[np.ndarray], np.ndarray]]] = {
    "bilinear": (1, _triangle),
    "bicubic": (2, _cubic(-0.75)),
    "bicubic_a05": (2, _cubic(-0.5)),
}


def _residual_projectors(window: int, step: float, phases: np.ndarray,
                         kernel: str = "bilinear") -> tuple[np.ndarray, np.ndarray]:
    """``(projectors, dof)``: ``(T, window, window)`` ``I - D (D^T D)^-1 D^T`` for the design ``D``
    of ``window`` consecutive photo columns that sample the original at
    ``phases[t] + step * (i - (window - 1) / 2)`` (original pixels, ``i = 0 .. window - 1``: the
    phase is the window's middle's; only its fractional part matters) with
    ``kernel`` (:data:`KERNELS`), and ``(T,)`` the residual's degrees of freedom per line
    (``window`` less the original's columns ``D`` uses). Positions are not clamped to the
    original: near its borders a resize repeats its edge column, which the design's free column
    beyond the edge fits exactly."""
    support, weight_of = KERNELS[kernel]
    u = np.mod(phases, 1.0)[:, None] + step * (np.arange(window)[None, :] - (window - 1) / 2.0)
    index = np.floor(u)[..., None] + np.arange(-support + 1, support + 1)  # (T, window, taps)
    weights = weight_of(u[..., None] - index)
    index = (index - index.min(axis=(1, 2), keepdims=True)).astype(np.int64)
    width = int(index.max()) + 1
    design = np.zeros((len(phases), window, width))
    t, i = np.meshgrid(np.arange(len(phases)), np.arange(window), indexing="ij")
    for tap in range(index.shape[2]):
        design[t, i, index[..., tap]] += weights[..., tap]
    transposed = np.transpose(design, (0, 2, 1))
    normal = transposed @ design + _RIDGE * np.eye(width)
    projector = design @ np.linalg.solve(normal, transposed)
    columns = (np.abs(design) > 1e-9).any(axis=1).sum(axis=1)
    return np.eye(window)[None] - projector, window - columns


def window_for(original_side: int, enlarged_side: int, kernel: str = "bilinear") -> int:
    """The window :func:`crop_offsets` fits an enlargement ``original_side -> enlarged_side`` on:
    wide enough that the original's columns under it (``L / s`` and the kernel's support on both
    sides) number at most ``L - 2``, within :data:`WINDOW` .. :data:`MAX_WINDOW`.

    >>> window_for(640, 960), window_for(640, 704), window_for(640, 650), window_for(640, 800, "bicubic")
    (16, 44, 64, 31)
    """
    spare = 1.0 - original_side / enlarged_side
    need = 2.0 * KERNELS[kernel][0] + 2.0
    return MAX_WINDOW if spare <= 0 else int(min(MAX_WINDOW, max(WINDOW, math.ceil(need / spare))))


def _windows(signal: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """``(starts, grams)``: the first photo column of each window of ``window`` columns
    (``(J,)``) and the windows' Gram matrices of ``signal`` (``(side, samples)``), ``(J, window, window)``."""
    starts = np.arange(0, signal.shape[0] - window + 1, window)
    blocks = np.stack([signal[s:s + window] for s in starts])  # (J, window, samples)
    return starts, blocks @ np.transpose(blocks, (0, 2, 1))


def offset_residuals(signal: np.ndarray, enlarged_side: int, original_side: int,
                     window: int = WINDOW, kernel: str = "bilinear", *,
                     offsets: np.ndarray | None = None, per_dof: bool = False,
                     convention: str = "half_pixel") -> np.ndarray:
    """For each crop offset ``o`` (``offsets``; default: every one, ``0 .. n - side``), the
    squared residual of ``signal`` (``(side, samples)``: the photo's columns as rows) in the span
    of the enlargement ``original_side -> enlarged_side`` with ``kernel`` and ``convention`` (a
    key of :data:`~wildcam.camera.RESIZE_CONVENTIONS`) cropped at ``o``, summed over windows of
    ``window`` columns, each at its exact phase; with ``per_dof``, divided by its degrees of
    freedom (what compares kernels, whose designs use different numbers of the original's
    columns; within the bilinear kernel the plain sums measured better, see
    :data:`EFFECTIVE_SAMPLES`)."""
    side = signal.shape[0]
    starts, grams = _windows(signal, window)
    chosen = np.arange(0, enlarged_side - side + 1) if offsets is None else np.asarray(offsets, dtype=np.int64)
    at = chosen[:, None] + starts[None, :]
    columns, where = np.unique(at, return_inverse=True)  # only the enlarged-frame columns used
    resize = RESIZE_CONVENTIONS[convention]
    phases = resize.position(columns + (window - 1) / 2.0, original_side, enlarged_side)
    step = resize.step(original_side, enlarged_side)
    scores, dof = np.empty((len(columns), len(starts))), np.empty(len(columns))
    flat_grams = grams.reshape(len(starts), -1).T
    for first in range(0, len(columns), _PHASE_CHUNK):  # in chunks: a 4000-px side at 64 columns is 1 GB at once
        chunk = slice(first, first + _PHASE_CHUNK)
        projectors, dof[chunk] = _residual_projectors(window, step, phases[chunk], kernel)
        scores[chunk] = projectors.reshape(len(projectors), -1) @ flat_grams  # (P, J)
    where = where.reshape(at.shape)
    total = scores[where, np.arange(len(starts))[None, :]].sum(axis=1)
    return total / np.maximum(dof[where].sum(axis=1) * signal.shape[1], 1) if per_dof else total


def _phase_table(grams: np.ndarray, window: int, step: float, bins: int, kernel: str = "bilinear") -> np.ndarray:
    """``(J, bins)``: each window's residual (as :func:`offset_residuals`) at the middle phases
    ``0, 1 / bins, ..`` of a design of ``step`` with ``kernel``."""
    projectors, _ = _residual_projectors(window, step, np.arange(bins) / bins, kernel)
    return grams.reshape(len(grams), -1) @ projectors.reshape(bins, -1).T


def _tabled_residuals(table: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """``(K,)``: the sum over windows of ``table`` (``(J, bins)``, :func:`_phase_table`)
    interpolated linearly, circularly, at ``phases`` (``(K, J)``, original pixels)."""
    bins = table.shape[1]
    x = np.mod(phases, 1.0) * bins
    low = np.floor(x).astype(np.int64)
    weight = x - low
    rows = np.arange(table.shape[0])[None, :]
    return ((1.0 - weight) * table[rows, low % bins] + weight * table[rows, (low + 1) % bins]).sum(axis=1)


def best_kernel(signal: np.ndarray, enlarged_side: int, original_side: int,
                candidates: np.ndarray, convention: str = "half_pixel") -> str:
    """Which of :data:`KERNELS` explains ``signal`` (as for :func:`offset_residuals`) best at the
    crop offsets ``candidates`` (the bilinear fit's best) under ``convention``, by the least
    residual per degree of freedom on the bicubic's window ("bilinear" for a photo narrower than
    two of them). On an unsaved bilinear edit of a 640-px photo the bilinear model leaves 0.12
    grey levels squared and the bicubics 0.2-0.65."""
    window = window_for(original_side, enlarged_side, "bicubic")
    if signal.shape[0] < 2 * window:
        return "bilinear"
    least = {name: float(offset_residuals(signal, enlarged_side, original_side, window, name, offsets=candidates,
                                          per_dof=True, convention=convention).min())
             for name in KERNELS}
    return min(least, key=lambda name: (least[name], name != "bilinear"))


def _readings(signal: np.ndarray, side0: int, factor: float, kernel: str,
              size_search: int) -> tuple[list[tuple[np.ndarray, ResizeConvention, int]], int] | None:
    """``(readings, window)``: the readings :func:`crop_offsets` keeps, best first (each one's
    residual per offset on the fine table, its convention and enlarged size), and the window
    they were fitted on; None when the photo is narrower than two windows or no size leaves the
    crop room."""
    side = signal.shape[0]
    window = window_for(side0, round(factor * side0), kernel)
    if side < 2 * window:
        return None
    starts, grams = _windows(signal, window)
    middles = starts + (window - 1) / 2.0

    def phases(resize: ResizeConvention, n: int) -> np.ndarray:
        """``(offsets, windows)``: where each window's middle samples the original, per offset."""
        return resize.position(np.arange(n - side + 1)[:, None] + middles[None, :], side0, n)

    coarse = _phase_table(grams, window, 1.0 / factor, COARSE_BINS, kernel)
    readings: list[tuple[float, float, ResizeConvention, int]] = []
    for resize in RESIZE_CONVENTIONS.values():
        centre = resize.resized_side(side0, factor)
        for n in range(max(centre - size_search, side + 1), centre + size_search + 1):
            residual = _tabled_residuals(coarse, phases(resize, n))
            readings.append((float(residual.min()), float(np.median(residual)), resize, n))
    if not readings:
        return None
    readings.sort(key=lambda r: r[0])
    least, median = max(readings[0][0], 1e-12), readings[0][1]
    excess = KEEP_LOG_LIKELIHOOD / (0.5 * EFFECTIVE_SAMPLES * max(median / least - 1.0, 1e-9))
    limit = least * (1.0 + min(max(excess, KEEP_MIN_EXCESS), 1.0))
    tables: dict[float, np.ndarray] = {}
    fine = []
    for _, _, resize, n in (r for r in readings if r[0] <= limit):
        step = resize.step(side0, n)
        if step not in tables:
            tables[step] = _phase_table(grams, window, step, FINE_BINS, kernel)
        fine.append((_tabled_residuals(tables[step], phases(resize, n)), resize, n))
    fine.sort(key=lambda r: float(r[0].min()))
    return fine, window


def crop_offsets(lines: np.ndarray, factor: float, original_side: int | None = None, *,
                 size_search: int = SIZE_SEARCH, max_samples: int = MAX_SAMPLES,
                 kernel: str | None = None) -> CropOffsets | None:
    """The likelihood of every crop offset along one axis of an enlarged-and-cropped photo.

    Every resize convention (:data:`~wildcam.camera.RESIZE_CONVENTIONS`) at the sizes next to
    the trace's factor (a reading) is scored on a coarse table of each window's residual by phase
    (:data:`COARSE_BINS`, at the step ``1 / factor``). The readings that fit nearly as well as the
    best (:data:`KEEP_LOG_LIKELIHOOD`) are read again on a fine table at their own step
    (:data:`FINE_BINS`), which gives their offsets' likelihoods, weighted by
    :data:`CONVENTION_PRIOR`. The bilinear kernel's readings come first; where a bicubic kernel
    fits the best of them better (:func:`best_kernel`), the phase is read with that kernel.

    Args:
        lines: ``(rows, side)`` grey levels along the axis (its rows for x, its columns for y;
            :func:`~wildcam.cues.resampling_signals.axis_lines`).
        factor: the axis's enlargement as the resampling trace reads it.
        original_side: the genuine frame's side (default: the photo's, the paper's edit).
        size_search: per convention, the sizes within ``size_search`` of the one whose step is
            ``1 / factor`` are tried.
        max_samples: at most this many lines are fitted.
        kernel: read with this kernel of :data:`KERNELS` (the other axis's, which one tool
            enlarged alike); default: the one that fits best (:func:`best_kernel`). A bicubic
            enlargement's phases are not the bilinear model's, which reads them no better than a
            uniform guess, some with confidence and wrongly (:data:`EFFECTIVE_SAMPLES`).

    Returns:
        None when the crop has no room (``n <= side``), the photo is narrower than two windows or
        its lines are flat (every offset fits alike); else the :class:`CropOffsets` of the
        readings kept.
    """
    rows, side = lines.shape
    side0 = side if original_side is None else int(original_side)
    if not math.isfinite(factor) or factor <= 1.0:
        return None
    signal = np.asarray(lines[:: max(1, math.ceil(rows / max_samples))], dtype=np.float64).T
    signal = signal - signal.mean()  # a new array: the caller's lines stay as they are
    read = _readings(signal, side0, factor, kernel or "bilinear", size_search)
    if read is None:
        return None
    residual, resize, n = read[0][0]
    if kernel is None:
        kernel = best_kernel(signal, n, side0, np.argsort(residual)[:GATE_CANDIDATES], resize.name)
        if kernel != "bilinear":
            read = _readings(signal, side0, factor, kernel, size_search)
            if read is None:
                return None
            residual, resize, n = read[0][0]
    fine, window = read
    least = float(residual.min())
    spread = float(np.median(residual)) - least
    if not spread > 1e-9 * (1.0 + abs(least)):  # a flat photo, or one offset only: no phase to read
        return None
    least = max(least, 1e-9 * spread)
    ratio = float(np.median(residual) / least)
    columns = math.floor((window - 1) * resize.step(side0, n)) + 2 * KERNELS[kernel][0]
    dof = max(window - columns, 1) * (side // window) * signal.shape[1]  # the fit's residual degrees of freedom
    temper = 0.5 * min(EFFECTIVE_SAMPLES * (ratio - 1.0), dof) / least
    models = [(-temper * (r - least) + math.log(CONVENTION_PRIOR[c.name]), c, m) for r, c, m in fine]
    top = max(float(ll.max()) for ll, _, _ in models)
    models.sort(key=lambda m: -float(m[0].max()))
    return CropOffsets(side0, tuple(ResizeModel(c.name, m, ll - top) for ll, c, m in models), ratio, kernel)
