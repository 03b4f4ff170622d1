"""The per-line signals an enlargement shows, and their whitened spectra
(:mod:`wildcam.cues.resampling` reads the trace from them).

The lines across an axis (:func:`axis_lines`: a photo's rows for x, its columns for y) give
per-column signals averaged over the rows: :func:`smoothness_signal`, :func:`predictor_signal`
and :func:`repeat_signal`. :func:`whitened_spectrum` divides a signal's spectrum by its fitted
power law, over the band an enlargement by :data:`MIN_FACTOR` to :data:`MAX_FACTOR` lands in,
JPEG's ``k / 8`` block harmonics left out unless one dominates; :func:`agreement_spectrum`
combines two such spectra; :func:`edge_spectrum` is the content's own periodicity, and
:func:`refined_peak` / :func:`height_near` read a spectrum at a bin.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = [
    "AGREEMENT_NYQUIST_BAND",
    "JPEG_DOMINANCE",
    "MAX_FACTOR",
    "MAX_LINES",
    "MIN_FACTOR",
    "agreement_spectrum",
    "axis_lines",
    "edge_spectrum",
    "height_near",
    "predictor_signal",
    "refined_peak",
    "repeat_signal",
    "smoothness_signal",
    "whitened_spectrum",
]

#: smallest and largest enlargement reported (alias frequencies 0.029 .. 0.5 cycles / pixel)
MIN_FACTOR = 1.03
MAX_FACTOR = 2.0
#: half-width (in cycles / pixel) of the bands around JPEG's k / 8 block harmonics, and at least
#: the Hann window's main lobe (``_MAIN_LOBE_BINS`` bins: a short axis's harmonic is wider)
_JPEG_BAND = 0.004
_MAIN_LOBE_BINS = 2
#: half-width of a band's shoulders: a strong block harmonic (a re-save at quality 75) spreads
#: past ``_JPEG_BAND`` into a skirt of bumps, so next to a band that does not count, a bin under
#: ``_SKIRT_RATIO`` of the band's peak is not a peak of its own. Measured with
#: ``bench_resampling.py``: after a re-save at quality 75, wrong factors 34-40 % -> 1 % of the
#: found axes and false alarms 1.9 % -> 0; at 90 and 95 (harmonics ~20, a detectable peak >= 10)
#: nothing changes. The skirt of a quality-75 harmonic reaches ~0.07 of its height, an
#: enlargement's peak beside a quality-95 one ~0.5
_JPEG_SHOULDER = 0.01
_SKIRT_RATIO = 0.25
#: band below 0.5 cycles / pixel left out: colour-filter and interlace patterns of genuine
#: photos show there (a TUM RGB-D frame peaks at 0.496), so enlargements over 1.96 are not seen
_NYQUIST_BAND = 0.01
#: a peak in a k / 8 band counts only if it is this many times the other two bands' peaks
JPEG_DOMINANCE = 3.0
#: grey levels: a second difference this large makes a column "unpredictable" (Kirchner's
#: p-map idea, 2008: a bounded residual measure, robust to strong edges)
_RESIDUAL_SCALE = 4.0
#: the predictor signal's neighbours (offsets in pixels); it is fitted on every
#: ``_PREDICTOR_FIT_STRIDE``-th row, or on about ``_PREDICTOR_FIT_ROWS`` rows of a larger image
_PREDICTOR_OFFSETS = (-2, -1, 1, 2)
_PREDICTOR_FIT_STRIDE = 7
_PREDICTOR_FIT_ROWS = 64
#: the Gaussian blur (pixels, along the axis) of the edge-density signal ``CONTENT_RATIO`` is
#: measured on
_CONTENT_BLUR = 1.5
#: at most this many evenly spaced rows (columns) are averaged for the x (y) axis: plenty for the
#: pattern, and a 12-megapixel photo costs what a 2-megapixel one does
MAX_LINES = 1024
#: and it is not read within this band of 0.5 cycles / pixel (enlargements over 1.92), where a
#: sensor's 2-pixel pattern raises both signals at once
AGREEMENT_NYQUIST_BAND = 0.02


def axis_lines(grey: np.ndarray, axis: int) -> np.ndarray:
    """``(rows, n)`` float32: the lines across ``axis`` of a grey image (its rows for x, its
    columns for y), at most :data:`MAX_LINES` of them, evenly spaced (every line's pattern is the
    same)."""
    g = np.asarray(grey)
    if axis == 0:
        g = g.T
    return g[:: max(1, math.ceil(g.shape[0] / MAX_LINES))].astype(np.float32)


def whitened_spectrum(signal: np.ndarray, jpeg_bands: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(freqs, spectrum / trend, usable)`` of a 1-D signal: the amplitude spectrum (Hann
    window) divided by a power law ``a f^b`` fitted in log-log space over the usable band
    (enlargements ``MIN_FACTOR .. MAX_FACTOR``, JPEG block harmonics left out of the fit). A
    harmonic's band is usable only when its peak dominates the other two, and never with
    ``jpeg_bands`` False."""
    n = len(signal)
    spectrum = np.abs(np.fft.rfft((signal - signal.mean()) * np.hanning(n)))
    freqs = np.fft.rfftfreq(n)
    usable = (freqs >= 1.0 - 1.0 / MIN_FACTOR) & (freqs <= 1.0 - 1.0 / MAX_FACTOR)
    usable &= freqs < 0.5 - _NYQUIST_BAND  # an enlargement by 2 leaves no trace; sensors' 2-pixel patterns do
    fit = usable.copy()
    band_width = max(_JPEG_BAND, _MAIN_LOBE_BINS * float(freqs[1]))
    for k in range(1, 4):
        fit &= np.abs(freqs - k / 8) > band_width
    log_spec = np.log(spectrum + 1e-12)
    design = np.column_stack([np.log(np.maximum(freqs, 1e-3)), np.ones(n // 2 + 1)])
    if fit.sum() < 3:
        return freqs, np.zeros_like(spectrum), np.zeros_like(usable)
    coef, *_ = np.linalg.lstsq(design[fit], log_spec[fit], rcond=None)
    trend = design @ coef
    trend += np.median(log_spec[fit] - trend[fit])
    whitened = np.exp(log_spec - trend)
    bands = [np.abs(freqs - k / 8) <= band_width for k in range(1, 4)]
    peaks = [float(whitened[band].max()) if band.any() else 0.0 for band in bands]
    for k, band in enumerate(bands):
        if not jpeg_bands or peaks[k] < JPEG_DOMINANCE * max(p for j, p in enumerate(peaks) if j != k):
            usable &= ~band  # a block grid's peak, or too weak to tell from one
            shoulder = np.abs(freqs - (k + 1) / 8) <= _JPEG_SHOULDER
            usable &= ~(shoulder & (whitened < _SKIRT_RATIO * peaks[k]))  # the harmonic's skirt
    return freqs, whitened, usable


def smoothness_signal(g: np.ndarray) -> np.ndarray:
    """Per column of ``g`` (``(rows, n)`` float32 grey levels): how well the mean of its two
    neighbours predicts it, averaged over the rows (``(n - 2,)``)."""
    second = g[:, 2:] - 2.0 * g[:, 1:-1] + g[:, :-2]
    # bounded so that edges do not dominate
    return np.exp(-np.square(second / _RESIDUAL_SCALE)).mean(axis=0, dtype=np.float64)


def predictor_signal(g: np.ndarray) -> np.ndarray:
    """Per column of ``g`` (``(rows, n)`` float32 grey levels): the mean over the rows of
    ``log(1 + |e|)``, ``e`` the residual of the linear predictor from the columns at +-1 and +-2
    least-squares fitted to ``g`` (``(n - 4,)``)."""
    n = g.shape[1]
    # the fit needs far fewer rows than there are
    fit = g[:: max(_PREDICTOR_FIT_STRIDE, g.shape[0] // _PREDICTOR_FIT_ROWS)].astype(np.float64)
    design = np.stack([fit[:, 2 + o : n - 2 + o].ravel() for o in _PREDICTOR_OFFSETS], axis=1)
    gram = design.T @ design
    ridge = (1e-9 * np.trace(gram) + 1e-6) * np.eye(len(_PREDICTOR_OFFSETS))  # flat images: no information
    weights = np.linalg.solve(gram + ridge, design.T @ fit[:, 2 : n - 2].ravel())
    kernel = np.zeros((1, 5), np.float32)  # correlation: residual(x) = g(x) - sum_o w_o g(x + o)
    kernel[0, 2] = 1.0
    for w, o in zip(weights, _PREDICTOR_OFFSETS, strict=True):
        kernel[0, 2 + o] = -w
    residual = np.abs(cv2.filter2D(g, cv2.CV_32F, kernel)[:, 2 : n - 2])
    residual += 1.0  # log(1 + |e|): numpy's float32 log1p measured 5x slower than its log
    return np.log(residual, out=residual).mean(axis=0, dtype=np.float64)


def repeat_signal(g: np.ndarray) -> np.ndarray:
    """Per column of ``g`` (``(rows, n)`` float32 grey levels): how often it repeats its left
    neighbour, the mean over the rows of ``exp(-d1^2)`` (``d1`` the first difference in grey
    levels), on the columns of :func:`predictor_signal` (``(n - 4,)``). A nearest-neighbour
    enlargement repeats a column every ``s`` columns."""
    first = g[:, 1:] - g[:, :-1]
    return np.exp(-np.square(first)).mean(axis=0, dtype=np.float64)[1:-2]


def agreement_spectrum(
    first: tuple[np.ndarray, np.ndarray, np.ndarray], second: tuple[np.ndarray, np.ndarray, np.ndarray],
    first_scale: float, second_scale: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(freqs, whitened, usable)`` on ``first``'s frequencies: the geometric mean of two
    signals' whitened spectra (:func:`whitened_spectrum`), each over its ``threshold_scale``
    and at its largest within one bin (their signals differ in length by a few columns), times
    ``first_scale``; usable where both are. An enlargement raises both signals at its frequency,
    where a JPEG-blurred trace may leave each under its own threshold; the noise peaks of two
    different residuals rarely coincide."""
    freqs, w1, u1 = first
    freqs2, w2, u2 = second
    nearest = np.clip(np.round(freqs / freqs2[1]).astype(int), 0, len(freqs2) - 1)

    def widened(w: np.ndarray) -> np.ndarray:
        return np.maximum.reduce([w, np.roll(w, 1), np.roll(w, -1)])

    combined = np.sqrt(widened(w1 / first_scale) * widened(w2 / second_scale)[nearest]) * first_scale
    return freqs, combined, u1 & u2[nearest] & (freqs < 0.5 - AGREEMENT_NYQUIST_BAND)


def edge_spectrum(g: np.ndarray) -> np.ndarray:
    """The whitened spectrum of the column mean of ``|d1|`` of the lines ``g`` blurred along the
    axis by :data:`_CONTENT_BLUR` (the blur removes most of the pixel-scale pattern an
    interpolation leaves, and keeps the content's edges), on the columns of
    :func:`predictor_signal`: how strongly the photo's own edges repeat, per frequency."""
    size = 2 * math.ceil(3 * _CONTENT_BLUR) + 1
    blurred = cv2.GaussianBlur(g, (size, 1), _CONTENT_BLUR)  # along the axis only: the rows are averaged
    edges = np.abs(blurred[:, 2:-1] - blurred[:, 1:-2]).mean(axis=0, dtype=np.float64)
    return whitened_spectrum(edges, jpeg_bands=False)[1]


def height_near(whitened: np.ndarray, index: int, bins: int) -> float:
    """The largest of ``whitened`` within a bin of the frequency of bin ``index`` of a spectrum
    of ``bins`` bins."""
    j = int(round(index * (len(whitened) - 1) / max(bins - 1, 1)))
    return float(whitened[max(j - 1, 0) : j + 2].max())


def refined_peak(freqs: np.ndarray, whitened: np.ndarray, i: int) -> float:
    """The frequency of the peak at bin ``i``, refined by a parabola through the log spectrum at
    ``i - 1 .. i + 1``, within (0, 0.5]."""
    peak = float(freqs[i])
    if 0 < i < len(whitened) - 1:
        a, b, c = np.log(whitened[i - 1 : i + 2])
        denom = a - 2 * b + c
        if denom < 0:
            peak += float(np.clip(0.5 * (a - c) / denom, -0.5, 0.5)) * float(freqs[1])
    return min(max(peak, 1e-6), 0.5)
