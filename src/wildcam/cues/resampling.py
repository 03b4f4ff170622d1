"""The trace an upsampling leaves: per-axis resize factors of a photo that was enlarged.

A photo enlarged along x by a factor ``s`` (bilinear, bicubic, ...) takes each output column
from input position ``u = (x + 0.5) / s - 0.5``. How much the interpolation smooths a column
depends on the fractional part of ``u``, which repeats every ``s`` output columns, so the
local contrast of the second derivative varies periodically along x with frequency ``1 / s``
cycles per pixel. Sampled at whole pixels, a frequency in ``(0.5, 1)`` shows up at its alias
``1 - 1 / s``; the peak of the spectrum of the column-averaged ``|d2 I / dx2|`` therefore
gives ``s = 1 / (1 - f_peak)`` (Gallagher, "Detection of linear and cubic interpolation in
JPEG compressed images", CRV 2005; Popescu & Farid 2005). A crop moves the phase of that
pattern, not its frequency, so the factor survives the paper's edit (resize each axis by
``U(1, 2)``, crop back).

What it can and cannot see:

* it measures enlargements by ``1.03 < s < 1.96`` per axis. ``s`` and ``s / (s - 1)`` alias to
  the same frequency, and the periodic pattern cannot tell them apart; the photo's band limit
  can (an enlargement by ``s`` leaves no detail above ``0.5 / s`` cycles per pixel), so a reading
  of 1.125-1.3 is taken as its alias, an enlargement by 4.33-9, when the photo holds no detail
  between the two cut-offs (:func:`~wildcam.cues.resampling_checks.band_limit_score`,
  :data:`~wildcam.cues.resampling_checks.ALIAS_READINGS`). Enlargements by
  2-4.33 still read as ``s / (s - 1)``, and the alias's detection is only as good as the photo
  is sharp (a soft video frame never shows a band limit); factors under 1.03 are
  indistinguishable from a genuine photo;
* how clearly it shows depends on the interpolation. Measured on the paper's edits of the photos
  of ``shared/data`` at a long side of 640 (``bench_resampling.py --interpolations``; photos
  found / found axes with a factor within 2 %): bilinear (OpenCV, PIL) and OpenCV's area
  1.00 / 0.99-1.00, bicubic (OpenCV, PIL) 0.98-1.00 / 0.99, PIL's Lanczos 0.99 / 0.98,
  OpenCV's Lanczos-4 0.97 / 0.93, nearest 0.99 / 0.93. With the fixed predictor alone (before
  the other two signals) bicubic was found in 0.53 (OpenCV), Lanczos in 0.18-0.24 and nearest
  in 0.13 of them;
* the original's JPEG block grid is enlarged with the photo (peaks at ``k / (8 s)``) and can be
  read instead of the interpolation's peak, mostly by the fitted predictor on large photos with
  small enlargements: at their stored size (1600 px), 7 % of Strecha's detected axes got such a
  wrong factor (a rule preferring the other signal's reading when a peak lies on such a
  harmonic fixed some and broke more; not kept);
* a crop alone, and a photo whose pixels were replaced by a new encoding that erased the
  pattern, leave no trace: then no factor is reported and the other cues decide;
* shrinking is not always traceless: a shrink by ``p / q`` in lowest terms repeats the kernel's
  phases every ``p`` output pixels, the pattern of an enlargement by ``1 / (1 - 1 / p)``. What
  tells the two apart is that an enlargement makes some columns exact linear mixes of their
  neighbours (more output columns than input ones) and a shrink makes none
  (:func:`column_exactness`); a reading without such columns does not count. Measured with
  ``bench_resampling.py --downscales`` (genuine photos at a long side of at most 640, mean over
  folders), the share of shrunk photos still misread, OpenCV area / PIL bicubic, with the check
  (without it): 0.9 -> 0.08 / 0.15 (0.62 / 0.33), 5/6 (1920 px to 1600) -> 0.14 / 0.07 (0.68 /
  0.20), 0.75 -> 0.09 / 0.12 (0.51 / 0.20), 0.6 -> 0.01 / 0.03 (0.24 / 0.16); unshrunk 0 (0.007).
  Since session 29 a uniform reading at such a short whole-pixel period needs clearly exact
  columns (:func:`integer_period`, :data:`INTEGER_PERIOD_MAX_EXACTNESS`; before it OpenCV area
  measured 0.14 at 0.9, 0.16 at 5/6 and 0.15 at 0.75).
  Of the paper's edits' enlarged axes 0.3-2.3 % fewer are found (``bench_resampling.py``:
  0.985 -> 0.982 at the stored size, 0.730 -> 0.707 after a JPEG re-save at quality 90). The
  strength, the band limit above the reading's cut-off and the shape of the folded pattern do
  not separate them (session 17, docs/model_history.md);
* the strongest peak is taken as the enlargement's. A genuine periodic pattern enlarged along
  with the photo (a sensor's 2-pixel pattern, at ``0.5 / s``) can outgrow it: measured on
  ``shared/data``, 2 % of the detected axes, all from one camera (TUM RGB-D), got a wrong factor;
* JPEG's 8 x 8 block grid puts peaks at 1/8, 2/8 and 3/8 cycles per pixel, where enlargements by
  8/7, 4/3 and 8/5 also land (a 4:3 to 16:9 stretch is 4/3). A peak there counts only when it
  dominates the other two by :data:`~wildcam.cues.resampling_signals.JPEG_DOMINANCE`, which a
  block grid does not do (measured on the JPEG photos of ``shared/data``: at most 2.6). Within
  about 0.02 of those factors the pattern's own harmonics also fall on the bands, and one of them
  can be read instead of the fundamental (found by a property test at 1.598, read as 1.139).

Three per-column signals are measured, each averaged over the rows, and a fourth combines two
of them; an axis counts when any shows a peak (:data:`SIGNALS`; the one furthest over its
threshold gives the factor):

* ``smoothness``: the mean of ``exp(-(d2 / 4)^2)``, how well a column is predicted by the mean
  of its two neighbours (bounded, so strong edges do not dominate; after Kirchner, "Fast and
  reliable resampling detection by spectral analysis of fixed linear predictor residue", 2008).
  Bilinear and area enlargements show best here;
* ``predictor``: the mean of ``log(1 + |e|)``, ``e`` the residual of the linear predictor from
  the neighbours at +-1 and +-2 that is least-squares fitted to the image itself (after Popescu
  & Farid, "Exposing digital forgeries by detecting traces of resampling", 2005, without their
  EM). The fitted predictor matches a sharper kernel, so bicubic and Lanczos enlargements,
  which the fixed one hardly sees, show here;
* ``repeat``: the mean of ``exp(-d1^2)``, how often a column repeats its neighbour, which a
  nearest-neighbour enlargement does every ``s`` columns;
* ``agreement``: not a signal of its own but the geometric mean of the smoothness and predictor
  spectra, each in units of its threshold (:func:`agreement_spectrum`). A JPEG re-save blurs an
  enlargement's peak in both, often under each one's threshold, at the same frequency, where
  the two residuals' noise peaks seldom coincide. It only adds what the other signals miss
  (:func:`_strongest`). Measured in session 35 (``bench_resampling.py``, the paper's edits
  re-saved as JPEG): photos found at quality 90 0.845 -> 0.911 at the stored size and 0.833 ->
  0.906 at 640 px (factors right 0.973 -> 0.977, 0.980 -> 0.983), at 75 0.447 -> 0.469 and
  0.345 -> 0.388; false alarms on genuine photos as stored and at 640 px unchanged, re-saved at
  the stored size 0.007 -> 0.014 (one exif_consumer photo). The cost is on genuine photos
  shrunk by 0.9 or 0.8 (``--downscales``): 0.01-0.017 more of them misread, most of them TUM
  frames, whose sensor's 2-pixel pattern lands at ``1 - 0.5 / ratio``.

Once one axis counts, the other counts from a weaker peak: in the same signal when it dominates
its runner-up (:func:`_promoted`), or in the predictor or the agreement, whichever signal found
the first axis, from 0.6 of that signal's threshold with a runner-up of at most 0.6 of its
height (:func:`_promoted_across`, session 36). A JPEG re-save often leaves the first axis in one
signal and the second just short in another. Measured with ``bench_resampling.py`` (the paper's
edits; stored size / 640 px), enlarged axes found after a re-save at quality 90 0.760 -> 0.807 /
0.765 -> 0.830 (factors right 0.977 -> 0.979 / 0.983 -> 0.985), at 75 0.348 -> 0.370 / 0.262 ->
0.318, unsaved 0.982 / 0.961 -> 0.965; false alarms on genuine photos unchanged. Genuine photos
shrunk are misread less often (``--downscales``, every cell the same or lower, e.g. OpenCV area
at 5/6 0.133 -> 0.110): a shrink's pattern read on one axis now shows on the other too, and
such a uniform reading needs exact columns.

A trace whose pattern is centred on the photo's first row and column is set aside
(:func:`resampled_as_a_whole`, session 37): the whole photo was resampled, not cropped from an
enlargement. An upscaled whole photo puts its pattern there, and so does a camera JPEG shrunk
as a whole, whose 8-pixel block grid the trace reads as an enlargement by ``1 / (1 - 1 / (8 q))``
(1.1765 for 1920 -> 1600 px); the paper's edit, cut at a random offset, puts it anywhere. The
calibration then takes the photo as it is, which is right for both (a whole photo upscaled has
the K of its own frame). A digital zoom made the way phones make it, the centre cut first and
then enlarged, looks the same and is taken as a genuine photo too: without EXIF its focal is
then ``1 / factor`` of the truth (``bench_upscaled.py --zoom --crop-first``).

A peak's strength is its height over a power law fitted to the spectrum (a whitened height, so
the natural fall-off of image spectra does not count; the signals and their spectra are
:mod:`wildcam.cues.resampling_signals`); each signal has its own threshold,
chosen so that genuine photos raise as few alarms as with the first signal alone.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import resize_transform
from .crop_phase import CropOffsets, crop_offsets
from .lines import to_grey
from .resampling_checks import (
    ALIAS_MAX_SCORE,
    ALIAS_READINGS,
    INTEGER_PERIOD_MAX_EXACTNESS,
    MAX_EXACTNESS,
    ORIGIN_PARTNER_MAX_SHIFT,
    ORIGIN_PARTNER_MIN_SNR,
    ORIGIN_PHASE_TOLERANCE,
    ORIGIN_UNIFORM_TOLERANCE,
    UNIFORM_MAX_EXACTNESS,
    OriginPhase,
    band_limit_score,
    column_exactness,
    integer_period,
    origin_phase,
    phase_signals,
)
from .resampling_signals import (
    agreement_spectrum,
    axis_lines,
    edge_spectrum,
    height_near,
    predictor_signal,
    refined_peak,
    repeat_signal,
    smoothness_signal,
    whitened_spectrum,
)

__all__ = [
    "INTERPOLATED_MIN_LEVELS",
    "INTERPOLATING_SIGNALS",
    "SIGNALS",
    "TRACE_MIN_JPEG_QUALITY",
    "WHOLE_PHOTO_REASON",
    "AxisTrace",
    "ColumnSignal",
    "ResamplingTrace",
    "axis_trace",
    "detect_resampling",
    "grey_levels",
    "jpeg_caveat",
    "predictor_signal",
    "repeat_signal",
    "resampled_as_a_whole",
    "smoothness_signal",
    "undo_enlargement",
    "undone_geometry",
    "undoes_enlargement",
]

#: a peak this strong (whitened height) counts as a trace on its own. 16 until session 10; at
#: 12.8 (``bench_resampling.py``, means over the benchmark folders), edits re-saved as JPEG are
#: found far more often (quality 90: 0.737 -> 0.857 of the photos; 75: 0.310 -> 0.447; 95: 0.945
#: -> 0.968) and genuine photos at their stored size raise 1.4 % alarms instead of 0.7 % (one
#: more exif_consumer photo, a Canon SD300 frame that the camera shrank itself); at 640 px and
#: after a re-save the alarms are unchanged. In ``bench_calibration.py`` (12 per folder) edited
#: ``--camera full`` e_f went 0.275 -> 0.257 for edits saved at quality 90 and 0.215 -> 0.219
#: for uncompressed ones; genuine rows unchanged.
DEFAULT_MIN_STRENGTH = 12.8
#: the strength (as :data:`DEFAULT_MIN_STRENGTH`) a trace must reach on one axis to overrule EXIF
#: that describes the photo's own frame (the camera's focal for the frame as shot): the former
#: default. A weaker trace on such a photo is set aside (:meth:`ResamplingTrace.set_aside`) by
#: :func:`wildcam.staging.trace_for_calibration`: it is the one false alarm the lower threshold
#: added on the benchmark folders, and edits that keep their EXIF are rare
EXIF_FRAME_MIN_STRENGTH = 16.0
#: once one axis shows a trace, the other's peak counts from this height if it is at least
#: ``SECOND_AXIS_DOMINANCE`` times its runner-up: measured on the paper's edits of the photos of
#: ``shared/data`` (84 second axes missed at 16), this recovers 28 with no wrong factor and no
#: genuine photo affected (1.5 times: 37 recovered, 4 wrong)
SECOND_AXIS_MIN_STRENGTH = 6.0
SECOND_AXIS_DOMINANCE = 2.5
#: and, in any of :data:`SECOND_AXIS_SIGNALS`, from this share of that signal's detection threshold
#: (its ``margin``) if its runner-up is at most ``SECOND_AXIS_MAX_RUNNER_UP`` of it, whichever
#: signal found the first axis (:func:`_promoted_across`). A JPEG re-save often leaves the first
#: axis in one signal and the second just short in another
SECOND_AXIS_MIN_MARGIN = 0.6
SECOND_AXIS_MAX_RUNNER_UP = 0.6
SECOND_AXIS_SIGNALS = ("predictor", "agreement")
#: axes shorter than this give too few periods to trust
MIN_LENGTH = 64
#: a peak whose frequency the photo's own edge density repeats at more than this share of its
#: height is the content's period (a page of text, tiles seen square on), not an enlargement's.
#: Measured with ``_CONTENT_BLUR`` 1.5: the tables of ``bench_resampling.py`` (every kernel) are
#: unchanged by it, and on 11 synthetic text pages and brick walls (line spacing 14-40 px,
#: period 8-32 px) the photos the trace read as enlarged went from 10 to 2 (brick walls of 24 and
#: 32 px remain). On 1 205 strong axes of the paper's edits of ``shared/data`` (five kernels) the
#: share is 0.52 at the 99th percentile and 5 (0.4 %) exceed it
CONTENT_RATIO = 0.8
#: largest ``|log(sx / sy)|`` of a uniform enlargement (the factors are good to ~1 %)
UNIFORM_TOLERANCE = 0.02


@dataclass(frozen=True)
class AxisTrace:
    """The strongest periodic trace along one axis.

    ``factor``: the enlargement it implies (``1 / (1 - f)``); ``strength``: the peak's whitened
    height (dimensionless); ``detected``: whether it counts (see :func:`detect_resampling`);
    ``runner_up``: the whitened height of the strongest other peak (3 bins or more away);
    ``signal``: the column signal it was found in (a key of :data:`SIGNALS`);
    ``content``: the whitened height, at the same frequency, of the photo's own edge density
    (the column mean of ``|d1|`` after a slight blur) over ``strength``: above
    :data:`CONTENT_RATIO` the peak is the content's own period (text lines, tiles), not an
    enlargement's, and does not count (0 when it was not needed); ``aliased``: ``factor`` is
    over 2, the alias ``r / (r - 1)`` of the peak's reading ``r`` (see :func:`band_limit_score`);
    ``offsets``: the likelihood of each crop offset the axis's interpolation phase gives
    (:func:`~wildcam.cues.crop_phase.crop_offsets`), for a detected axis read within 2 of a
    trace :func:`detect_resampling` kept; None otherwise.
    """

    factor: float
    strength: float
    detected: bool
    runner_up: float = 0.0
    signal: str = "smoothness"
    content: float = 0.0
    aliased: bool = False
    exactness: float = math.nan
    offsets: CropOffsets | None = dataclasses.field(default=None, compare=False, repr=False)

    def same_factor(self, other: AxisTrace) -> bool:
        """Whether ``other`` reads the same factor (``|log ratio| <= UNIFORM_TOLERANCE``)."""
        return abs(math.log(self.factor / other.factor)) <= UNIFORM_TOLERANCE

    @property
    def reading(self) -> float:
        """The factor as the spectrum read it, in ``(1, 2]``: ``factor`` before any dealiasing (the
        alias map ``r -> r / (r - 1)`` is its own inverse)."""
        return self.factor / (self.factor - 1.0) if self.aliased else self.factor

    @property
    def margin(self) -> float:
        """``strength`` over its signal's detection threshold at the default strength (1: on it)."""
        return self.strength / (DEFAULT_MIN_STRENGTH * SIGNALS[self.signal].threshold_scale)


@dataclass(frozen=True)
class ResamplingTrace:
    """Per-axis enlargement of a photo, ``x`` (width) and ``y`` (height)."""

    x: AxisTrace
    y: AxisTrace
    #: why a detected trace was set aside (:meth:`set_aside`), else None
    set_aside_because: str | None = None

    @property
    def detected(self) -> bool:
        """Whether either axis shows an enlargement."""
        return self.x.detected or self.y.detected

    @property
    def peak_strength(self) -> float:
        """The strength of the strongest detected axis, in units of the smoothness signal's
        threshold scale (comparable with :data:`DEFAULT_MIN_STRENGTH`), 0 when none is."""
        return max((a.strength / SIGNALS[a.signal].threshold_scale for a in (self.x, self.y) if a.detected),
                   default=0.0)

    def set_aside(self, reason: str) -> ResamplingTrace:
        """This trace with neither axis counted, and ``reason`` recorded."""
        return ResamplingTrace(dataclasses.replace(self.x, detected=False), dataclasses.replace(self.y, detected=False),
                               reason)

    @property
    def beyond_2x(self) -> bool:
        """Whether an axis reads as enlarged by more than 2 (its reading's alias, see
        :data:`ALIAS_READINGS`): past the paper's edits (enlarge by up to 2, crop back), most
        likely a whole photo upscaled, not a crop of one."""
        return self.x.aliased or self.y.aliased

    @property
    def uniform(self) -> bool:
        """Whether both axes show one enlargement (``|log(sx / sy)| <= UNIFORM_TOLERANCE``): a
        digital zoom, which keeps square pixels."""
        return self.x.detected and self.y.detected and self.x.same_factor(self.y)

    @property
    def offsets(self) -> tuple[CropOffsets | None, CropOffsets | None]:
        """``(x, y)``: each axis's :attr:`AxisTrace.offsets`, the likelihood of its crop offsets."""
        return self.x.offsets, self.y.offsets

    @property
    def scale(self) -> tuple[float, float]:
        """``(sx, sy)``: the enlargement per axis, 1 where none was detected."""
        return (self.x.factor if self.x.detected else 1.0, self.y.factor if self.y.detected else 1.0)

    def as_dict(self, jpeg_quality: int | None = None) -> dict[str, object]:
        """The JSON report of the trace; ``jpeg_quality``: the photo file's
        (:attr:`~wildcam.io.LoadedImage.jpeg_quality`), reported with what it means for the trace
        (:func:`jpeg_caveat`)."""
        out: dict[str, object] = {
            "detected": self.detected,
            "scale": [round(v, 4) for v in self.scale],
            "strength": [round(self.x.strength, 2), round(self.y.strength, 2)],
            "signal": [self.x.signal, self.y.signal],
        }
        exactness = [a.exactness for a in (self.x, self.y)]
        if not all(math.isnan(v) for v in exactness):
            out["exactness"] = [None if math.isnan(v) else round(v, 3) for v in exactness]
        if self.beyond_2x:
            out["beyond_2x"] = [self.x.aliased, self.y.aliased]
        if self.set_aside_because:
            out["set_aside"] = self.set_aside_because
        return {**out, **jpeg_caveat(self, jpeg_quality)}


@dataclass(frozen=True)
class ColumnSignal:
    """A per-column signal the trace is looked for in, and its detection thresholds: a peak
    counts from ``threshold_scale`` times the requested ``min_strength`` (on its own) or from
    ``second_axis_min_strength`` (on the second axis, see :func:`detect_resampling`).
    ``reads_jpeg_bands``: whether a peak dominating JPEG's ``k / 8`` bands may count.
    ``agrees``: instead of a column signal of its own, the geometric mean of these two signals'
    whitened spectra, each in units of its threshold (:func:`agreement_spectrum`); ``compute`` is
    then unused."""

    compute: Callable[[np.ndarray], np.ndarray]
    threshold_scale: float
    second_axis_min_strength: float
    reads_jpeg_bands: bool = True
    agrees: tuple[str, str] | None = None


#: the agreement signal's threshold scale (:func:`agreement_spectrum`): its height is in the
#: smoothness signal's units, and a peak both interpolating signals show at once counts from
#: this share of the smoothness signal's threshold
AGREEMENT_THRESHOLD_SCALE = 0.75
#: the column signals, by name (see the module docstring). The predictor's threshold (10 at the
#: default of 16 then, 8 now) was set on the photos of ``shared/data`` (``bench_resampling.py``): with it, the
#: genuine photos of the benchmark folders raise the alarms of the smoothness signal alone (0.7 %
#: at their stored size: one digitally zoomed consumer photo) and that photo at 640 px too; the
#: frames of ``phone_fox`` (left out there: distorted) show one factor, 1.176 along y, in 39 of
#: 50 (13 with the smoothness signal alone): the 8-pixel JPEG block grid of 1920-px frames shrunk
#: to 1600 (period 6.67), which :func:`resampled_as_a_whole` sets aside since session 37. The
#: predictor's block-grid peaks can dominate the other two bands (phone video frames shrunk to
#: 640 px peaked at 2 / 8), so it never reads the JPEG bands: factors near 8/7, 4/3 and 8/5 are
#: left to the smoothness.
#: The repeat signal (nearest-neighbour enlargements) at the default threshold raised no alarm on
#: any photo of ``shared/data`` that the other two do not
SIGNALS: dict[str, ColumnSignal] = {
    "smoothness": ColumnSignal(smoothness_signal, 1.0, SECOND_AXIS_MIN_STRENGTH),
    "predictor": ColumnSignal(predictor_signal, 0.625, SECOND_AXIS_MIN_STRENGTH, reads_jpeg_bands=False),
    "repeat": ColumnSignal(repeat_signal, 1.0, SECOND_AXIS_MIN_STRENGTH, reads_jpeg_bands=False),
    "agreement": ColumnSignal(smoothness_signal, AGREEMENT_THRESHOLD_SCALE, SECOND_AXIS_MIN_STRENGTH,
                              reads_jpeg_bands=False, agrees=("smoothness", "predictor")),
}
#: the signals of an interpolating enlargement (bilinear, bicubic, ...), which makes grey levels
#: between its neighbours': an image of at most :data:`INTERPOLATED_MIN_LEVELS` - 1 grey levels
#: (a bilevel scan, a dithered 1-bit image) cannot show one, only the repeats of a
#: nearest-neighbour enlargement. Measured: the 1-bit Floyd-Steinberg dither of the sample photo
#: read as enlarged 1.92x along x by the predictor (strength 8.1 against its threshold of 8), and
#: ``--camera auto`` answered fx / fy = 1.9
INTERPOLATING_SIGNALS = ("smoothness", "predictor", "agreement")
INTERPOLATED_MIN_LEVELS = 3


def axis_trace(
    grey: np.ndarray, axis: int, min_strength: float = DEFAULT_MIN_STRENGTH, signal: str = "smoothness"
) -> AxisTrace:
    """The trace along ``axis`` (1: x, across columns; 0: y, across rows) of an ``(H, W)`` grey
    image in grey levels (0..255), in the column signal ``signal`` (a key of :data:`SIGNALS`);
    ``detected`` when its strength reaches ``min_strength`` times the signal's
    ``threshold_scale``."""
    g = axis_lines(grey, axis)
    return _signal_trace(g, signal, min_strength, functools.cache(lambda: edge_spectrum(g)))


def _signal_trace(
    g: np.ndarray, signal: str, min_strength: float, edges: Callable[[], np.ndarray],
    spectra: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> AxisTrace:
    """:func:`axis_trace` on prepared lines ``g`` (:func:`axis_lines`); ``edges()`` gives their
    :func:`edge_spectrum`, computed only when a peak is strong enough to need it (and, by the
    caller, once for all signals). ``spectra``: the signals' whitened spectra by name, filled in
    and reused (an agreement signal combines two)."""
    column = SIGNALS[signal]
    if g.shape[1] - 4 < MIN_LENGTH or g.shape[0] < 2:
        return AxisTrace(1.0, 0.0, False, signal=signal)
    spectra = {} if spectra is None else spectra
    freqs, whitened, usable = _signal_spectrum(g, signal, spectra)
    if not usable.any():
        return AxisTrace(1.0, 0.0, False, signal=signal)
    i = int(np.argmax(np.where(usable, whitened, -np.inf)))
    if column.agrees is None:
        peak = refined_peak(freqs, whitened, i)
    else:  # the combined spectrum is widened by a bin: the stronger signal's own peak says where
        own = [spectra[name] for name in column.agrees]
        heights = []
        for (f, w, _), name in zip(own, column.agrees, strict=True):
            j = int(round(float(freqs[i]) / float(f[1])))
            j = max(j - 1, 0) + int(np.argmax(w[max(j - 1, 0) : j + 2]))
            heights.append((float(w[j]) / SIGNALS[name].threshold_scale, f, w, j))
        _, f, w, j = max(heights, key=lambda h: h[0])
        peak = refined_peak(f, w, j)
    strength = float(whitened[i])
    others = np.where(usable, whitened, 0.0)
    others[max(i - 3, 0) : i + 4] = 0.0
    threshold = min_strength * column.threshold_scale
    floors = [threshold, column.second_axis_min_strength]  # under every floor the content need not be read
    if signal in SECOND_AXIS_SIGNALS:  # _promoted_across may count it from a lower one
        floors.append(SECOND_AXIS_MIN_MARGIN * DEFAULT_MIN_STRENGTH * column.threshold_scale)
    countable = strength >= min(floors)
    content = height_near(edges(), i, len(whitened)) / strength if countable else 0.0
    detected = strength >= threshold and content <= CONTENT_RATIO
    return AxisTrace(1.0 / (1.0 - peak), strength, detected, float(others.max()), signal, content)


def _signal_spectrum(
    g: np.ndarray, signal: str, spectra: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The whitened spectrum of ``signal`` on the lines ``g``, kept in ``spectra`` by name."""
    if signal not in spectra:
        column = SIGNALS[signal]
        if column.agrees is None:
            spectra[signal] = whitened_spectrum(column.compute(g), column.reads_jpeg_bands)
        else:
            a, b = column.agrees
            spectra[signal] = agreement_spectrum(_signal_spectrum(g, a, spectra), _signal_spectrum(g, b, spectra),
                                                 SIGNALS[a].threshold_scale, SIGNALS[b].threshold_scale)
    return spectra[signal]


def detect_resampling(
    image: np.ndarray, min_strength: float = DEFAULT_MIN_STRENGTH, *, dealias: bool = True, exact: bool = True,
    whole_photo: bool = True, crop_phase: bool = True,
) -> ResamplingTrace:
    """Per-axis enlargement of an ``(H, W)`` / ``(H, W, 3)`` image (uint8, or float in [0, 1]).
    ``dealias``: read an axis as enlarged by more than 2 where its band limit says so (see
    :data:`ALIAS_READINGS`); False gives the raw readings, all in ``(1, 2)``. ``exact``: count a
    detected axis only where some of its columns are exact mixes of their neighbours
    (:func:`column_exactness`, :data:`MAX_EXACTNESS`), which a shrink's pattern lacks.
    ``whole_photo``: set the trace aside when its pattern is centred on the photo's first row and
    column (:func:`resampled_as_a_whole`): the whole photo was resampled, not cropped from an
    enlargement. An image of two grey levels is read by the repeat signal alone
    (:data:`INTERPOLATING_SIGNALS`). ``crop_phase``: give each detected axis of a kept trace the
    likelihood of its crop offsets (:attr:`AxisTrace.offsets`).

    >>> import numpy as np, cv2
    >>> rng = np.random.default_rng(0)
    >>> photo = cv2.GaussianBlur((rng.random((300, 400)) * 255).astype(np.uint8), (0, 0), 0.7)
    >>> big = cv2.resize(photo, (600, 330), interpolation=cv2.INTER_LINEAR)  # x 1.5, y 1.1
    >>> trace = detect_resampling(big)
    >>> [round(s, 2) for s in trace.scale]
    [1.5, 1.1]
    >>> detect_resampling(photo).detected
    False
    """
    grey = to_grey(image)
    interpolated = grey_levels(grey) >= INTERPOLATED_MIN_LEVELS  # else only repeats can show
    signals = [name for name in SIGNALS if interpolated or name not in INTERPOLATING_SIGNALS]
    per_axis, lines = {}, {}
    for axis in (1, 0):  # each axis's lines and edge spectrum are prepared once for all signals
        g = lines[axis] = axis_lines(grey, axis)
        edges = functools.cache(lambda g=g: edge_spectrum(g))
        spectra: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        per_axis[axis] = {signal: _signal_trace(g, signal, min_strength, edges, spectra) for signal in signals}
    found = [_promoted(per_axis[1][signal], per_axis[0][signal]) for signal in signals]
    x, y = _strongest([t.x for t in found]), _strongest([t.y for t in found])
    x, y = _promoted_across(x, y, per_axis[1], per_axis[0])
    if exact:
        x, y = _exactness_checked(x, y, lines)
    if dealias:
        x, y = _dealiased(x, lines[1]), _dealiased(y, lines[0])
    trace = ResamplingTrace(x=x, y=y)
    if whole_photo and resampled_as_a_whole(trace, lines):
        return trace.set_aside(WHOLE_PHOTO_REASON)
    if crop_phase:
        x = _with_offsets(x, lines[1])
        trace = ResamplingTrace(x=x, y=_with_offsets(y, lines[0], kernel=x.offsets.kernel if x.offsets else None))
    return trace


def _with_offsets(trace: AxisTrace, lines: np.ndarray, kernel: str | None = None) -> AxisTrace:
    """``trace`` with :attr:`AxisTrace.offsets` when it is detected and read within 2 (an alias
    reads a whole photo upscaled, not a crop; see :attr:`ResamplingTrace.beyond_2x`). One tool
    enlarged both axes, so the second axis is read with the ``kernel`` the first one's phase
    chose (None: its own choice, :func:`~wildcam.cues.crop_phase.best_kernel`)."""
    if not trace.detected or trace.aliased:
        return trace
    return dataclasses.replace(trace, offsets=crop_offsets(lines, trace.factor, kernel=kernel))


#: why :func:`detect_resampling` sets aside a trace that :func:`resampled_as_a_whole` finds
WHOLE_PHOTO_REASON = ("its pattern is centred on the photo's first row and column: the whole photo was resampled "
                      "(an upscale, or a shrunk JPEG's block grid), not cropped from an enlargement")


def resampled_as_a_whole(trace: ResamplingTrace, lines: dict[int, np.ndarray]) -> bool:
    """Whether a detected trace's pattern is the whole photo's pixel grid resampled: every
    detected axis's pattern centred on the photo's first column or row
    (:func:`~wildcam.cues.resampling_checks.origin_phase` within
    :data:`~wildcam.cues.resampling_checks.ORIGIN_PHASE_TOLERANCE`), and, unless both axes read
    one factor (within :data:`~wildcam.cues.resampling_checks.ORIGIN_UNIFORM_TOLERANCE`), some
    detected reading also showing, clear and centred, at its own frequency on the other axis
    (:data:`~wildcam.cues.resampling_checks.ORIGIN_PARTNER_MIN_SNR`,
    :data:`~wildcam.cues.resampling_checks.ORIGIN_PARTNER_MAX_SHIFT`). ``lines``: the prepared
    lines by axis (1 for x, 0 for y).

    A whole photo enlarged (an upscale for display, a video frame scaled up) and a camera JPEG
    shrunk (its 8-pixel block grid, which the trace reads as an enlargement by
    ``1 / (1 - 1 / (8 q))``; most photos on the web) both put the pattern there, on both axes at
    once when the resize was uniform. The paper's edit crops an enlargement at a random offset,
    which puts its pattern at a random phase: both axes centred by chance on about 4 % of the
    edits, and a reading on the other axis as well almost never; two factors alike to 0.005 are
    rare. Measured in session 37 (docs/model_history.md): ``bench_resampling.py`` finds the same edits in every
    column (unsaved, JPEG 75-95, stored and 640 px), and genuine photos re-saved at quality 90 are
    misread half as often (0.014 -> 0.007); genuine photos shrunk (``--downscales``, 640 px) are
    misread less, e.g. OpenCV area at 5/6 0.110 -> 0.030 and at 25/32 0.080 -> 0.008, PIL bicubic
    at 0.9 0.153 -> 0.054; whole photos upscaled by 1.25-3 are calibrated as they are
    (``bench_upscaled.py``: e_f 0.153-0.253 -> 0.067-0.102); all 12 ``phone_fox`` frames
    checked (camera JPEGs shrunk by 5/6) are set aside (e_f 0.479 -> 0.277). The price: a digital
    zoom made by cutting the centre and enlarging it reads as a whole photo too (``--zoom
    --crop-first``, at 1.8 0.115 -> 0.231 without EXIF). A whole photo stretched on one axis keeps
    its reading: the other axis shows no pattern."""
    readings = [(t.reading, axis) for t, axis in ((trace.x, 1), (trace.y, 0)) if t.detected]
    if not readings:
        return False
    signals = functools.cache(lambda axis: phase_signals(lines[axis]))  # each axis's, for all its readings

    def phase(axis: int, reading: float) -> OriginPhase:
        return origin_phase(lines[axis], reading, signals=signals(axis))

    if not all(abs(phase(axis, reading).offset) <= ORIGIN_PHASE_TOLERANCE for reading, axis in readings):
        return False
    if len(readings) == 2 and abs(math.log(readings[0][0] / readings[1][0])) <= ORIGIN_UNIFORM_TOLERANCE:
        return True

    def shows_across(reading: float, axis: int) -> bool:
        across = phase(1 - axis, reading)
        return (across.snr >= ORIGIN_PARTNER_MIN_SNR and abs(across.offset) <= ORIGIN_PHASE_TOLERANCE
                and abs(across.shift) <= ORIGIN_PARTNER_MAX_SHIFT)

    return any(shows_across(reading, axis) for reading, axis in readings)


def grey_levels(grey: np.ndarray) -> int:
    """How many distinct values an ``(H, W)`` uint8 grey image takes.

    >>> grey_levels(np.array([[0, 255], [255, 0]], dtype=np.uint8))
    2
    """
    return int(np.count_nonzero(np.bincount(np.asarray(grey, dtype=np.uint8).ravel(), minlength=256)))


def shrink_partner(x: AxisTrace, y: AxisTrace) -> bool:
    """Whether one axis is detected and the other, though not detected, peaks at the same factor
    (within :data:`UNIFORM_TOLERANCE` in log) with at least its signal's
    ``second_axis_min_strength``: the reading of a pattern on both axes, one of them just short
    of counting (not dominant enough for :func:`_promoted`), as a shrink leaves. A stretch
    leaves its pattern on one axis only.

    Measured in session 30 at a long side of 640 (12 photos per benchmark folder, 87 photos), on
    the readings with one axis detected. Shrinks by 0.9, 5/6, 0.8 and 0.75 (OpenCV area, PIL
    bicubic) gave 33 such readings: 20 have the other axis at the same factor, 15 of them at
    strength 6 or more. One-axis stretches by 4/3, 1.25, 1.6 and 1.5 gave 328: 15 have it at the
    same factor, all under 5.5. The paper's edits gave 8, 2 of them at the same factor (2.8, 4.7).

    >>> from wildcam.cues.resampling import AxisTrace
    >>> found = AxisTrace(1.25, 20.0, True, 4.0, "predictor")
    >>> shrink_partner(found, AxisTrace(1.251, 7.0, False, 5.0, "predictor"))
    True
    >>> shrink_partner(found, AxisTrace(1.251, 4.0, False, 2.0, "predictor")), shrink_partner(found, found)
    (False, False)
    """
    if x.detected == y.detected:
        return False
    found, other = (x, y) if x.detected else (y, x)
    return other.strength >= SIGNALS[other.signal].second_axis_min_strength and found.same_factor(other)


def _exactness_checked(x: AxisTrace, y: AxisTrace, lines: dict[int, np.ndarray]) -> tuple[AxisTrace, AxisTrace]:
    """``(x, y)`` with each detected axis's :func:`column_exactness` recorded (``lines``: the
    prepared lines by axis, 1 for x and 0 for y), and not counted when that is above
    :data:`MAX_EXACTNESS`, or :data:`INTEGER_PERIOD_MAX_EXACTNESS` for a uniform reading at a short
    whole-pixel period on both axes (:func:`integer_period`; a NaN, an axis too short to fit, keeps
    the trace), or for one axis whose undetected partner peaks at its factor
    (:func:`shrink_partner`). A uniform reading (both axes one factor) counts on both axes or on neither: a
    shrink raises the same pattern on both, and one axis dropped would turn its misreading into a
    stretch. It is also dropped when the mean of its two exactnesses is above
    :data:`UNIFORM_MAX_EXACTNESS`."""
    checked = [
        dataclasses.replace(t, exactness=column_exactness(lines[axis], t.factor)) if t.detected else t
        for t, axis in ((x, 1), (y, 0))
    ]
    uniform = ResamplingTrace(x, y).uniform
    shrink_like = uniform or shrink_partner(x, y)
    at_period = shrink_like and all(integer_period(t.factor, lines[axis].shape[1]) for t, axis in ((x, 1), (y, 0)))
    limit = INTEGER_PERIOD_MAX_EXACTNESS if at_period else MAX_EXACTNESS
    failed = [t.detected and t.exactness > limit for t in checked]
    if uniform:
        mean = (checked[0].exactness + checked[1].exactness) / 2.0  # NaN when an axis could not be fitted
        if any(failed) or mean > UNIFORM_MAX_EXACTNESS:
            failed = [True, True]
    x, y = (dataclasses.replace(t, detected=False) if f else t for t, f in zip(checked, failed, strict=True))
    return x, y


def _dealiased(trace: AxisTrace, lines: np.ndarray) -> AxisTrace:
    """``trace`` with its factor replaced by the alias ``r / (r - 1)`` of its reading ``r`` when
    the photo is band-limited at the alias's cut-off (:func:`band_limit_score`)."""
    r = trace.factor
    low, high = ALIAS_READINGS
    if not (trace.detected and low <= r <= high and band_limit_score(lines, r) < ALIAS_MAX_SCORE):
        return trace
    return dataclasses.replace(trace, factor=r / (r - 1.0), aliased=True)


def _promoted(x: AxisTrace, y: AxisTrace) -> ResamplingTrace:
    """Both axes' traces in one column signal: once one axis shows an enlargement, a clear peak
    on the other counts from the signal's ``second_axis_min_strength``."""
    if x.detected != y.detected:
        weak = y if x.detected else x
        floor = SIGNALS[weak.signal].second_axis_min_strength
        clear = weak.strength >= floor and weak.strength >= SECOND_AXIS_DOMINANCE * weak.runner_up
        if clear and weak.content <= CONTENT_RATIO:
            weak = dataclasses.replace(weak, detected=True)
            x, y = (x, weak) if x.detected else (weak, y)
    return ResamplingTrace(x=x, y=y)


def _promoted_across(x: AxisTrace, y: AxisTrace, x_signals: dict[str, AxisTrace],
                     y_signals: dict[str, AxisTrace]) -> tuple[AxisTrace, AxisTrace]:
    """``(x, y)`` with the undetected axis counted, when the other is detected, from its
    strongest reading in :data:`SECOND_AXIS_SIGNALS` (``x_signals`` / ``y_signals``: each axis's
    trace per signal) that reaches :data:`SECOND_AXIS_MIN_MARGIN` of its signal's threshold
    with a runner-up of at most :data:`SECOND_AXIS_MAX_RUNNER_UP` of its height and is not the
    content's period. Unlike :func:`_promoted` the two axes may show in different signals."""
    if x.detected == y.detected:
        return x, y
    readings = y_signals if x.detected else x_signals
    clear = [
        t for name, t in readings.items()
        if name in SECOND_AXIS_SIGNALS and t.margin >= SECOND_AXIS_MIN_MARGIN
        and t.runner_up <= SECOND_AXIS_MAX_RUNNER_UP * t.strength and t.content <= CONTENT_RATIO
    ]
    if not clear:
        return x, y
    weak = dataclasses.replace(max(clear, key=lambda t: t.margin), detected=True)
    return (x, weak) if x.detected else (weak, y)


def _strongest(traces: list[AxisTrace]) -> AxisTrace:
    """Of one axis's traces in the several signals: the detected one furthest over its
    threshold, else the one closest to it; a signal of its own before an agreement's. The
    agreement only adds a detection the others miss: where a signal of its own counts, the
    agreement's reading was the same, but for patterns both residuals share, such as the
    original's block grid enlarged with the photo (``k / (8 s)``; a Strecha edit by 1.98 read as
    5.28 where the predictor read 1.58, session 35). An axis without a detection reports its own
    signals' closest reading, as before the agreement (:func:`shrink_partner` reads it)."""
    return max(traces, key=lambda t: (t.detected, SIGNALS[t.signal].agrees is None, t.margin))


#: a JPEG compressed harder than this (IJG quality, :mod:`wildcam.jpeg`) often hides an enlargement's
#: trace: the quantisation removes the fine detail the pattern lives in. Measured with
#: ``bench_resampling.py --quality Q`` (session 31; the paper's edits at a long side of 640, re-saved
#: at ``Q``), the share of edited photos found: 0.995 unsaved, 0.963 at 95, 0.833 at 90, 0.630 at 85
#: and 0.345 at 75 (Pillow's default); with the agreement signal (session 35) 0.963 at 95, 0.906 at 90
#: and 0.388 at 75. A lower threshold finds more of them but misreads more genuine photos shrunk and
#: saved again (docs/model_history.md, sessions 30 and 31)
TRACE_MIN_JPEG_QUALITY = 90


def jpeg_caveat(trace: ResamplingTrace, jpeg_quality: int | None) -> dict[str, object]:
    """What the photo's JPEG compression means for ``trace``: ``{}`` when it is not a JPEG, else
    ``{"jpeg_quality": q}``, with ``"may_hide_trace": True`` when no enlargement was found (none
    seen, not one set aside) and ``q < TRACE_MIN_JPEG_QUALITY``: the photo may be enlarged all the
    same.

    >>> from wildcam.cues.resampling import AxisTrace, ResamplingTrace
    >>> none = ResamplingTrace(AxisTrace(1.0, 3.0, False), AxisTrace(1.0, 2.0, False))
    >>> jpeg_caveat(none, 75), jpeg_caveat(none, 95), jpeg_caveat(none, None)
    ({'jpeg_quality': 75, 'may_hide_trace': True}, {'jpeg_quality': 95}, {})
    >>> jpeg_caveat(none.set_aside("EXIF describes the frame"), 75)
    {'jpeg_quality': 75}
    """
    if jpeg_quality is None:
        return {}
    out: dict[str, object] = {"jpeg_quality": int(jpeg_quality)}
    if not trace.detected and trace.set_aside_because is None and jpeg_quality < TRACE_MIN_JPEG_QUALITY:
        out["may_hide_trace"] = True
    return out


def undoes_enlargement(trace: ResamplingTrace, camera: str) -> bool:
    """Whether a photo with this trace is shrunk back before it is calibrated with the camera
    model ``camera`` (``"auto"``, ``"simple"``, ``"full"``): any detected enlargement, except
    that ``"simple"`` undoes only a uniform one (a digital zoom keeps square pixels; a stretch
    would contradict the requested camera)."""
    return trace.detected and (camera != "simple" or trace.uniform)


def undone_geometry(width: int, height: int, scale: tuple[float, float]) -> tuple[tuple[int, int], np.ndarray]:
    """``((width', height'), T)``: the size :func:`undo_enlargement` shrinks a ``width`` x
    ``height`` image to, ``round(W / sx) x round(H / sy)``, and the 3x3 map ``T`` from its pixels
    to the smaller image's (exact for the rounded size, see :func:`wildcam.camera.resize_transform`)."""
    sx, sy = scale
    small = max(1, round(width / sx)), max(1, round(height / sy))
    return small, resize_transform(small[0] / width, small[1] / height)


def undo_enlargement(image: np.ndarray, scale: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(smaller, T)``: ``image`` (``(H, W[, C])``) shrunk by ``scale = (sx, sy)`` by area
    averaging, and the 3x3 map ``T`` from ``image``'s pixels to ``smaller``'s
    (:func:`undone_geometry`).

    Intrinsics map as ``K_small = T @ K`` and back as ``K = inv(T) @ K_small``.
    """
    h, w = image.shape[:2]
    size, T = undone_geometry(w, h, scale)
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA), T
