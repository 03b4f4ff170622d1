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
resampling trace's factor (:mod:`wildcam.cues.resampling`), on windows of
:func:`window_for` columns: the residual of a window depends only on the phase of its first column,
so one residual projector per phase of the enlarged frame serves every window and offset, and
the scores are a matrix product. What it cannot tell apart: offsets ``n / gcd(n, side0)`` apart
give the same phases (whole aliases), and offsets whose phases differ by less than the kernel's
rounding (OpenCV's bilinear weights are multiples of 1/2048) or the noise of a JPEG re-save score
alike. The answer is therefore a likelihood over the offsets, for the crop's placement to
combine with the scene's evidence (:func:`wildcam.cues.crop_position.place_principal_point`),
not a single offset.

Only the bilinear kernel is modelled; other kernels, a shrink or a re-save make the scores
flatter (:attr:`CropOffsets.log_likelihood` is tempered by how far the best fit stands out,
:data:`EFFECTIVE_SAMPLES`), so the placement then leans on its other cues.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "EFFECTIVE_SAMPLES",
    "MAX_SAMPLES",
    "MAX_WINDOW",
    "SIZE_SEARCH",
    "WINDOW",
    "CropOffsets",
    "crop_offsets",
    "offset_residuals",
    "window_for",
]

#: columns per window of :func:`offset_residuals` (the residual projector's size), at least; a
#: window of ``L`` enlarged columns spans about ``L / s + 2`` original ones, so it leaves a
#: residual only when that is fewer than ``L``: :func:`window_for` widens it for small factors
WINDOW = 16
#: the widest window :func:`window_for` gives (enlargements under about 1.07)
MAX_WINDOW = 64
#: at most this many lines (rows for the x axis) are fitted, evenly spaced
MAX_SAMPLES = 256
#: enlarged sizes ``round(factor * side0) +- SIZE_SEARCH`` are tried (the trace's factor gives the
#: size exactly on 90 % of the paper's edits' axes, within one pixel on 95 %)
SIZE_SEARCH = 1
#: the log-likelihood of an offset is ``-N / 2`` times its residual's excess over the best
#: offset's, relative to the best's: a Gaussian model of the residual with the best fit's
#: variance, tempered, since 8-bit rounding and a JPEG re-save are neither independent nor
#: Gaussian. ``N = EFFECTIVE_SAMPLES * (ratio - 1)``, ``ratio`` the median offset's residual over
#: the best's: a fit that stands out from the typical offset is trusted more. Fitted on folders no
#: benchmark uses (``tum_fr2_desk``, ``chessboard_opencv``, ``phone_fox``, ``cubefaces``; 10
#: photos each, the paper's edit, unsaved and saved at JPEG quality 90): the mean log posterior
#: of the true offset is -0.94 / -2.44 (unsaved / quality 90), against -1.53 / -2.63 for the best
#: constant ``N`` (300) and about -5.5 for a uniform guess
EFFECTIVE_SAMPLES = 1000.0
#: ridge on the design's normal equations (weights are at most 1): keeps a window whose phases
#: use one source column fewer than the widest regular
_RIDGE = 1e-6


@dataclass(frozen=True)
class CropOffsets:
    """The likelihood of each crop offset along one axis (:func:`crop_offsets`).

    Attributes:
        enlarged_side: ``n``, the enlarged frame's side in pixels that fits best.
        original_side: ``side0``, the genuine frame's side the factor refers to.
        offsets: ``(K,)`` int, every offset ``0 .. n - side`` the crop allows, in the enlarged
            frame's pixels.
        log_likelihood: ``(K,)`` tempered log-likelihood of each offset, 0 at the best.
        residual_ratio: the median offset's residual over the best's (1: the phase says nothing).
    """

    enlarged_side: int
    original_side: int
    offsets: np.ndarray
    log_likelihood: np.ndarray
    residual_ratio: float

    @property
    def scale(self) -> float:
        """The enlargement ``n / side0`` of the best size."""
        return self.enlarged_side / self.original_side

    def principal_points(self, original_centre: float) -> np.ndarray:
        """``(K,)`` the photo's principal point for each offset, pixels: ``(c0 + 0.5) s - 0.5 - o``."""
        return (original_centre + 0.5) * self.scale - 0.5 - self.offsets

    @property
    def best_offset(self) -> int:
        """The offset of highest likelihood."""
        return int(self.offsets[int(np.argmax(self.log_likelihood))])


def _residual_projectors(window: int, original_side: int, enlarged_side: int, starts: np.ndarray) -> np.ndarray:
    """``(T, window, window)``: ``I - D (D^T D)^-1 D^T`` for the bilinear design ``D`` of
    ``window`` consecutive enlarged-frame columns ``starts[t] ..`` of an enlargement
    ``original_side -> enlarged_side``; beyond the original's first and last column the
    nearest is repeated, as OpenCV does."""
    u = (starts[:, None] + np.arange(window)[None, :] + 0.5) * (original_side / enlarged_side) - 0.5
    u = np.clip(u, 0.0, original_side - 1.0)
    u = u - np.floor(u[:, :1])
    first = np.floor(u).astype(np.int64)
    weight = u - first
    width = int(first.max()) + 2
    design = np.zeros((len(starts), window, width))
    t, i = np.meshgrid(np.arange(len(starts)), np.arange(window), indexing="ij")
    design[t, i, first] = 1.0 - weight
    design[t, i, first + 1] = weight
    normal = np.einsum("tlm,tln->tmn", design, design) + _RIDGE * np.eye(width)
    projector = design @ np.linalg.solve(normal, np.transpose(design, (0, 2, 1)))
    return np.eye(window)[None] - projector


def window_for(original_side: int, enlarged_side: int) -> int:
    """The window :func:`crop_offsets` fits an enlargement ``original_side -> enlarged_side`` on:
    wide enough that the original's columns under it number at most ``L - 2``, within
    :data:`WINDOW` .. :data:`MAX_WINDOW`.

    >>> window_for(640, 960), window_for(640, 704), window_for(640, 650)
    (16, 44, 64)
    """
    spare = 1.0 - original_side / enlarged_side
    return MAX_WINDOW if spare <= 0 else int(min(MAX_WINDOW, max(WINDOW, math.ceil(4.0 / spare))))


def offset_residuals(signal: np.ndarray, enlarged_side: int, original_side: int,
                     window: int = WINDOW) -> np.ndarray:
    """``(n - side + 1,)``: for each crop offset ``o``, the squared residual of ``signal``
    (``(side, samples)``: the photo's columns as rows) in the span of the bilinear enlargement
    ``original_side -> enlarged_side`` cropped at ``o``, summed over windows of ``window`` columns."""
    side = signal.shape[0]
    starts = np.arange(0, side - window + 1, window)
    blocks = np.stack([signal[s:s + window] for s in starts])  # (J, window, samples)
    grams = blocks @ np.transpose(blocks, (0, 2, 1))  # (J, window, window)
    phases = np.arange(0, enlarged_side - window + 1)
    projectors = _residual_projectors(window, original_side, enlarged_side, phases.astype(np.float64))
    scores = projectors.reshape(len(phases), -1) @ grams.reshape(len(starts), -1).T  # (T, J)
    offsets = np.arange(0, enlarged_side - side + 1)
    return scores[offsets[:, None] + starts[None, :], np.arange(len(starts))[None, :]].sum(axis=1)


def crop_offsets(lines: np.ndarray, factor: float, original_side: int | None = None, *,
                 size_search: int = SIZE_SEARCH, max_samples: int = MAX_SAMPLES) -> CropOffsets | None:
    """The likelihood of every crop offset along one axis of an enlarged-and-cropped photo.

    Args:
        lines: ``(rows, side)`` grey levels along the axis (its rows for x, its columns for y;
            :func:`~wildcam.cues.resampling_signals.axis_lines`).
        factor: the axis's enlargement as the resampling trace reads it.
        original_side: the genuine frame's side (default: the photo's, the paper's edit).
        size_search: sizes ``round(factor * original_side) +- size_search`` are tried.
        max_samples: at most this many lines are fitted.

    Returns:
        None when the crop has no room (``n <= side``), the photo is narrower than two windows or
        its lines are flat (every offset fits alike); else the :class:`CropOffsets` of the
        best-fitting size.
    """
    rows, side = lines.shape
    side0 = side if original_side is None else int(original_side)
    if not math.isfinite(factor) or factor <= 1.0:
        return None
    signal = np.asarray(lines[:: max(1, math.ceil(rows / max_samples))], dtype=np.float64).T
    signal = signal - signal.mean()
    centre = round(factor * side0)
    best: tuple[float, int, np.ndarray] | None = None
    for n in range(centre - size_search, centre + size_search + 1):
        window = window_for(side0, n)
        if n <= side or side < 2 * window:
            continue
        residual = offset_residuals(signal, n, side0, window)
        if best is None or residual.min() < best[0]:
            best = (float(residual.min()), n, residual)
    if best is None:
        return None
    least, n, residual = best
    spread = float(np.median(residual)) - least
    if not spread > 1e-9 * (1.0 + least):  # a flat photo, or one offset only: no phase to read
        return None
    least = max(least, 1e-9 * spread)
    ratio = float(np.median(residual) / least)
    log_likelihood = -0.5 * EFFECTIVE_SAMPLES * (ratio - 1.0) * (residual - residual.min()) / least
    return CropOffsets(n, side0, np.arange(len(residual)), log_likelihood, ratio)
