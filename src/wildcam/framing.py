"""Photos in a frame that is not the camera's: uniform bars (a letterbox, a pillarbox) trimmed
before calibrating, and the content's answer moved back to the photo as given.

:func:`photo_bars` finds the bars to trim (:mod:`wildcam.borders`; never for a photo whose EXIF
describes its frame), :func:`shared_bars` those every frame of a video has,
:func:`trimmed_photo` cuts them off, and :func:`framed_calibration` moves the content's K by the
bars' widths.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .borders import Borders, find_uniform_borders, symmetric_trim
from .calibration import Calibration
from .content import MIN_IMAGE_SIDE
from .enlargement import transformed_calibration
from .exif import exif_describes_frame
from .io import LoadedImage

__all__ = ["framed_calibration", "photo_bars", "shared_bars", "trimmed_photo"]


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
