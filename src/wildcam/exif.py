"""Focal length in pixels from EXIF metadata (as read by :func:`wildcam.io.load_image`).

Three routes, in order of preference:

1. ``FocalLengthIn35mmFilm``: ``f_px = f35 * diagonal_px / 43.27`` (43.27 mm is the diagonal
   of a 36 x 24 mm frame; the 35 mm equivalent is defined on the diagonal);
2. ``FocalLength`` with ``FocalPlaneXResolution`` (pixels per unit on the sensor, for the
   ``PixelXDimension`` the camera wrote): ``f_px = f_mm * resolution / unit_mm``, scaled to
   the image's actual width when it was resized since;
3. ``FocalLength`` with the camera model's crop factor (``Make`` / ``Model`` looked up in
   :mod:`wildcam.crop_factors`, from the lensfun database): ``f_px = f_mm * crop * diagonal_px
   / 43.27``. It is also used instead of route 2 when the two disagree by more than
   ``FOCAL_PLANE_TOLERANCE`` (some makers write a focal-plane resolution for another frame).
   The diagonal rule is exact for the sensor's own aspect ratio; a photo cropped to another
   in camera (16:9 from a 4:3 sensor) gets a focal about 8 % short.

Routes 2 and 3 multiply by ``DigitalZoomRatio`` when it is above 1 (the camera cropped the
frame and scaled it back up); the 35 mm equivalent of route 1 already includes it.

Both give a nominal focal (+-5-10 %) for the full, uncropped frame, with the principal point
assumed at the centre. A focal whose 35 mm equivalent lies outside ``PLAUSIBLE_35MM_RANGE``
(broken or placeholder metadata, e.g. a focal length of 0.1 or 65 535) is ignored: EXIF is
trusted strongly by the fusion, so an implausible value must not reach it.
"""

from __future__ import annotations

import math
from typing import Any

from .camera import Intrinsics
from .crop_factors import crop_factor

__all__ = [
    "FOCAL_PLANE_TOLERANCE",
    "FRAME_ASPECT_TOLERANCE",
    "PLAUSIBLE_35MM_RANGE",
    "exif_describes_frame",
    "focal_from_exif",
    "intrinsics_from_exif",
    "same_camera_from_exif",
]

_FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}
#: 35 mm-equivalent focal lengths (mm) that real lenses have: a circular fisheye to a 2400 mm
#: super-telephoto (FoV across the long side ~150 deg to ~0.9 deg)
PLAUSIBLE_35MM_RANGE = (4.0, 2400.0)
#: relative difference of aspect ratios under which EXIF's recorded pixel dimensions count as
#: the photo's frame (a uniform downscale rounds each side to whole pixels)
FRAME_ASPECT_TOLERANCE = 0.01
#: relative disagreement between the focal-plane route and the crop-factor route over which the
#: crop factor (the camera model's sensor) is believed
FOCAL_PLANE_TOLERANCE = 0.15


def focal_from_exif(exif: dict[str, Any], width: int, height: int) -> tuple[float, str] | None:
    """``(focal_px, method)`` for an image of ``width`` x ``height`` (as displayed), or None
    (no usable focal, or an implausible one).

    >>> focal_from_exif({"focal_length_35mm": 28.0}, 4000, 3000)[0]  # doctest: +ELLIPSIS
    3235.7...
    >>> focal_from_exif({"focal_length_35mm": 65535.0}, 4000, 3000) is None
    True
    """
    found = _focal_from_exif(exif, width, height)
    if found is None:
        return None
    equivalent_mm = found[0] * _FULL_FRAME_DIAGONAL_MM / math.hypot(width, height)
    low, high = PLAUSIBLE_35MM_RANGE
    return found if low <= equivalent_mm <= high else None


def _focal_from_exif(exif: dict[str, Any], width: int, height: int) -> tuple[float, str] | None:
    f35 = exif.get("focal_length_35mm")
    if f35 and f35 > 0:
        return _from_35mm(float(f35), width, height), "focal_length_35mm"
    f_mm = exif.get("focal_length_mm")
    if not (f_mm and f_mm > 0):
        return None
    zoom = _digital_zoom(exif)
    from_plane = _focal_from_focal_plane(exif, float(f_mm), width, height)
    crop = crop_factor(exif.get("make"), exif.get("model"))
    from_crop = _from_35mm(float(f_mm) * crop, width, height) if crop else None
    if from_plane is not None and (from_crop is None or abs(from_plane / from_crop - 1.0) <= FOCAL_PLANE_TOLERANCE):
        return from_plane * zoom, "focal_length_mm+focal_plane_resolution"
    if from_crop is not None:
        return from_crop * zoom, "focal_length_mm+crop_factor"
    return None


def _from_35mm(f35: float, width: int, height: int) -> float:
    """The focal in pixels of a ``width`` x ``height`` frame whose 35 mm equivalent is ``f35``
    (defined on the diagonal)."""
    return f35 * math.hypot(width, height) / _FULL_FRAME_DIAGONAL_MM


def _digital_zoom(exif: dict[str, Any]) -> float:
    """``DigitalZoomRatio`` when above 1 (0 means "not used" in EXIF), else 1."""
    try:
        zoom = float(exif.get("digital_zoom_ratio") or 1.0)
    except (TypeError, ValueError):
        return 1.0
    return zoom if math.isfinite(zoom) and zoom > 1.0 else 1.0


def _focal_from_focal_plane(exif: dict[str, Any], f_mm: float, width: int, height: int) -> float | None:
    resolution = exif.get("focal_plane_x_resolution")
    unit = _UNIT_MM.get(int(exif.get("focal_plane_resolution_unit", 2) or 2))
    if not (resolution and resolution > 0 and unit):
        return None
    focal = f_mm * float(resolution) / unit
    exif_width, exif_height = exif.get("exif_width"), exif.get("exif_height")
    if exif_width and exif_height and exif_width > 0:
        # the resolution is for the long side the camera wrote; match the displayed long side
        focal *= max(width, height) / max(float(exif_width), float(exif_height))
    return focal


def exif_describes_frame(exif: dict[str, Any], width: int, height: int) -> bool:
    """Whether a ``width`` x ``height`` frame is still the one the camera wrote: EXIF records its
    pixel dimensions (``PixelXDimension``, ``PixelYDimension``) and they have the frame's aspect
    ratio, in either orientation (the photo as shot, or shrunk uniformly). False when they are
    missing or differ (a crop, or metadata of another image).

    >>> exif_describes_frame({"exif_width": 4000, "exif_height": 3000}, 1600, 1200)
    True
    >>> exif_describes_frame({"exif_width": 4000, "exif_height": 3000}, 1600, 1000)
    False
    """
    try:
        recorded = float(exif.get("exif_width") or 0.0), float(exif.get("exif_height") or 0.0)
    except (TypeError, ValueError):
        return False
    if not (min(recorded) > 0 and width > 0 and height > 0):
        return False
    recorded_aspect = max(recorded) / min(recorded)
    aspect = max(width, height) / min(width, height)
    return abs(recorded_aspect / aspect - 1.0) <= FRAME_ASPECT_TOLERANCE


def intrinsics_from_exif(exif: dict[str, Any], width: int, height: int) -> Intrinsics | None:
    """Square-pixel, centred intrinsics from EXIF, or None when EXIF has no usable focal."""
    found = focal_from_exif(exif, width, height)
    if found is None:
        return None
    focal = found[0]
    return Intrinsics(focal, focal, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def same_camera_from_exif(
    exif1: dict[str, Any], size1: tuple[int, int], exif2: dict[str, Any], size2: tuple[int, int]
) -> str | None:
    """Why two photos were taken by one camera at one setting, or None when EXIF does not say so.

    They were when both record the same ``make`` and ``model``, the same focal length (in mm,
    and its 35 mm equivalent where both give one) and the same digital zoom (missing: 1), and
    the images have one size as displayed (``(width, height)``): then one K fits both.
    Anything missing or different gives None, so photos without EXIF are never tied.

    >>> e = {"make": "Canon", "model": "EOS 5D", "focal_length_mm": 35.0}
    >>> same_camera_from_exif(e, (4000, 3000), dict(e), (4000, 3000))
    'EXIF: Canon EOS 5D at 35 mm, one image size'
    >>> same_camera_from_exif(e, (4000, 3000), {**e, "focal_length_mm": 50.0}, (4000, 3000)) is None
    True
    """
    if tuple(size1) != tuple(size2):
        return None
    for key in ("make", "model", "focal_length_mm"):
        if not exif1.get(key) or exif1.get(key) != exif2.get(key):
            return None
    if exif1.get("focal_length_35mm") and exif2.get("focal_length_35mm"):
        if exif1["focal_length_35mm"] != exif2["focal_length_35mm"]:
            return None
    if float(exif1.get("digital_zoom_ratio") or 1.0) != float(exif2.get("digital_zoom_ratio") or 1.0):
        return None
    return f"EXIF: {exif1['make']} {exif1['model']} at {exif1['focal_length_mm']:g} mm, one image size"
