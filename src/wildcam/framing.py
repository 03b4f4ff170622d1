"""Photos in a frame that is not the camera's: uniform bars (a letterbox, a pillarbox) trimmed
before calibrating, and the content's answer moved back to the photo as given.

:func:`photo_bars` finds the bars to trim (:mod:`wildcam.borders`; never for a photo whose EXIF
describes its frame), :func:`shared_bars` those every frame of a video has,
:func:`trimmed_photo` cuts them off, and :func:`framed_calibration` moves the content's K by the
bars' widths. A JPEG decoded smaller than its file (:attr:`~wildcam.io.LoadedImage.decode_scale`)
is another such frame: :func:`file_calibration` takes its answer to the file's pixels.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .borders import Borders, find_uniform_borders, symmetric_trim
from .calibration import Calibration
from .camera import Intrinsics, resize_transform
from .content import MIN_IMAGE_SIDE
from .enlargement import transformed_calibration
from .exif import exif_describes_frame
from .io import LoadedImage

__all__ = ["file_calibration", "framed_calibration", "photo_bars", "shared_bars", "trimmed_photo"]


def photo_bars(item: LoadedImage, *, use_exif: bool = True) -> Borders | None:
    """The uniform bars to trim off a photo before calibrating it (a letterbox or pillarbox:
    :func:`~wildcam.borders.symmetric_trim`), or None when there are none. A photo whose EXIF
    (with ``use_exif``) describes its frame is the camera's frame as shot
    (:func:`~wildcam.exif.exif_describes_frame`) and is never trimmed."""
    width, height = item.size
    if use_exif and exif_describes_frame(item.exif, width, height):
        return None
    bars = symmetric_trim(find_uniform_borders(item.pixels), width, height)
    content = (width - bars.left - bars.right, height - bars.top - bars.bottom)
    return bars if bars.any and min(content) >= MIN_IMAGE_SIDE else None


def shared_bars(frames: Sequence[LoadedImage], *, use_exif: bool = True) -> Borders | None:
    """The bars to trim off every one of ``frames`` (one size): on each edge the narrowest of
    their :func:`photo_bars` (a dark frame's bars reach into its content; the video's do not), or
    None when a frame has none."""
    found = [photo_bars(item, use_exif=use_exif) for item in frames]
    if not found or any(b is None for b in found):
        return None
    sides = ("left", "top", "right", "bottom")
    bars = Borders(**{side: min(getattr(b, side) for b in found if b is not None) for side in sides})
    return bars if bars.any else None


def trimmed_photo(item: LoadedImage, bars: Borders) -> LoadedImage:
    """``item`` without its ``bars`` (pixels copied, so the content is contiguous)."""
    width, height = item.size
    pixels = item.pixels[bars.top : height - bars.bottom, bars.left : width - bars.right]
    return dataclasses.replace(item, pixels=np.ascontiguousarray(pixels))


def framed_calibration(result: Calibration, bars: Borders, size: tuple[int, int]) -> Calibration:
    """``result`` (of a photo's content, its ``bars`` trimmed) for the photo of ``size`` as given:
    K, the solves and the field's cell-to-pixel map move by the bars' widths (focal lengths and
    the camera model unchanged: the bars are symmetric). ``evidence["borders"]`` records them;
    ``crop_lines`` and ``chromatic`` (in the content's pixels) are dropped."""
    shift = np.array([[1.0, 0.0, bars.left], [0.0, 1.0, bars.top], [0.0, 0.0, 1.0]])
    moved = transformed_calibration(result, shift, size)
    evidence = {**(result.evidence or {}), "borders": {**bars.as_dict(), "trimmed": True}}
    return dataclasses.replace(moved, evidence=evidence, crop_lines=None, chromatic=None)


def file_calibration(result: Calibration, scale: int, size: tuple[int, int]) -> Calibration:
    """``result`` (of a JPEG decoded at ``1/scale`` of its file, :func:`wildcam.io.load_image`)
    for the file's image of ``size = (width, height)`` as displayed.

    K, the solves and the field's cell-to-pixel map go through the decode's resize
    (``x_file = (x + 0.5) scale - 0.5``); a simple camera stays centred on the file's frame
    exactly (a side that is not a multiple of ``scale`` ends in a partial decoded pixel). Each
    evidence's ``focal`` is scaled too, and ``evidence["decoded"]`` records the reduction; other
    pixel values in the evidence (bars, principal-point notes) stay the decoded photo's, and
    ``crop_lines`` and ``chromatic`` (in its pixels) are dropped.

    >>> from wildcam.calibration import Calibration
    >>> k = Intrinsics(100.0, 100.0, 49.5, 37.5, 100, 76)
    >>> done = file_calibration(Calibration(k, "simple", "auto", 1.0, None, None, None, None), 2, (199, 151))
    >>> done.intrinsics.fx, done.intrinsics.cx, done.intrinsics.cy, done.evidence["decoded"]["scale"]
    (200.0, 99.0, 75.0, 2)
    """
    width, height = size
    moved = transformed_calibration(result, resize_transform(scale, scale), size)
    intrinsics = moved.intrinsics
    if result.camera_model == "simple":
        intrinsics = Intrinsics(intrinsics.fx, intrinsics.fy, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
    evidence = {
        name: {**entry, "focal": entry["focal"] * scale}
        if isinstance(entry, dict) and isinstance(entry.get("focal"), (int, float)) else entry
        for name, entry in (result.evidence or {}).items()
    }
    decoded = result.intrinsics
    evidence["decoded"] = {"scale": scale, "width": decoded.width, "height": decoded.height,
                           "note": f"the JPEG was decoded at 1/{scale} of its size (over the pixel limit)"}
    return dataclasses.replace(moved, intrinsics=intrinsics, evidence=evidence, crop_lines=None, chromatic=None)
