"""The intrinsics of an edit: detect a crop or resize from K and say how to undo it (paper Sec. 3.6
and Appendix A), in K alone (no pixels; :mod:`wildcam.apps.restore` applies it to photos).

An edit is an affine map of pixels ``x' = delta_K @ x`` with ``K' = delta_K @ K`` (Eq. 8; OpenCV
pixel centres, see :mod:`wildcam.camera`). Given the estimate ``K'`` of the image as it is:

* **Case 1, original K known** (a calibration, or EXIF): ``delta_K = K' K^-1``. The edited
  image's outer corners ``(-0.5, -0.5)`` and ``(w' - 0.5, h' - 0.5)`` map through
  ``delta_K^-1`` to a box ``(x0, y0, x1, y1)`` in original pixels (the whole frame is
  ``(-0.5, -0.5, w - 0.5, h - 0.5)``), and the original restores as ``I(x) = I'(delta_K x)`` on
  the original's size (zeros where the edit cut the content away).
* **Case 2, original K unknown**: a genuine photo is assumed to have ``fx = fy`` and a centred
  principal point; an edit is detected when ``K'`` breaks that. The image is restored onto the
  canvas of Appendix A: ``delta_K = delta_K_b @ delta_K_f`` first scales ``y`` by
  ``r' = fx' / fy'`` (square pixels), then pads so the principal point is the canvas centre. The
  appendix's sizes, re-derived for OpenCV pixels (``b = c + 0.5`` is the principal point in the
  appendix's pixel-corner coordinates), are ``w'' = 2 max(w - b_x, b_x)`` and
  ``h'' = 2 r' max(h - b_y, b_y)``; they are rounded *up* to integers and the padding shift is
  taken as ``(w'' - 1) / 2 - c_x`` (resp. ``y``), so no content is lost and the restored K is
  exactly simple (it differs from the appendix's integer-free shift by under half a pixel).
  A uniform resize or a centred crop keeps the assumption and cannot be detected (paper).

Both cases also take the photo's resampling trace (:mod:`wildcam.cues.resampling`): an
enlargement leaves a periodic pattern that gives its factor per axis, which is an edit however
the geometry looks (Case 2) and, with the original K known, the edit's scale exactly (Case 1,
:func:`with_known_enlargement`).

``delta_K`` keeps the paper's meaning in each case (Case 1: original -> edited; Case 2:
edited -> restored); :attr:`RestoreResult.restored_to_input` is the one map the warp needs.

>>> original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
>>> edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)       # a resize, then a crop
>>> result = restore_known(edited, original)
>>> result.edited, [round(v, 6) for v in result.box]
(True, [66.166667, 24.5, 492.833333, 424.5])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..camera import Intrinsics, pad_transform, resize_transform
from ..camera_choice import simple_camera_of
from ..cues.crop_position import LocatedPrincipalPoint, place_principal_point
from ..cues.resampling import AxisTrace, ResamplingTrace

__all__ = [
    "ASPECT_TOL",
    "CENTRE_TOL",
    "SCALE_TOL",
    "SHIFT_TOL",
    "Box",
    "RestoreResult",
    "box_iou",
    "clip_box",
    "edit_box",
    "frame_box",
    "known_enlargement_factors",
    "restore",
    "restore_known",
    "restore_unknown",
    "with_known_enlargement",
]

Box = tuple[float, float, float, float]
"""``(x0, y0, x1, y1)``: outer pixel edges, OpenCV coordinates (a whole ``w x h`` frame is
``(-0.5, -0.5, w - 0.5, h - 0.5)``)."""

# Tolerances. Each is about twice the learned field's typical error on genuine, unseen photos
# (paper Tables 2-4: e_f ~ 0.03-0.14, e_b ~ 0.02-0.04), so that an honest estimate of a genuine
# photo passes while the paper's edits (per-axis resize by U(1, 2), crop back) mostly do not.

#: Case 1: largest ``|log(delta_K[i, i])|`` of a genuine photo (a 10 % focal error).
SCALE_TOL = 0.10
#: Case 1: largest crop offset of a genuine photo, as a fraction of the image side. Writing
#: ``delta_K = crop(o) @ resize(s)``, the offset ``o = s (c + 0.5) - (c' + 0.5)`` (pixels of the
#: resized image) errs by about ``(w / 2) e_f + (w / 2) e_b``, i.e. ``(e_f + e_b) / 2`` of the side.
SHIFT_TOL = 0.10
#: Case 2: largest ``|log(fx' / fy')|`` of a genuine photo ...
ASPECT_TOL = 0.5
#: ... and its largest principal-point offset from the centre, in e_b units
#: (``2 |c - (w - 1) / 2| / w``; 10: never judged by it). Unlike the Case 1 tolerances these two
#: are measured for the shipped field, whose 4-DoF estimates are far noisier than the paper's
#: (genuine e_b ~0.12-0.19): chosen from (0.02 .. 0.5, 10) x (0.04 .. 0.7, 10) for the accuracy
#: of ``bench_restore.py --fit-tolerances``. Since the resampling trace flags enlarged photos
#: (session 6), the geometry only has to catch what the trace misses, and every
#: leave-one-source-out fold but one picked (0.5, 10): held-out accuracy 0.914 (with the
#: session-5 rule (0.15, 0.25) and the trace: 0.782; without the trace, (0.15, 0.25) was picked
#: by every fold, 0.654). With exact estimates (0.05, 0.08) flag ~98 % of the paper's edits of a
#: 640 x 480 photo.
CENTRE_TOL = 10.0


# ---------------------------------------------------------------------------------------- boxes
def frame_box(width: int, height: int) -> Box:
    """The box of a whole ``width x height`` image: ``(-0.5, -0.5, width - 0.5, height - 0.5)``."""
    return (-0.5, -0.5, width - 0.5, height - 0.5)


def edit_box(delta_K: Any, edited_size: tuple[int, int]) -> Box:
    """Where an edited image lies in the original: its outer corners through ``delta_K^-1``.

    Args:
        delta_K: (3, 3) affine pixel map original -> edited (``x' = delta_K @ x``).
        edited_size: ``(width, height)`` of the edited image in pixels.

    Returns:
        ``(x0, y0, x1, y1)`` in original pixels (outer edges), ``x0 <= x1``, ``y0 <= y1``.
    """
    inv = np.linalg.inv(np.asarray(delta_K, dtype=np.float64))
    w, h = edited_size
    corners = inv @ np.array([[-0.5, w - 0.5], [-0.5, h - 0.5], [1.0, 1.0]])
    xs, ys = corners[0] / corners[2], corners[1] / corners[2]
    return (float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))


def clip_box(box: Box, frame: Box) -> Box:
    """``box`` intersected with ``frame``; the whole ``frame`` when they do not overlap.

    >>> clip_box((-20.0, 10.0, 300.0, 90.0), (-0.5, -0.5, 199.5, 99.5))
    (-0.5, 10.0, 199.5, 90.0)
    """
    x0, y0 = max(box[0], frame[0]), max(box[1], frame[1])
    x1, y1 = min(box[2], frame[2]), min(box[3], frame[3])
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else frame


def box_iou(a: Box, b: Box) -> float:
    """Intersection over union of two boxes ``(x0, y0, x1, y1)`` (continuous areas, pixels^2)."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


# ---------------------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class RestoreResult:
    """Detection and restoration of one image.

    Attributes:
        edited: True when the estimate departs from the reference (Case 1: the original K;
            Case 2: a simple camera) by more than the tolerances.
        delta_K: (3, 3) affine pixel map; Case 1 original -> edited (``K' K^-1``), Case 2
            edited -> restored (``delta_K_b delta_K_f``). Always the measured map, whether or not
            it passed the tolerances.
        box: Case 1: where the edited image lies in the original, ``(x0, y0, x1, y1)`` original
            pixels (outer edges), clipped to the original frame: crops and resizes only show
            content from inside it, so an estimate reaching outside is off there
            (:meth:`footprint` is the unclipped outline). Measured on ``bench_restore.py``,
            clipping raised the mIoU from 0.507 to 0.573. Case 2: None.
        restored_size: ``(width, height)`` of the restored image (Case 1: the original's).
        case: 1 (original K known) or 2 (unknown).
        estimate: K' of the image as given.
        reasons: one line per failed check (empty when ``edited`` is False).
        restored: K of the restored image (Case 1: the original; Case 2: a simple camera).
        original: the original K (Case 1) or None.
        measures: the quantities the checks compared (Case 1: ``scale_x/y``, crop
            ``offset_x/y_px`` and ``offset_x/y`` as fractions of the side, and
            ``located_cx/cy`` when the vanishing points placed an enlarged photo's crop; Case 2:
            ``log_aspect``, ``centre_x/y`` in e_b units).
        tolerances: the thresholds used.
    """

    edited: bool
    delta_K: np.ndarray
    box: Box | None
    restored_size: tuple[int, int]
    case: int
    estimate: Intrinsics
    reasons: tuple[str, ...]
    restored: Intrinsics
    original: Intrinsics | None
    measures: dict[str, float]
    tolerances: dict[str, float]

    @property
    def restored_to_input(self) -> np.ndarray:
        """(3, 3) map from restored-image pixels to input pixels: ``I_r(x) = I'(M x)``."""
        return self.delta_K.copy() if self.case == 1 else np.linalg.inv(self.delta_K)

    def footprint(self) -> Box:
        """Where the input image lies in the restored one (Case 1: :attr:`box` before clipping)."""
        return edit_box(self.restored_to_input, self.estimate.size)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (plain lists and numbers)."""
        return {
            "case": self.case,
            "edited": self.edited,
            "reasons": list(self.reasons),
            "delta_K": self.delta_K.tolist(),
            "box": None if self.box is None else list(self.box),
            "footprint": list(self.footprint()),
            "restored_size": list(self.restored_size),
            "estimate": self.estimate.to_dict(),
            "restored_K": self.restored.to_dict(),
            "original_K": None if self.original is None else self.original.to_dict(),
            "measures": dict(self.measures),
            "tolerances": dict(self.tolerances),
        }


# ---------------------------------------------------------------------------------------- Case 1
def known_enlargement_factors(trace: ResamplingTrace, size: tuple[int, int],
                              original_size: tuple[int, int]) -> tuple[float, float]:
    """Case 1: ``(sx, sy)``, the enlargement of a photo of ``size`` from an original of
    ``original_size`` (both ``(width, height)``) per axis: the trace's factor where it shows
    one, else the smallest the sizes allow, ``max(1, side / original side)``.

    An axis the trace misses is taken as not enlarged: it finds nearly every enlargement from
    1.05 on (``bench_resampling.py``), so what it misses is mostly a factor near 1. The
    calibration's own focal, the alternative, errs far more on such an axis: on the paper's
    edits its ratio to the original focal ranged 0.37-1.28 where the truth was 1.00-1.14.

    >>> from wildcam.cues.resampling import AxisTrace
    >>> trace = ResamplingTrace(AxisTrace(1.5, 40.0, True), AxisTrace(1.9, 3.0, False))
    >>> known_enlargement_factors(trace, (640, 480), (640, 480))
    (1.5, 1.0)
    >>> known_enlargement_factors(trace, (640, 600), (640, 480))
    (1.5, 1.25)
    """
    (w, h), (w0, h0) = size, original_size

    def axis(found: AxisTrace, side: int, side0: int) -> float:
        return found.factor if found.detected else max(1.0, side / side0)

    return axis(trace.x, w, w0), axis(trace.y, h, h0)


def with_known_enlargement(estimate: Intrinsics, original: Intrinsics, trace: ResamplingTrace,
                           principal_point: LocatedPrincipalPoint | None = None) -> Intrinsics:
    """Case 1 with a resampling trace that shows an enlargement: per axis, the edited focal is
    ``s`` times the original's (``s`` from :func:`known_enlargement_factors`), and the principal
    point lies where the crop can have put it (:func:`~wildcam.cues.crop_position.crop_interval`):
    at the middle of that interval (the mean of a uniformly placed crop; the trace says nothing
    about the offset), or, given ``principal_point`` (pixels of the edited image, e.g.
    :func:`wildcam.apps.restore.locate_crop_principal_point`), where that measurement and the
    uniform prior put it (:func:`~wildcam.cues.crop_position.place_in_interval`). A trace that
    shows none keeps ``estimate``.

    >>> original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    >>> from wildcam.cues.resampling import AxisTrace
    >>> trace = ResamplingTrace(AxisTrace(1.5, 40.0, True), AxisTrace(1.0, 2.0, False))
    >>> k = with_known_enlargement(Intrinsics(700.0, 520.0, 300.0, 250.0, 640, 480), original, trace)
    >>> k.fx, k.cx, k.fy, k.cy
    (750.0, 319.5, 500.0, 239.5)
    >>> located = LocatedPrincipalPoint(900.0, 0.0, 1e-6, 1e-6)
    >>> with_known_enlargement(Intrinsics(700.0, 520.0, 300.0, 250.0, 640, 480), original, trace, located).cx
    479.5
    """
    if not trace.detected:
        return estimate
    w, h = estimate.size
    sx, sy = known_enlargement_factors(trace, estimate.size, original.size)
    (cx, cy), _ = place_principal_point(principal_point, (sx, sy), (w, h), original.size, (original.cx, original.cy),
                                        trace.offsets)
    return Intrinsics(sx * original.fx, sy * original.fy, cx, cy, w, h)


def restore_known(estimate: Intrinsics, original: Intrinsics, *, scale_tol: float = SCALE_TOL,
                  shift_tol: float = SHIFT_TOL, trace: ResamplingTrace | None = None,
                  principal_point: LocatedPrincipalPoint | None = None) -> RestoreResult:
    """Case 1: the original K is known; ``delta_K = K' K^-1``.

    ``delta_K`` is read as a resize by ``s = (delta_K[0, 0], delta_K[1, 1])`` followed by a
    crop at offset ``o`` (pixels of the resized image): ``delta_K = crop(o) @ resize(s)``, so
    ``o = 0.5 s - 0.5 - delta_K[:2, 2]``. An edit is detected when ``|log s| > scale_tol`` on
    either axis, ``|o| > shift_tol * side`` on either axis, or the sizes differ.

    Args:
        estimate: K' of the image as given (its size is the edited size).
        original: K of the original photo, with the original size.
        trace: the image's resampling trace; its detected axes set the scale
            (:func:`with_known_enlargement`).
        principal_point: with ``trace``, where the crop put the principal point (pixels of the
            image; :func:`wildcam.apps.restore.locate_crop_principal_point`); else the crop is
            taken as centred.
    """
    if trace is not None and trace.detected:
        estimate = with_known_enlargement(estimate, original, trace, principal_point)
    dK = estimate.K @ original.K_inv
    sx, sy = float(dK[0, 0]), float(dK[1, 1])
    ox, oy = 0.5 * sx - 0.5 - float(dK[0, 2]), 0.5 * sy - 0.5 - float(dK[1, 2])
    w, h = estimate.size
    measures = {"scale_x": sx, "scale_y": sy, "offset_x_px": ox, "offset_y_px": oy,
                "offset_x": ox / w, "offset_y": oy / h}
    if principal_point is not None and trace is not None and trace.detected:
        measures["located_cx"], measures["located_cy"] = principal_point.cx, principal_point.cy
    reasons = []
    for axis, s in (("x", sx), ("y", sy)):
        if abs(math.log(s)) > scale_tol:
            reasons.append(f"{axis} scale {s:.3f} (|log| {abs(math.log(s)):.3f} > {scale_tol:g})")
    for axis, o, side in (("x", ox, w), ("y", oy, h)):
        if abs(o) > shift_tol * side:
            reasons.append(f"{axis} crop offset {o:.1f} px ({abs(o) / side:.3f} of the side > {shift_tol:g})")
    if estimate.size != original.size:
        reasons.append(f"size {w}x{h} differs from the original {original.width}x{original.height}")
    return RestoreResult(
        edited=bool(reasons), delta_K=dK, box=clip_box(edit_box(dK, estimate.size), frame_box(*original.size)),
        restored_size=original.size, case=1,
        estimate=estimate, reasons=tuple(reasons), restored=original, original=original, measures=measures,
        tolerances={"scale_tol": scale_tol, "shift_tol": shift_tol},
    )


# ---------------------------------------------------------------------------------------- Case 2
def restore_unknown(estimate: Intrinsics, *, aspect_tol: float = ASPECT_TOL,
                    centre_tol: float = CENTRE_TOL, trace: ResamplingTrace | None = None) -> RestoreResult:
    """Case 2: the original K is unknown; restore to a simple camera (Appendix A).

    Detected when ``|log(fx' / fy')| > aspect_tol`` or the principal point is off centre by more
    than ``centre_tol`` (e_b units, ``2 |c - (w - 1) / 2| / w``) on either axis, or when the
    image's resampling ``trace`` shows an enlargement; see the module docstring for the canvas.
    A photo with no edit detected is left as it is: ``delta_K`` is the identity, the restored
    size the photo's, and the restored K the estimate's simple camera (square pixels, centred),
    since the estimate's departures from one were judged noise. (Undoing them anyway stretched
    and padded genuine photos by the field's 4-DoF error: the TUM test photo came out 646 x 591.)
    """
    w, h = estimate.size
    r = estimate.fx / estimate.fy
    log_aspect = math.log(r)
    centre_x = 2.0 * abs(estimate.cx - (w - 1) / 2.0) / w
    centre_y = 2.0 * abs(estimate.cy - (h - 1) / 2.0) / h
    reasons = []
    if abs(log_aspect) > aspect_tol:
        reasons.append(f"fx/fy {r:.3f} (|log| {abs(log_aspect):.3f} > {aspect_tol:g})")
    for axis, e in (("x", centre_x), ("y", centre_y)):
        if e > centre_tol:
            reasons.append(f"principal point {axis} off centre by {e:.3f} (e_b units > {centre_tol:g})")
    measures = {"log_aspect": log_aspect, "centre_x": centre_x, "centre_y": centre_y}
    if trace is not None:
        sx, sy = trace.scale
        measures["resampled_x"], measures["resampled_y"] = sx, sy
        if trace.detected:
            reasons.append(f"resampling trace: enlarged by {sx:.3f} x {sy:.3f}")

    tolerances = {"aspect_tol": aspect_tol, "centre_tol": centre_tol}
    if not reasons:
        return RestoreResult(
            edited=False, delta_K=np.eye(3), box=None, restored_size=(w, h), case=2, estimate=estimate, reasons=(),
            restored=simple_camera_of(estimate), original=None, measures=measures, tolerances=tolerances,
        )
    # delta_K_f: scale y by r (square pixels); then pad to centre the principal point
    dK_f = resize_transform(1.0, r)
    bx, by = estimate.cx + 0.5, estimate.cy + 0.5  # pixel-corner coordinates (the appendix's)
    eps = 1e-6  # a size that is integral up to rounding error is not rounded up
    width = max(1, math.ceil(2.0 * max(bx, w - bx) - eps))
    height = max(1, math.ceil(2.0 * r * max(by, h - by) - eps))
    cy_f = by * r - 0.5  # principal point y after delta_K_f
    dK_b = pad_transform((width - 1) / 2.0 - estimate.cx, (height - 1) / 2.0 - cy_f)
    dK = dK_b @ dK_f
    return RestoreResult(
        edited=bool(reasons), delta_K=dK, box=None, restored_size=(width, height), case=2, estimate=estimate,
        reasons=tuple(reasons), restored=estimate.transformed(dK, width, height), original=None,
        measures=measures, tolerances=tolerances,
    )


def restore(estimate: Intrinsics, original: Intrinsics | None = None, *, trace: ResamplingTrace | None = None,
            principal_point: LocatedPrincipalPoint | None = None, **tolerances: float) -> RestoreResult:
    """:func:`restore_known` when ``original`` is given (with ``principal_point``), else
    :func:`restore_unknown`."""
    if original is not None:
        return restore_known(estimate, original, trace=trace, principal_point=principal_point, **tolerances)
    return restore_unknown(estimate, trace=trace, **tolerances)
