"""Tests that tell an enlargement's periodic pattern from its look-alikes.

:mod:`wildcam.cues.resampling` reads an enlargement's factor from the peak its interpolation
leaves in a column signal's spectrum. Two other things raise the same peak, and these
measurements on the photo's lines (``(rows, n)`` grey levels along one axis) tell them apart:

* an enlargement by ``s > 2`` reads as its alias ``s / (s - 1)``; the photo's band limit says
  which of the two it was (:func:`band_limit_score`, :data:`ALIAS_READINGS`);
* a shrink by ``p / q`` repeats its kernel's phases every ``p`` output pixels; only an
  enlargement makes some columns exact linear mixes of their neighbours
  (:func:`column_exactness`), and a shrink's readings lie at short whole-pixel periods
  (:func:`integer_period`);
* a pattern of the whole photo's pixel grid, resampled as a whole (an upscaled photo, or a
  camera JPEG's 8-pixel block grid after a shrink), is centred on the photo's first row and
  column, where a crop of an enlargement, cut at an offset, has its pattern at a phase the
  offset sets (:func:`origin_phase`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .resampling_signals import predictor_signal, smoothness_signal

__all__ = [
    "ALIAS_MAX_SCORE",
    "ALIAS_READINGS",
    "EXACT_FLOOR",
    "EXACT_PHASE_BINS",
    "EXACT_TAPS",
    "INTEGER_PERIOD_BINS",
    "INTEGER_PERIOD_MAX",
    "INTEGER_PERIOD_MAX_EXACTNESS",
    "MAX_EXACTNESS",
    "ORIGIN_PARTNER_MAX_SHIFT",
    "ORIGIN_PARTNER_MIN_SNR",
    "ORIGIN_PHASE_TOLERANCE",
    "ORIGIN_UNIFORM_TOLERANCE",
    "UNIFORM_MAX_EXACTNESS",
    "OriginPhase",
    "band_limit_score",
    "column_exactness",
    "harmonic_beside",
    "integer_period",
    "origin_phase",
    "phase_signals",
]

#: an enlargement by ``s > 2`` shows its pattern at the frequency of ``s / (s - 1)``. A reading
#: ``r`` within ``ALIAS_READINGS`` (an alias of 4.33-9) is taken as its alias ``r / (r - 1)``
#: when the photo's spectrum along the axis is band-limited at the alias's cut-off: its
#: :func:`band_limit_score` is under ``ALIAS_MAX_SCORE``. Measured with
#: ``scripts/fit_alias_rule.py`` (the photos of ``shared/data`` at 640 px, enlarged per axis by
#: U(1.05, 2) or U(2.2, 6) with five kernels, JPEG of quality 80-95 or none;
#: ``benchmarks/results/fit_alias_rule.txt``): on three folders no benchmark uses (cubefaces,
#: chessboard_opencv, tum_fr2_desk) 230 instead of 202 of 539 found axes get the right factor,
#: none lose it; on the seven benchmark folders 582 instead of 476 of 985, none lose it. The
#: first choice, readings up to 1.35 and -0.5 (249 and 636 right), took two HoloLens frames of
#: ``bench_resampling.py``'s paper edits (readings 1.32 and 1.34, scores -0.64 and -0.51: soft
#: 540 x 360 video frames) for enlargements by 4.1 and 3.9. Readings over 1.3 stay as read:
#: there the two cut-offs are too close for a soft genuine photo not to look band-limited.
ALIAS_READINGS = (1.125, 1.3)
ALIAS_MAX_SCORE = -0.7
#: An enlargement makes some columns exact linear combinations of their neighbours: ``n`` output
#: columns depend on about ``n / s`` input columns, so a window of them holds linear dependencies
#: (bilinear by 1.5: every third column is an exact mix of the two on each side). A shrink makes
#: fewer columns than it reads, none of them an exact mix of the others, though its kernel's phases
#: repeat just as periodically (the misreading :func:`column_exactness` guards against). Per column,
#: a linear predictor from the columns at ``+-1 .. +-EXACT_TAPS`` (and a constant) is fitted to that
#: column alone; see :func:`column_exactness`
EXACT_TAPS = 5
#: phase bins of the reading's period that :func:`column_exactness` averages the columns in
EXACT_PHASE_BINS = 8
#: grey levels added to both median residuals of :func:`column_exactness` (8-bit rounding alone
#: leaves ~0.25)
EXACT_FLOOR = 0.2
#: rows (columns) :func:`column_exactness` fits on, evenly spaced
_EXACT_LINES = 400
#: columns whose residuals :func:`column_exactness` forms at a time (two arrays of 512 x 400 float64)
_EXACT_CHUNK = 512
#: a detected axis whose :func:`column_exactness` is above this is not counted (a shrink's pattern).
#: Chosen in session 18 on the paper's edits and on shrinks of the photos of ``shared/data`` at 640
#: px (docs/model_history.md, "Session 18"; ``bench_resampling.py`` measures both)
MAX_EXACTNESS = -0.02
#: a uniform reading (a shrink's are) is not counted either when the mean of its two axes'
#: exactness is above this. Measured in session 18 on 16 photos per folder at 640 px (seed 31): of
#: 776 uniform enlargements (whole photos and centred crops of them, bilinear / bicubic / Lanczos,
#: also re-saved as JPEG at quality 90) it drops none more; of the shrinks' uniform misreadings it
#: drops 0.91 instead of 0.45 (PIL Lanczos, 5/6), 0.75 instead of 0.56 (PIL Lanczos, 25/32), 0.74
#: instead of 0.69 (OpenCV area, 0.75)
UNIFORM_MAX_EXACTNESS = -0.03
#: a reading at a short whole-pixel period, ``f = 1 - 1 / r`` within :data:`INTEGER_PERIOD_BINS`
#: frequency bins (``1 / length``) of ``k / p`` for some ``p <= INTEGER_PERIOD_MAX``, is what a shrink by
#: ``p / q`` leaves (its kernel's phases repeat every ``p`` pixels; OpenCV's area kernel at 0.9, 5/6,
#: 0.8, 0.75 reads 9/8, 5/4, 4/3, 3/2), and an enlargement by a random factor rarely gives. A uniform
#: reading (a shrink's is) at such a period on both axes counts only with an exactness under
#: :data:`INTEGER_PERIOD_MAX_EXACTNESS`; a stretch (4:3 to 16:9 is 4/3 on one axis) keeps
#: :data:`MAX_EXACTNESS`. Measured in session 29 on 6 photos per benchmark folder, per axis: of the
#: axes the trace read on their shrinks by 0.9, 5/6, 0.8, 25/32, 0.75 and 0.6 (OpenCV area, PIL
#: bicubic; 170 axes) 49 % lie at such a period, their exactness median -0.04; of the axes found on
#: three draws of the paper's edits (334) 3.3 % do, the edits' exactness median -0.14. A whole photo
#: enlarged by a simple ratio (1.5, 1.25) whose columns are not clearly exact is then calibrated as
#: it is, which is right for a whole photo and wrong for a crop of one (a digital zoom without EXIF).
#: ``bench_shrunk.py`` and ``bench_calibration.py`` measure the effect (docs/model_history.md, session 29)
INTEGER_PERIOD_MAX = 12
INTEGER_PERIOD_BINS = 0.3
INTEGER_PERIOD_MAX_EXACTNESS = -0.08
#: a reading's pattern is centred on the photo's first column (:func:`origin_phase`) when its phase
#: is within this many half-periods of it. Measured in session 37 (the photos of the benchmark
#: folders at 640 px, 15-20 per folder): whole photos enlarged by 1.25-2.5 (bicubic, bilinear)
#: lie at 0.00 +- 0.02-0.05 (96 % of 174 axes within 0.1); the paper's edits, cropped at random
#: offsets, spread evenly (20 % of 216 axes within 0.1); the 8-pixel block grid of camera JPEGs
#: shrunk by 5/6 (the ``phone_fox`` frames, 1920 -> 1600 px) within 0.1 on 83 % of 30 axes
ORIGIN_PHASE_TOLERANCE = 0.1
#: the phase of a reading measured on the other axis counts only where the pattern shows there:
#: the component over the median of its neighbours (+-30 frequency bins) at least this. The other
#: axis at a one-axis edit's reading measured a median of 1.5; a shrunk camera JPEG's 7.0 (its
#: block grid is on both axes)
ORIGIN_PARTNER_MIN_SNR = 3.0
#: ... and at the reading's own frequency, within this many of the other axis's frequency bins: a
#: uniform resize shows one frequency on both axes to the rounding of its sizes (under 0.4 bins
#: at 480 px), where two alike factors of the paper's edit (1.847 x 1.862) lie 2 bins apart and
#: the other axis's own peak would be taken for the reading's
ORIGIN_PARTNER_MAX_SHIFT = 0.5
#: a whole photo resized uniformly reads one factor on both axes to the rounding of its sizes: two
#: readings within this (``|log(sx / sy)|``) need no more (a block grid shrunk by 5/6 read 1.1765 and
#: 1.1766); two readings further apart, even within the trace's own
#: :data:`~wildcam.cues.resampling.UNIFORM_TOLERANCE` of 0.02, need one of them on the other axis too.
#: The paper's edits draw two factors alike within 0.02 about 6 % of the time; under 0.02 such a
#: pair with both phases centred by chance lost its trace (a HoloLens edit of
#: ``bench_resampling.py``, 1.157 x 1.136, at both sizes)
ORIGIN_UNIFORM_TOLERANCE = 0.005
#: where each column signal's first value lies (its column in the photo)
_SIGNAL_START = {"predictor": 2, "smoothness": 1}
#: the frequency search of :func:`origin_phase`: +-40 steps of 0.05 bins
_PHASE_SEARCH_STEPS = 40
_PHASE_SEARCH_STEP = 0.05
#: :func:`harmonic_beside`: the harmonics looked at, and how far from the frequency (bins) one
#: pulls the peak off it ...
_FOLDED_HARMONICS = 6
_FOLDED_BINS = (0.5, 2.5)
#: ... and how far (bins) it pulls it at most: a peak further from the whole-photo frequency is
#: not a whole photo's pattern (the pull measured up to 0.15 bins, bicubic; a crop of an
#: enlargement by exactly 1.5 has its peak at 1 / 3, a third of a bin from 213 / 640). Whole
#: photos enlarged (300-700 px by 1.2-1.9, 486 sizes; OpenCV bilinear and bicubic, PIL bicubic and
#: Lanczos) read within 0.009 half-periods; read at the peak, within 0.106-0.153, 3-4.5 % of them
#: over :data:`ORIGIN_PHASE_TOLERANCE` (session 39)
_PULL_BINS = 0.2
#: the neighbouring frequencies (+- bins) the component is compared with
_PHASE_NOISE_BINS = 30
#: at most this many rows (columns) of an axis, evenly spaced, are averaged by :func:`origin_phase`
_PHASE_LINES = 512
#: rows (columns) of an axis the band-limit score averages, evenly spaced
_BAND_LIMIT_LINES = 256
#: the cap on :func:`band_limit_score`'s second term (log10 units)
_HIGH_BAND_CAP = 0.75


def band_limit_score(lines: np.ndarray, reading: float) -> float:
    """How much detail ``lines`` (``(rows, n)`` grey levels along one axis) hold between the
    cut-offs of the two enlargements a trace's reading ``r`` (in ``(1, 2)``) can mean: ``r``
    itself or its alias ``a = r / (r - 1)``.

    An enlargement by ``s`` leaves almost nothing above ``0.5 / s`` cycles per pixel but the
    interpolation's weak images. With ``P`` the mean power spectrum of the lines' first
    difference (roughly flat for a natural photo), the score is
    ``log10(P_mid / P_low) + min(log10(P_mid / P_high), 0.75)``: ``mid`` the band between the
    cut-offs ``0.5 / a`` and ``0.5 / r``, ``low`` the band under ``0.5 / a``, ``high`` the band
    above ``0.5 / r``. Enlarged by ``r``, ``mid`` holds the photo's detail (the score is high);
    by ``a``, ``mid`` is nearly as empty as ``high`` and far under ``low`` (low). The second
    term is capped because a clean stopband (a cubic kernel, no JPEG) can be far emptier still
    than the kernel's weak images in ``mid``. NaN when a band is too narrow to measure."""
    g = np.asarray(lines, dtype=np.float64)
    g = g[:: max(1, math.ceil(g.shape[0] / _BAND_LIMIT_LINES))]
    d = np.diff(g, axis=1)
    n = d.shape[1]
    power = (np.abs(np.fft.rfft(d * np.hanning(n), axis=1)) ** 2).mean(axis=0)
    freqs = np.fft.rfftfreq(n)
    alias_cut, reading_cut = 0.5 * (reading - 1.0) / reading, 0.5 / reading
    bands = (
        (freqs > 0.5 * alias_cut) & (freqs < 0.9 * alias_cut),
        (freqs > 1.15 * alias_cut) & (freqs < 0.92 * reading_cut),
        (freqs > 1.1 * reading_cut) & (freqs < 0.49),
    )
    if min(int(b.sum()) for b in bands) < 3:
        return math.nan
    low, mid, high = (float(power[b].mean()) + 1e-12 for b in bands)
    return math.log10(mid / low) + min(math.log10(mid / high), _HIGH_BAND_CAP)


def column_exactness(lines: np.ndarray, reading: float) -> float:
    """How much better each column of ``lines`` (``(rows, n)`` grey levels along one axis) is
    predicted by a linear mix of its neighbours fitted to that column alone than by one mix
    fitted to all columns, in the phase of the reading ``r``'s pattern where it is best.

    Per column ``x``, least squares over the rows fit ``g[:, x] ~ c0 + sum_o c_o g[:, x + o]``
    (``o`` in ``+-1 .. +-EXACT_TAPS``), once with coefficients of its own and once with the shared
    ones; ``m_x = log10((median |e_own| + EXACT_FLOOR) / (median |e_shared| + EXACT_FLOOR))``. The
    columns are binned by their phase ``frac(x f)`` at the reading's frequency ``f = 1 - 1 / r``
    (:data:`EXACT_PHASE_BINS` bins) and the lowest bin mean is returned (log10 units: well under 0
    where some columns are exact mixes, near 0 where none is; NaN for an axis too short to fit).

    An enlargement's dependent columns are predicted to rounding, far under the shared predictor:
    on the paper's edits of the photos of ``shared/data`` (eight OpenCV and PIL kernels, and JPEG
    re-saves at quality 75-95) the median by kernel was -0.06 to -0.30 (nearest neighbour -0.76). A
    shrink's columns have no such exact mix: shrinks by 0.9 to 0.6 that the trace misread gave
    medians of -0.034 to +0.003 (session 18, docs/model_history.md).
    The median, not the mean square, is what separates them: a few strong edges dominate a mean
    square and fit better per column whatever the kernel."""
    g = np.asarray(lines, dtype=np.float64)
    g = g[:: max(1, math.ceil(g.shape[0] / _EXACT_LINES))]
    rows, n = g.shape
    offsets = np.array([o for o in range(-EXACT_TAPS, EXACT_TAPS + 1) if o != 0])
    cols = np.arange(EXACT_TAPS, n - EXACT_TAPS)
    if len(cols) < 4 * EXACT_PHASE_BINS or rows < 4 * len(offsets):
        return math.nan
    gt = np.ascontiguousarray(g.T)  # (n, rows): one line per column
    gram, moment = _neighbour_normal_equations(gt, cols, offsets)
    ridge = (1e-9 * np.trace(gram.sum(axis=0)) + 1e-6) * np.eye(len(offsets) + 1)
    own = np.linalg.solve(gram + ridge, moment[..., None])[..., 0]  # (m, k)
    shared = np.linalg.solve(gram.sum(axis=0) + ridge, moment.sum(axis=0))  # (k,)
    own_error, shared_error = np.empty(len(cols)), np.empty(len(cols))
    for start in range(0, len(cols), _EXACT_CHUNK):  # bounded memory on wide photos
        stop = min(start + _EXACT_CHUNK, len(cols))
        first, last = int(cols[start]), int(cols[stop - 1]) + 1  # the chunk's columns, a range of them
        coef = own[start:stop]
        own_residual, shared_residual = gt[first:last] - coef[:, -1:], gt[first:last] - shared[-1]
        for k, o in enumerate(offsets):
            neighbour = gt[first + o : last + o]
            own_residual -= coef[:, k : k + 1] * neighbour
            shared_residual -= shared[k] * neighbour
        own_error[start:stop] = np.median(np.abs(own_residual), axis=1)
        shared_error[start:stop] = np.median(np.abs(shared_residual), axis=1)
    ratio = np.log10((own_error + EXACT_FLOOR) / (shared_error + EXACT_FLOOR))
    frequency = 1.0 - 1.0 / reading
    phase = np.floor(np.mod(cols * frequency, 1.0) * EXACT_PHASE_BINS).astype(int)
    means = [float(ratio[phase == b].mean()) for b in range(EXACT_PHASE_BINS) if (phase == b).sum() >= 4]
    return min(means) if means else math.nan


def _neighbour_normal_equations(gt: np.ndarray, cols: np.ndarray,
                                offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(gram (m, k, k), moment (m, k))`` of the least-squares fits of :func:`column_exactness`:
    column ``x = cols[i]`` of ``gt`` (``(n, rows)``, one line per column) from its neighbours
    ``x + offsets`` and a constant (the last of the ``k = len(offsets) + 1`` regressors).

    Every entry is a sum over the rows of two columns' product, and depends only on the first
    column and their distance: with ``lag[d, j] = sum_r gt[j, r] gt[j + d, r]`` (zero past the
    end), ``gram[i, a, b] = lag[|o_a - o_b|, x + min(o_a, o_b)]``. The ``2 EXACT_TAPS + 1`` lags
    cost ``O(n rows)`` each, where the design matrices they replace cost ``O(m rows k^2)``."""
    n, rows = gt.shape
    span = 2 * EXACT_TAPS + 1
    lag = np.zeros((span, n))
    for d in range(span):
        lag[d, : n - d] = np.einsum("jr,jr->j", gt[: n - d], gt[d:])
    column_sum = gt.sum(axis=1)
    a, b = offsets[:, None], offsets[None, :]
    k = len(offsets) + 1
    gram = np.empty((len(cols), k, k))
    gram[:, :-1, :-1] = lag[np.abs(a - b)[None], cols[:, None, None] + np.minimum(a, b)[None]]
    gram[:, :-1, -1] = gram[:, -1, :-1] = column_sum[cols[:, None] + offsets[None]]
    gram[:, -1, -1] = rows
    moment = np.empty((len(cols), k))
    moment[:, :-1] = lag[np.abs(offsets)[None], cols[:, None] + np.minimum(offsets, 0)[None]]
    moment[:, -1] = column_sum[cols]
    return gram, moment


def integer_period(reading: float, length: int, max_period: int = INTEGER_PERIOD_MAX) -> tuple[int, int] | None:
    """``(k, p)`` when the pattern of the reading ``r`` on an axis of ``length`` pixels repeats every
    ``p <= max_period`` pixels: its frequency ``1 - 1 / r`` lies within :data:`INTEGER_PERIOD_BINS`
    bins (``1 / length`` cycles per pixel) of ``k / p``; else None. The smallest such ``p``.

    >>> integer_period(1.5, 640), integer_period(1.25, 640), integer_period(1.437, 640) is None
    ((1, 3), (1, 5), True)
    """
    frequency = 1.0 - 1.0 / reading
    tolerance = INTEGER_PERIOD_BINS / max(length, 1)
    for p in range(2, max_period + 1):
        k = round(frequency * p)
        if k >= 1 and abs(frequency - k / p) <= tolerance:
            return k, p
    return None


class OriginPhase(NamedTuple):
    """Where a reading's pattern lies along an axis (:func:`origin_phase`).

    Attributes:
        offset: the pattern's phase from the photo's first column, in half-periods, in
            ``[-0.5, 0.5)``: near 0 for a whole photo resampled.
        snr: the component's modulus over the median of its neighbours' (dimensionless).
        shift: how far from the reading's frequency the component was largest, in frequency
            bins (``1 / n``) of the axis.
    """

    offset: float
    snr: float
    shift: float


def origin_phase(lines: np.ndarray, reading: float, *,
                 signals: tuple[tuple[np.ndarray, np.ndarray], ...] | None = None) -> OriginPhase:
    """Where the periodic pattern of the reading ``r`` (in ``(1, 2]``, before any dealiasing) lies
    along ``lines`` (``(rows, n)`` grey levels along one axis), relative to the photo's first
    column, and how clearly the pattern shows.

    A photo resampled as a whole by the usual half-pixel convention (OpenCV, PIL, PyTorch: output
    ``x`` reads input ``(x + 0.5) / s - 0.5``) has its pattern symmetric about ``x = -0.5``: an
    enlargement's interpolation phase, and the pixel grid of the original it came from (a camera
    JPEG's 8-pixel block grid, shrunk by ``q``, lies at ``8 q k - 0.5``). Its component at the
    reading's frequency ``f = 1 - 1 / r`` then has the phase ``pi f`` or ``pi f + pi`` at
    ``x = 0``. A crop at offset ``o`` moves the pattern by ``o``, so a crop of an enlargement has
    its pattern anywhere. ``offset`` is the phase's distance from that, in half-periods, in
    ``[-0.5, 0.5)``: near 0 for a whole photo resampled.

    The component is the Hann-windowed Fourier sum of the predictor and of the smoothness signal
    (:func:`~wildcam.cues.resampling_signals.predictor_signal`,
    :func:`~wildcam.cues.resampling_signals.smoothness_signal`): each is searched for the
    frequency near ``f`` where it is largest within 2 bins (a step of 0.05 bins), and the signal
    with the clearer component is taken (``snr``, ``shift``). The phase is read at ``x = 0``, far
    from the window's centre, so it needs the frequency exactly. It is read at the peak, except
    where the peak lies within :data:`_PULL_BINS` of the whole-photo frequency ``m / n`` nearest
    it (``n`` columns) and a folded harmonic of ``m / n`` lies one or two bins beside it
    (:func:`harmonic_beside`): then at ``m / n``. A photo of ``w`` columns resized as a whole to
    ``n`` has its pattern at exactly ``(n - w) / n``, and there the harmonic pulls the windowed
    sum's peak up to 0.15 bins off, which moved the phase read at the peak by as many
    half-periods (320 -> 427 px: the 3rd harmonic at 106 / 427 beside the fundamental at
    107 / 427, 0.10; docs/model_history.md, session 39). Elsewhere the peak is kept, since a pattern a whole
    photo carries from before its last resize (a HoloLens frame's, shrunk) is centred too but not
    at any ``m / n``. A crop of an enlargement read at ``m / n`` has its phase moved by up to
    :data:`_PULL_BINS` half-periods more: as arbitrary as its offset already made it. A photo too
    short to measure gives ``OriginPhase(0.0, 0.0, 0.0)``.
    ``signals``: the axis's :func:`phase_signals` when already computed (only the shape of
    ``lines`` is then read).

    >>> import cv2
    >>> rng = np.random.default_rng(0)
    >>> photo = cv2.GaussianBlur((rng.random((200, 300)) * 255).astype(np.uint8), (0, 0), 0.8)
    >>> big = cv2.resize(photo, (450, 200), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    >>> whole = origin_phase(big, 1.5)   # the whole photo enlarged: centred on its origin
    >>> abs(whole.offset) < 0.05, whole.snr > 10, abs(whole.shift) < 0.2
    (True, True, True)
    >>> abs(origin_phase(big[:, 7:], 1.5).offset) > 0.3   # a crop 7 columns in: a third of a period off
    True
    """
    signals = phase_signals(lines) if signals is None else signals
    columns = np.shape(lines)[1]
    frequency = 1.0 - 1.0 / reading
    best = OriginPhase(0.0, 0.0, 0.0)
    for x, weighted in signals:
        n = len(x)
        search = frequency + np.arange(-_PHASE_SEARCH_STEPS, _PHASE_SEARCH_STEPS + 1) * _PHASE_SEARCH_STEP / n
        sums = np.exp(-2j * np.pi * np.outer(search, x)) @ weighted
        k = int(np.argmax(np.abs(sums)))
        neighbours = np.exp(-2j * np.pi * np.outer(frequency + np.arange(-_PHASE_NOISE_BINS, _PHASE_NOISE_BINS + 1) / n,
                                                   x)) @ weighted
        snr = float(np.abs(sums[k]) / (np.median(np.abs(neighbours)) + 1e-12))
        if snr > best.snr:
            read_at, component = float(search[k]), sums[k]
            exact = round(read_at * columns) / columns
            if abs(read_at - exact) * columns < _PULL_BINS and harmonic_beside(exact, columns):
                read_at, component = exact, np.exp(-2j * np.pi * exact * x) @ weighted
            half_periods = (float(np.angle(component)) - math.pi * read_at) / math.pi
            best = OriginPhase((half_periods + 0.5) % 1.0 - 0.5, snr, (k - _PHASE_SEARCH_STEPS) * _PHASE_SEARCH_STEP)
    return best


def harmonic_beside(frequency: float, columns: int) -> bool:
    """Whether a harmonic of ``frequency`` (cycles per pixel; the 2nd to the
    :data:`_FOLDED_HARMONICS`-th), folded back into ``[0, 0.5]``, lies within
    :data:`_FOLDED_BINS` frequency bins (``1 / columns``) of it without coinciding with it: where
    it pulls the peak of :func:`origin_phase`'s windowed sum off ``frequency``.

    >>> harmonic_beside(107 / 427, 427), harmonic_beside(160 / 480, 480)   # 320 -> 427, -> 480 px
    (True, False)
    """
    low, high = _FOLDED_BINS
    gaps = (abs(abs((k * frequency + 0.5) % 1.0 - 0.5) - frequency) * columns
            for k in range(2, _FOLDED_HARMONICS + 1))
    return any(low <= gap < high for gap in gaps)


def phase_signals(lines: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The column signals :func:`origin_phase` reads on ``lines`` (``(rows, n)`` grey levels along
    one axis; at most :data:`_PHASE_LINES` of them, evenly spaced): per signal (predictor, then
    smoothness), ``(columns, values)``, the photo columns of its values and the values less their
    mean, Hann-windowed. Signals too short to measure are left out. Computed once, they serve
    every reading on the axis."""
    g = np.asarray(lines, dtype=np.float32)
    g = g[:: max(1, math.ceil(g.shape[0] / _PHASE_LINES))]
    out = []
    for name, compute in (("predictor", predictor_signal), ("smoothness", smoothness_signal)):
        signal = compute(g)
        n = len(signal)
        if n < 2 * _PHASE_NOISE_BINS:
            continue
        out.append((np.arange(n) + _SIGNAL_START[name], np.hanning(n) * (signal - signal.mean())))
    return tuple(out)
