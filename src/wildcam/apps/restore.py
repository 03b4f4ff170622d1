"""Detect and undo crops and resizes of a photo (paper Sec. 3.6 and Appendix A): ``wildcam restore``.

The intrinsics of an edit (``delta_K``, the box, Case 1 with the original K known and Case 2
without it) are :mod:`wildcam.apps.edit_geometry`, re-exported here. This module takes them to
photos: :func:`restore_photo` calibrates a loaded photo with its resampling trace and, in Case
1, places an enlarged photo's crop (:func:`locate_crop_principal_point`); :func:`restore_image`
and :func:`draw_restoration` warp the pixels; :func:`original_from_exif` gives the camera's K
from EXIF for Case 1.

>>> from wildcam.camera import Intrinsics
>>> original = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
>>> edited = original.scaled(1.5, 1.2).cropped(100, 30, 640, 480)       # a resize, then a crop
>>> result = restore_known(edited, original)
>>> result.edited, [round(v, 6) for v in result.box]
(True, [66.166667, 24.5, 492.833333, 424.5])
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from ..camera import Intrinsics
from ..content import blank_reason, check_image_size
from ..cues.chromatic import ChromaticCentre, chromatic_centre
from ..cues.crop_position import (
    CropLines,
    LocatedPrincipalPoint,
    crop_lines,
    locate_principal_point,
    place_principal_point,
    with_field_centre,
)
from ..cues.resampling import ResamplingTrace, detect_resampling, undoes_enlargement
from ..exif import focal_from_exif, intrinsics_from_exif
from ..io import DEFAULT_MAX_PIXELS, LoadedImage
from ..solvers import CalibrationError
from .edit_geometry import (
    ASPECT_TOL,
    CENTRE_TOL,
    SCALE_TOL,
    SHIFT_TOL,
    Box,
    RestoreResult,
    box_iou,
    clip_box,
    edit_box,
    frame_box,
    known_enlargement_factors,
    restore,
    restore_known,
    restore_unknown,
    with_known_enlargement,
)

__all__ = [
    "ASPECT_TOL",
    "CENTRE_TOL",
    "SCALE_TOL",
    "SHIFT_TOL",
    "Box",
    "ExifIntrinsics",
    "PhotoRestoration",
    "RestoreResult",
    "box_iou",
    "clip_box",
    "draw_restoration",
    "edit_box",
    "exif_intrinsics",
    "frame_box",
    "intrinsics_from_exif",
    "known_enlargement_factors",
    "locate_crop_principal_point",
    "original_from_exif",
    "restore",
    "restore_image",
    "restore_known",
    "restore_photo",
    "restore_unknown",
    "with_known_enlargement",
]

_MAX_SIDE = 32767  # cv2.warpAffine's limit on an output side


# ---------------------------------------------------------------------------------------- Case 1
def locate_crop_principal_point(pixels: np.ndarray, original: Intrinsics, trace: ResamplingTrace, *,
                                field_centre: tuple[float, float] | None = None, seed: int = 0,
                                lines: CropLines | None = None,
                                chromatic: ChromaticCentre | Literal["find"] | None = "find"
                                ) -> LocatedPrincipalPoint | None:
    """Case 1: where the principal point of an enlarged and cropped photo lies, from its
    vanishing points at the original's known focal, in the photo's pixels, with its sigma
    (:func:`wildcam.cues.crop_position.locate_principal_point` on the photo's segments mapped
    onto its shrunk-back copy, whose focal is the original's), combined with the learned field's
    principal point ``field_centre`` (photo pixels) when given
    (:func:`~wildcam.cues.crop_position.with_field_centre`). ``lines``: the photo's
    :func:`~wildcam.cues.crop_position.crop_lines` when already found (the calibration's
    ``crop_lines``); else they are found here. ``chromatic``: the photo's
    :func:`~wildcam.cues.chromatic.chromatic_centre`, a further measurement: ``"find"`` (the
    default) measures it here, None leaves it out, a value is used as it is (the calibration's
    ``chromatic``, already measured).

    None when an axis shows no enlargement (placing such photos too, with that axis's factor 1,
    measured worse: 12 photos of ``bench_restore.py --max-per-source 30``, mean IoU 0.659 ->
    0.615), when the crop has no room to move (the photo is the whole enlarged original, e.g. an
    upscale by 5 read as such: the known original's size decides what a trace beyond 2x means),
    or when the scene has no usable Manhattan frame, no ``field_centre`` is given and no chromatic
    aberration shows.
    """
    if not (trace.x.detected and trace.y.detected):
        return None
    size = (pixels.shape[1], pixels.shape[0])
    _, intervals = place_principal_point(None, trace.scale, size, original.size, (original.cx, original.cy))
    if all(high - low < 1.0 for low, high in intervals):
        return None
    if lines is None:
        lines = crop_lines(pixels, trace, seed=seed)
    located = None if lines is None else locate_principal_point(lines, math.sqrt(original.fx * original.fy))
    if chromatic == "find":
        chromatic = chromatic_centre(pixels)
    elif chromatic is not None and not isinstance(chromatic, ChromaticCentre):
        raise TypeError(f'chromatic must be a ChromaticCentre, "find" or None, got {chromatic!r}')
    return with_field_centre(located, field_centre, size, chromatic)


@dataclass(frozen=True)
class PhotoRestoration:
    """Outcome of :func:`restore_photo`: the restoration, the calibration it rests on (a
    :class:`~wildcam.calibrator.Calibration`) and the photo's resampling trace."""

    result: RestoreResult
    calibration: Any
    trace: ResamplingTrace


def restore_photo(image: LoadedImage, calibrate: Callable[..., Any], original: Intrinsics | None = None, *,
                  camera: str = "full", seed: int = 0, **tolerances: float) -> PhotoRestoration:
    """Detect and undo the edit of a loaded photo, as ``wildcam restore`` does.

    The photo's resampling trace is detected once. The photo is calibrated by ``calibrate``
    (``Calibrator().calibrate``: called as ``calibrate(image, camera, method=..., trace=..., seed=seed)``).
    When the calibrator undoes the trace for ``camera``, the estimate is the fused calibration of
    its shrunk-back copy (a genuine crop). Otherwise, in Case 2 it is the learned field alone
    (the fused calibration would assume a genuine photo, the very thing Case 2 tests), and in
    Case 1 the fused simple camera: with the original K known and no trace, an edit shows only
    through the estimate's focal, and the field's 4-DoF estimate errs more than the genuine
    assumption does (measured with ``bench_restore.py``, Case 1 accuracy over genuine and edited
    photos, 10 / 20 / 20 per folder, seeds 0 / 1 / 2: 0.543 / 0.549 / 0.547 with the field alone,
    0.882 / 0.882 / 0.839 with the fused simple camera; the edited photos' mIoU is unchanged).
    Then :func:`restore` (Case 1 with ``original``, else Case 2; ``tolerances`` as there). In
    Case 1 an enlarged photo's crop is placed by its vanishing points
    (:func:`locate_crop_principal_point`).

    Raises:
        wildcam.solvers.CalibrationError: the field gives no consistent camera, or the photo is
            blank (:func:`~wildcam.content.blank_reason`: there is no content to show an edit).
        wildcam.io.ImageLoadError: the photo is too small to calibrate.
        ValueError: the photo was decoded smaller than its file (``image.decode_scale``): the
            trace an edit leaves is in the file's own pixels.
    """
    image.require_full_size("restore")  # the trace an edit leaves is in the file's own pixels
    blank = blank_reason(check_image_size(image).pixels)
    if blank is not None:
        raise CalibrationError(f"{blank}: there is no content to show an edit")
    trace = detect_resampling(image.pixels)
    if undoes_enlargement(trace, camera):
        camera_used, method = camera, "fused"
    elif original is not None:
        camera_used, method = "simple", "fused"
    else:
        camera_used, method = camera, "field"
    calibration = calibrate(image, camera_used, method=method, trace=trace, seed=seed)
    # the calibration measured the chromatic centre when it found crop lines or when it has one
    measured = calibration.crop_lines is not None or calibration.chromatic is not None
    located = (None if original is None
               else locate_crop_principal_point(image.pixels, original, trace, seed=seed, lines=calibration.crop_lines,
                                                field_centre=calibration.field_principal_point,
                                                chromatic=calibration.chromatic if measured else "find"))
    result = restore(calibration.intrinsics, original, trace=trace, principal_point=located, **tolerances)
    return PhotoRestoration(result, calibration, trace)


# ---------------------------------------------------------------------------------------- pixels
def restore_image(image: np.ndarray, result: RestoreResult, *, interpolation: int = cv2.INTER_LINEAR,
                  max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """The restored image ``I_r(x) = I'(M x)``, ``M`` = :attr:`RestoreResult.restored_to_input`.

    Args:
        image: ``(h', w'[, C])`` the image the estimate is for (any dtype cv2 warps).
        result: from :func:`restore_known` / :func:`restore_unknown`.
        interpolation: a cv2 ``INTER_*`` flag.
        max_pixels: refuse larger outputs (an estimate far off can ask for a huge canvas).

    Returns:
        ``(H, W[, C])`` with ``(W, H) = result.restored_size``; zeros outside the input. A photo
        with no edit detected (``result.edited`` False) is returned as it is (a copy): in Case 1
        its ``delta_K`` is the estimate's small departure from the original K, which is noise.

    Raises:
        ValueError: the image does not match the estimate's size, or the output is too large.
    """
    if image.shape[:2] != (result.estimate.height, result.estimate.width):
        raise ValueError(f"image of shape {image.shape} does not match the estimate's "
                         f"{result.estimate.width}x{result.estimate.height}")
    if not result.edited:
        return image.copy()
    width, height = result.restored_size
    if width * height > max_pixels or max(width, height) > _MAX_SIDE:
        raise ValueError(f"the restored image would be {width}x{height} pixels, too large (the estimate's "
                         "principal point is probably far off)")
    M = result.restored_to_input[:2]
    return cv2.warpAffine(image, M, (width, height), flags=interpolation | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def draw_restoration(image: np.ndarray, result: RestoreResult, *, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """The restored image with the input's outline in it (Case 1: the box) and a label.

    Args:
        image: ``(h', w', 3)`` uint8 RGB, the image the estimate is for.

    Returns:
        ``(H, W, 3)`` uint8 RGB of ``result.restored_size``: green outline when no edit was
        detected, red when one was; the area outside the input is black.
    """
    canvas = np.ascontiguousarray(restore_image(image, result, max_pixels=max_pixels))
    width, height = result.restored_size
    thickness = max(1, round(max(width, height) / 300))
    colour = (230, 40, 40) if result.edited else (40, 200, 40)
    x0, y0, x1, y1 = result.footprint()
    # outer pixel edges -> the first and last pixel inside, clipped to the canvas
    p0 = (int(np.clip(round(x0 + 0.5), 0, width - 1)), int(np.clip(round(y0 + 0.5), 0, height - 1)))
    p1 = (int(np.clip(round(x1 - 0.5), 0, width - 1)), int(np.clip(round(y1 - 0.5), 0, height - 1)))
    cv2.rectangle(canvas, p0, p1, colour, thickness, cv2.LINE_AA)
    label = f"case {result.case}: {'edited' if result.edited else 'genuine'}"
    scale = max(0.4, max(width, height) / 1000)
    cv2.putText(canvas, label, (p0[0] + 4 * thickness, p0[1] + int(24 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                colour, thickness, cv2.LINE_AA)
    return canvas


# ---------------------------------------------------------------------------------------- EXIF
@dataclass(frozen=True)
class ExifIntrinsics:
    """A K from EXIF: square pixels, centred principal point, nominal focal (+-5-10 %).

    Attributes:
        intrinsics: K for a ``width x height`` image.
        method: ``"focal_length_35mm"`` (``f_px = f35 * diagonal_px / 43.27``) or
            ``"focal_length_mm+focal_plane_resolution"`` (``f_px = f_mm * pixels_per_mm``) or
            ``"focal_length_mm+crop_factor"`` (the camera model's crop factor, :mod:`wildcam.crop_factors`).
    """

    intrinsics: Intrinsics
    method: str


def exif_intrinsics(exif: dict[str, Any], width: int, height: int) -> ExifIntrinsics | None:
    """:func:`intrinsics_from_exif` (see :mod:`wildcam.exif`) with the method it used, or None
    when EXIF has no usable focal length."""
    found = focal_from_exif(exif, width, height)
    intr = intrinsics_from_exif(exif, width, height)
    if found is None or intr is None:
        return None
    return ExifIntrinsics(intr, found[1])


def original_from_exif(loaded: LoadedImage) -> ExifIntrinsics | None:
    """The K of the *camera's* frame of a loaded photo, for Case 1.

    The frame size is EXIF's ``PixelXDimension x PixelYDimension`` when both are present (the
    size the camera wrote; swapped for orientations 5-8, which rotate the display by 90
    degrees), else the image's own size. An editor that crops or resizes but keeps those tags
    thus leaves a detectable size change; one that rewrites them hides it.
    """
    width, height = loaded.size
    ew, eh = loaded.exif.get("exif_width"), loaded.exif.get("exif_height")
    if ew and eh and ew > 0 and eh > 0 and float(ew).is_integer() and float(eh).is_integer():
        width, height = (int(eh), int(ew)) if loaded.orientation in (5, 6, 7, 8) else (int(ew), int(eh))
    return exif_intrinsics(loaded.exif, width, height)
