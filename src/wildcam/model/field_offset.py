"""The trained network's systematic shift of its field, and undoing it at inference.

A network trained on exact fields still reads the principal point off by an amount that depends
on the shape of its input, not on the photo: on views rendered from its own training panoramas
with a centred principal point, the shipped network's 4-DoF solve puts ``cx`` 8-28 network
pixels right of the centre on landscape inputs and 8-14 left on portrait ones, and ``cy`` 27-40
below it on portrait and square inputs, 14-22 above it at 2:1-3.3:1 (at a long side of 320; at
224 the shift has the other sign, at 448 it is twice as large). It also shows on real photos and
their mirror images alike, so it is the network's, not the scenes'.

The shift behaves as a translation of the field: the ray the network puts at network pixel ``x``
belongs at ``x - dx``. :class:`FieldOffset` holds it as a table over the input's aspect ratio
``w_r / h_r`` at one network long side (measured by ``scripts/measure_field_offset.py`` on the
training panoramas only, and kept on the weights' card as ``meta["field_offset"]``);
:meth:`FieldOffset.corrected_cell_to_pixel` moves the output cells' pixel positions by it, so
every solver sees the corrected field. At any other long side no correction is made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FieldOffset"]


@dataclass(frozen=True)
class FieldOffset:
    """The field's shift ``(dx, dy)`` in network-input pixels, by input aspect ratio.

    Attributes:
        long_side: the network input long side it was measured at (pixels).
        aspects: increasing input aspect ratios ``w_r / h_r`` of the table.
        dx, dy: the shift at each aspect (network pixels; positive: right / down). Between two
            aspects it is interpolated linearly in ``log(aspect)``; past the ends it is held.
    """

    long_side: int
    aspects: tuple[float, ...]
    dx: tuple[float, ...]
    dy: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.aspects)
        if n == 0 or len(self.dx) != n or len(self.dy) != n:
            raise ValueError(
                f"field offset: aspects, dx and dy need one entry each, got {n}, {len(self.dx)}, {len(self.dy)}"
            )
        increasing = list(self.aspects) == sorted(set(self.aspects))
        if not increasing or any(not (math.isfinite(a) and a > 0) for a in self.aspects):
            raise ValueError(f"field offset: aspects must be positive and increasing, got {self.aspects}")
        if not all(math.isfinite(v) for v in (*self.dx, *self.dy)):
            raise ValueError("field offset: dx and dy must be finite")
        if self.long_side < 1:
            raise ValueError(f"field offset: long_side must be positive, got {self.long_side}")

    @classmethod
    def from_card(cls, meta: dict[str, Any]) -> FieldOffset | None:
        """The card's ``meta["field_offset"]``, or None when it has none."""
        entry = meta.get("field_offset")
        if not entry:
            return None
        return cls(
            int(entry["long_side"]),
            tuple(float(a) for a in entry["aspects"]),
            tuple(float(v) for v in entry["dx"]),
            tuple(float(v) for v in entry["dy"]),
        )

    def to_card(self) -> dict[str, Any]:
        return {"long_side": self.long_side, "aspects": list(self.aspects), "dx": list(self.dx), "dy": list(self.dy)}

    def at(self, resized_size: tuple[int, int]) -> tuple[float, float]:
        """``(dx, dy)`` in network pixels for a network input of ``resized_size = (w_r, h_r)``."""
        w, h = resized_size
        log_aspect = math.log(w / h)
        grid = np.log(np.asarray(self.aspects))
        return float(np.interp(log_aspect, grid, self.dx)), float(np.interp(log_aspect, grid, self.dy))

    def corrected_cell_to_pixel(
        self, cell_to_pixel: np.ndarray, resized_size: tuple[int, int], scale: tuple[float, float], long_side: int
    ) -> np.ndarray:
        """``cell_to_pixel`` (3x3, output cell -> photo pixel) with the cells moved by minus the
        shift, converted to photo pixels by the layout's per-axis ``scale`` (network pixels per
        photo pixel); unchanged when ``long_side`` is not the one measured."""
        if long_side != self.long_side:
            return cell_to_pixel
        dx, dy = self.at(resized_size)
        corrected = np.array(cell_to_pixel, dtype=np.float64, copy=True)
        corrected[0, 2] -= dx / scale[0]
        corrected[1, 2] -= dy / scale[1]
        return corrected
