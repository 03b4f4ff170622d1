"""The trained network's systematic shift of its field, and undoing it at inference.

A network trained on exact fields still reads the principal point off by an amount that depends
on the shape of its input, not on the photo: on views rendered from its own training panoramas
with a centred principal point, the shipped network's 4-DoF solve puts ``cx`` 13-31 network
pixels right of the centre on landscape inputs and 4-23 left on portrait ones, and ``cy`` 28-38
below it on portrait and square inputs, 7-23 above it at 16:9-3.3:1 (at a long side of 320; at
224 the 4:3 shift has the other sign, at 448 it is over twice as large). It also shows on real photos and
their mirror images alike, so it is the network's, not the scenes'.

The shift behaves as a translation of the field: the ray the network puts at network pixel ``x``
belongs at ``x - dx``. :class:`FieldOffset` holds it as a table over the input's aspect ratio
``w_r / h_r`` at one network long side (measured by ``scripts/measure_field_offset.py`` on the
training panoramas only, and kept on the weights' card as ``meta["field_offset"]``). At any other
long side no correction is made.

Only the 4-DoF solve's principal point is corrected (:meth:`FieldOffset.shifted`, applied by
:meth:`wildcam.calibrator.Calibrator.solve_field`). The 1-DoF solve keeps the field as predicted:
measured (``bench_calibration.py``, docs/model_history.md, "Session 22"), moving the field's cells for every
solver left its 1-DoF focal about where it was (median log error within 0.01 on five of seven
folders, +0.04 on two) but raised its inlier ratios, which the fusion reads as confidence, and
the default's genuine e_f went from 0.067 to 0.078.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..camera import Intrinsics
from ..solvers import SolverResult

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

    def at(self, size: tuple[int, int]) -> tuple[float, float]:
        """``(dx, dy)`` in network pixels for an input of the aspect of ``size = (width, height)``
        (the photo's or the network input's: only their ratio is used)."""
        w, h = size
        log_aspect = math.log(w / h)
        grid = np.log(np.asarray(self.aspects))
        return float(np.interp(log_aspect, grid, self.dx)), float(np.interp(log_aspect, grid, self.dy))

    def photo_shift(self, image_size: tuple[int, int], long_side: int) -> tuple[float, float]:
        """``(dx, dy)`` in the photo's pixels for a photo of ``image_size = (width, height)`` run
        at network input ``long_side`` (``(0, 0)`` at a long side other than the measured one)."""
        if long_side != self.long_side:
            return 0.0, 0.0
        w, h = image_size
        dx, dy = self.at((w, h))
        per_network_pixel = max(w, h) / long_side
        return dx * per_network_pixel, dy * per_network_pixel

    def shifted(self, solve: SolverResult, long_side: int) -> SolverResult:
        """A 4-DoF solve with its principal point moved by minus :meth:`photo_shift` (recorded
        in ``extra["field_offset"]``). The 4-DoF fit is a line per axis with a free offset, so
        this is exactly the solve of the field with its cells moved by minus the shift."""
        k = solve.intrinsics
        dx, dy = self.photo_shift(k.size, long_side)
        if dx == 0.0 and dy == 0.0:
            return solve
        moved = Intrinsics(k.fx, k.fy, k.cx - dx, k.cy - dy, k.width, k.height)
        return dataclasses.replace(solve, intrinsics=moved, extra={**solve.extra, "field_offset": (dx, dy)})
