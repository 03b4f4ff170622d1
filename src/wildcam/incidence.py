"""The incidence field: K <-> per-pixel unit rays ``v(p) = normalise(K^-1 [x, y, 1]^T)``.

Shapes: a field is ``(H, W, 3)``; row ``y``, column ``x`` holds the ray of pixel ``(x, y)``
(OpenCV convention, see :mod:`wildcam.camera`). Only the direction of a ray matters: the
solvers accept any positive scale. Functions take numpy arrays; the solvers also take torch
tensors.
"""

from __future__ import annotations

import numpy as np

from .camera import Intrinsics

__all__ = ["pixel_grid", "incidence_field", "rays_to_pixels", "field_tangents"]


def pixel_grid(width: int, height: int, dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates ``(xs, ys)``, each ``(H, W)``: ``xs[y, x] = x``, ``ys[y, x] = y``."""
    xs = np.arange(width, dtype=dtype)
    ys = np.arange(height, dtype=dtype)
    return np.broadcast_to(xs[None, :], (height, width)), np.broadcast_to(ys[:, None], (height, width))


def incidence_field(intr: Intrinsics, *, normalize: bool = True, dtype: type = np.float32) -> np.ndarray:
    """Incidence field of a camera.

    Args:
        intr: the camera; the field has its ``height x width``.
        normalize: unit rays when True, else rays with third component 1 (``[vx, vy, 1]``).

    Returns:
        ``(H, W, 3)`` array of ``dtype``.

    >>> cam = Intrinsics(100.0, 100.0, 1.0, 0.0, 3, 1)
    >>> incidence_field(cam, normalize=False)[0, :, 0].tolist()
    [-0.009999999776482582, 0.0, 0.009999999776482582]
    """
    xs, ys = pixel_grid(intr.width, intr.height)
    rays = np.empty((intr.height, intr.width, 3), dtype=np.float64)
    rays[..., 0] = (xs - intr.cx) / intr.fx
    rays[..., 1] = (ys - intr.cy) / intr.fy
    rays[..., 2] = 1.0
    if normalize:
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return rays.astype(dtype, copy=False)


def field_tangents(field: np.ndarray) -> np.ndarray:
    """``(H, W, 2)`` tangents ``(v1 / v3, v2 / v3)`` of a field of any positive scale.

    Rays with ``v3 <= 0`` (behind the camera) become NaN.
    """
    field = np.asarray(field, dtype=np.float64)
    if field.ndim != 3 or field.shape[-1] != 3:
        raise ValueError(f"field must be (H, W, 3), got shape {field.shape}")
    z = field[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        tangents = np.where(z > 0, field[..., :2] / np.where(z > 0, z, 1.0), np.nan)
    return tangents


def rays_to_pixels(intr: Intrinsics, rays: np.ndarray) -> np.ndarray:
    """Project rays ``(..., 3)`` (camera frame, ``z > 0``) to pixels ``(..., 2)``: the inverse
    of :func:`incidence_field`."""
    rays = np.asarray(rays, dtype=np.float64)
    if rays.shape[-1] != 3:
        raise ValueError(f"rays must have a last axis of 3, got shape {rays.shape}")
    z = rays[..., 2]
    return np.stack([intr.fx * rays[..., 0] / z + intr.cx, intr.fy * rays[..., 1] / z + intr.cy], axis=-1)
