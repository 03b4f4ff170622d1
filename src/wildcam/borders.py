"""Uniform bars around a photo (letterbox, pillarbox, a padded canvas), found so they can be trimmed.

A video frame shown in a wider or taller player, a screenshot of one, or a photo padded to a
fixed aspect has bars of one colour along two opposite edges. They are not part of the camera's
view: the network reads them as scene, the line detector finds the bars' edges as long straight
lines, and the FoV prior would refer to a frame the camera never had. Such bars are symmetric (the
content is centred), so the photo minus equal bars on both sides of an axis is the camera's frame
with its principal point where it was, and K of the photo is K of the content moved by the bars'
widths: ``cx = cx_content + left``, ``cy = cy_content + top`` (focal lengths unchanged).

:func:`find_uniform_borders` measures the bars on each edge: the rows (or columns) from the edge
inward whose pixels all but ``OUTLIER_SHARE`` lie within ``tolerance`` grey levels of the edge's
colour. :func:`symmetric_trim` keeps, per axis, the bars on both of its edges when both are at
least ``MIN_BAR_SHARE`` of the side wide and of one colour, and trims the narrower width (and a
margin for JPEG's ringing) on both sides, so that the trimmed content stays centred. One-sided
bands (a blown-out sky at the top only), bars of two colours (a white sky over a black floor) and
bars too wide to leave a photo are left alone.

>>> import numpy as np
>>> photo = np.full((100, 160, 3), 90, np.uint8); photo[::7] = 200  # content with structure
>>> boxed = np.zeros((140, 160, 3), np.uint8); boxed[20:120] = photo
>>> symmetric_trim(find_uniform_borders(boxed), boxed.shape[1], boxed.shape[0])
Borders(left=0, top=28, right=0, bottom=28)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Borders", "find_uniform_borders", "symmetric_trim", "TOLERANCE", "OUTLIER_SHARE"]

#: grey levels a bar's pixel may differ from the edge's colour (JPEG noise in flat bars is 1-3)
TOLERANCE = 10
#: share of a bar row's pixels that may differ more (a few compression artefacts, a logo's speck)
OUTLIER_SHARE = 0.005
#: a bar is at least this share of the side it lies across, and at least 2 px
MIN_BAR_SHARE = 0.01
#: trimmed beyond the uniform rows: JPEG's 8 x 8 blocks ring across a bar's edge, so the last rows of a
#: compressed bar are not uniform, and a dark line left at the content's edge reads as a scene line
#: and as a periodic pattern (measured: bars of 165 px found as 163 after a save at quality 85).
#: Trimming a little content instead costs nothing: the trim stays symmetric and K is moved by it
TRIM_MARGIN = 8
#: the content left after trimming keeps at least this share of each side (a 9:16 portrait video
#: pillarboxed into a 16:9 frame keeps 0.32 of the width)
MIN_CONTENT_SHARE = 0.25


@dataclass(frozen=True)
class Borders:
    """Widths in pixels of the bars on each edge of an image."""

    left: int = 0
    top: int = 0
    right: int = 0
    bottom: int = 0

    @property
    def any(self) -> bool:
        return bool(self.left or self.top or self.right or self.bottom)

    def as_dict(self) -> dict[str, int]:
        return {"left": self.left, "top": self.top, "right": self.right, "bottom": self.bottom}


def find_uniform_borders(image: np.ndarray, tolerance: int = TOLERANCE) -> tuple[Borders, dict[str, np.ndarray]]:
    """The uniform bars on each edge of ``image`` and each bar's colour.

    Args:
        image: ``(H, W)`` or ``(H, W, C)`` uint8.
        tolerance: grey levels a bar pixel may differ from its edge's colour (any channel).

    Returns:
        ``(borders, colours)``: the bars' widths (a bar reaches at most half the side), and for
        each edge (``"left"``, ``"top"``, ``"right"``, ``"bottom"``) its colour, ``(C,)``: the
        per-channel median of its outermost row or column.
    """
    pixels = np.asarray(image)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if pixels.ndim != 3 or pixels.shape[0] < 2 or pixels.shape[1] < 2:
        raise ValueError(f"image must be (H, W) or (H, W, C) with both sides >= 2, got shape {np.shape(image)}")
    height, width = pixels.shape[:2]
    views = {  # each edge as (lines from the edge inward, pixels along a line, channels)
        "top": pixels[: height // 2],
        "bottom": pixels[::-1][: height // 2],
        "left": pixels[:, : width // 2].transpose(1, 0, 2),
        "right": pixels[:, ::-1][:, : width // 2].transpose(1, 0, 2),
    }
    widths, colours = {}, {}
    for edge, lines in views.items():
        colour = np.median(lines[0], axis=0).astype(np.int16)
        widths[edge] = _bar_width(lines, colour, tolerance)
        colours[edge] = colour
    return Borders(**widths), colours


def _bar_width(lines: np.ndarray, colour: np.ndarray, tolerance: int) -> int:
    """How many of ``lines`` ``(n, length, C)``, from the first, are uniform in ``colour``; read in
    blocks that double in size, so that a photo without bars costs one block."""
    start, block = 0, 8
    while start < len(lines):
        chunk = lines[start : start + block].astype(np.int16)
        off = (np.abs(chunk - colour).max(axis=2) > tolerance).mean(axis=1) > OUTLIER_SHARE
        if off.any():
            return start + int(np.argmax(off))
        start, block = start + len(chunk), 2 * block
    return len(lines)


def symmetric_trim(found: tuple[Borders, dict[str, np.ndarray]], width: int, height: int,
                   tolerance: int = TOLERANCE, margin: int = TRIM_MARGIN) -> Borders:
    """The bars to trim from a ``width`` x ``height`` image, equal on the two edges of each axis.

    ``found`` is :func:`find_uniform_borders`'s answer. An axis is trimmed by the narrower of
    its two bars plus ``margin`` px (see :data:`TRIM_MARGIN`) when both bars are at least
    ``max(2, MIN_BAR_SHARE * side)`` px, their colours agree within ``tolerance`` and at least
    ``MIN_CONTENT_SHARE`` of the side is left; else not at all.
    """
    borders, colours = found
    out = {"left": 0, "top": 0, "right": 0, "bottom": 0}
    for first, second, side in (("left", "right", width), ("top", "bottom", height)):
        bar = min(getattr(borders, first), getattr(borders, second))
        same_colour = np.abs(colours[first] - colours[second]).max() <= tolerance
        trim = bar + margin
        if bar >= max(2, MIN_BAR_SHARE * side) and same_colour and side - 2 * trim >= MIN_CONTENT_SHARE * side:
            out[first] = out[second] = trim
    return Borders(**out)
