"""Sampling an incidence field into (pixel, tangent) pairs for the solvers.

The solvers never touch the whole field: they draw seeded random pixels and read the rays
there, which keeps them fast at any resolution. A field may be a numpy array or a torch tensor
(CPU or CUDA); the work happens in torch on the field's device, in float64.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from .result import CalibrationError

__all__ = ["FieldSamples", "as_field_tensor", "sample_field", "cell_to_pixel_affine"]

_MIN_VALID = 16


def as_field_tensor(field: Any) -> torch.Tensor:
    """View ``field`` (numpy array or torch tensor, ``(H, W, 3)``) as a torch tensor without copying
    when possible. Raises :class:`ValueError` for the wrong shape or type."""
    if isinstance(field, np.ndarray):
        if not np.issubdtype(field.dtype, np.floating):
            raise ValueError(f"field must hold floats, got dtype {field.dtype}")
        tensor = torch.from_numpy(np.ascontiguousarray(field))
    elif isinstance(field, torch.Tensor):
        if not field.is_floating_point():
            raise ValueError(f"field must hold floats, got dtype {field.dtype}")
        tensor = field.detach()
    else:
        raise TypeError(f"field must be a numpy array or a torch tensor, got {type(field).__name__}")
    if tensor.ndim != 3 or tensor.shape[-1] != 3:
        raise ValueError(f"field must have shape (H, W, 3), got {tuple(tensor.shape)}")
    if tensor.shape[0] < 2 or tensor.shape[1] < 2:
        raise ValueError(f"field must be at least 2x2, got {tuple(tensor.shape[:2])}")
    return tensor


def cell_to_pixel_affine(cell_to_pixel: Any | None) -> tuple[float, float, float, float]:
    """``(sx, ox, sy, oy)`` of a diagonal affine map from field cell ``(j, i)`` to image pixel
    ``(sx * j + ox, sy * i + oy)``; ``None`` is the identity. Accepts a 3x3 matrix."""
    if cell_to_pixel is None:
        return 1.0, 0.0, 1.0, 0.0
    M = np.asarray(cell_to_pixel, dtype=np.float64)
    if M.shape != (3, 3) or abs(M[0, 1]) > 0 or abs(M[1, 0]) > 0 or np.any(M[2] != (0, 0, 1)):
        raise ValueError("cell_to_pixel must be a 3x3 axis-aligned affine matrix [[sx,0,ox],[0,sy,oy],[0,0,1]]")
    if M[0, 0] <= 0 or M[1, 1] <= 0:
        raise ValueError("cell_to_pixel must have positive scales")
    return float(M[0, 0]), float(M[0, 2]), float(M[1, 1]), float(M[1, 2])


@dataclass
class FieldSamples:
    """Random pixels of a field and their ray tangents, all ``(N,)`` float64 tensors.

    ``x``, ``y`` are image pixel coordinates (after ``cell_to_pixel``); ``tx = v1 / v3`` and
    ``ty = v2 / v3``. ``valid_fraction`` is the share of drawn pixels with a usable ray.
    """

    x: torch.Tensor
    y: torch.Tensor
    tx: torch.Tensor
    ty: torch.Tensor
    valid_fraction: float

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def head(self, n: int) -> FieldSamples:
        """The first ``n`` samples (the draw is random, so this is a random subset)."""
        return FieldSamples(self.x[:n], self.y[:n], self.tx[:n], self.ty[:n], self.valid_fraction)


def sample_field(
    field: torch.Tensor,
    n: int,
    generator: torch.Generator,
    *,
    mask: Any | None = None,
    cell_to_pixel: Any | None = None,
) -> FieldSamples:
    """Draw ``n`` pixels uniformly (with replacement) and return their coordinates and tangents.

    Args:
        field: ``(H, W, 3)`` rays of any positive scale.
        n: number of draws.
        generator: a CPU ``torch.Generator``; the draw is identical on every device.
        mask: optional ``(H, W)`` bool array, True where the field may be used.
        cell_to_pixel: see :func:`cell_to_pixel_affine`.

    Raises:
        CalibrationError: fewer than 16 usable rays were drawn.
    """
    H, W, _ = field.shape
    sx, ox, sy, oy = cell_to_pixel_affine(cell_to_pixel)
    if mask is not None:
        mask_t = torch.as_tensor(np.asarray(mask) if not isinstance(mask, torch.Tensor) else mask)
        if tuple(mask_t.shape) != (H, W):
            raise ValueError(f"mask must have shape {(H, W)}, got {tuple(mask_t.shape)}")
        allowed = torch.nonzero(mask_t.reshape(-1).to(torch.bool).cpu()).squeeze(1)
        if allowed.numel() < _MIN_VALID:
            raise CalibrationError(f"the mask leaves {allowed.numel()} pixels; at least {_MIN_VALID} are needed")
        flat = allowed[torch.randint(allowed.numel(), (n,), generator=generator)]
    else:
        flat = torch.randint(H * W, (n,), generator=generator)
    flat = flat.to(field.device)
    rays = field.reshape(-1, 3)[flat].to(torch.float64)
    z = rays[:, 2]
    ok = torch.isfinite(rays).all(dim=1) & (z > 1e-6 * rays.abs().amax(dim=1).clamp_min(1e-30))
    tx = rays[:, 0] / z
    ty = rays[:, 1] / z
    ok &= (tx.abs() < 1e3) & (ty.abs() < 1e3)
    n_ok = int(ok.sum())
    if n_ok < _MIN_VALID:
        raise CalibrationError(
            f"only {n_ok} of {n} sampled rays are usable (finite, pointing forward); the field is empty or invalid"
        )
    flat = flat[ok].to(torch.float64)
    x = torch.remainder(flat, W) * sx + ox
    y = torch.div(flat, W, rounding_mode="floor") * sy + oy
    return FieldSamples(x, y, tx[ok], ty[ok], n_ok / n)
