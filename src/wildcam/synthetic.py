"""Synthetic inputs with known answers, for tests and benchmarks: random cameras, corrupted
incidence fields and depth/normal maps of plane scenes. Every function takes an explicit
``numpy.random.Generator``."""

from __future__ import annotations

import math

import numpy as np

from .camera import Intrinsics
from .incidence import incidence_field

__all__ = ["random_camera", "corrupt_field", "plane_scene"]


def random_camera(
    rng: np.random.Generator,
    width: int = 640,
    height: int = 480,
    fov_range: tuple[float, float] = (25.0, 110.0),
    aspect_range: tuple[float, float] = (0.7, 1.4),
    offset: float = 0.25,
) -> Intrinsics:
    """A camera with horizontal FoV uniform in ``fov_range`` (degrees), ``fy / fx`` uniform in
    ``aspect_range`` and the principal point up to ``offset`` of the size off centre."""
    fov = rng.uniform(*fov_range)
    fx = 0.5 * width / math.tan(math.radians(fov) / 2)
    fy = fx * rng.uniform(*aspect_range)
    cx = (width - 1) / 2 + rng.uniform(-offset, offset) * width
    cy = (height - 1) / 2 + rng.uniform(-offset, offset) * height
    return Intrinsics(fx, fy, cx, cy, width, height)


def corrupt_field(field: np.ndarray, rng: np.random.Generator, sigma: float, outlier_ratio: float) -> np.ndarray:
    """``(H, W, 3)`` unit field with Gaussian noise ``sigma`` added to the tangents
    ``(v1 / v3, v2 / v3)`` and a share ``outlier_ratio`` of pixels replaced by wild rays whose
    tangents are uniform over 1.5 times the field's tangent range."""
    t = field[..., :2] / field[..., 2:]
    span = float(np.abs(t).max()) * 1.5
    t = t + rng.normal(0.0, sigma, t.shape)
    out = rng.random(t.shape[:2]) < outlier_ratio
    t[out] = rng.uniform(-span, span, (int(out.sum()), 2))
    rays = np.concatenate([t, np.ones(t.shape[:2] + (1,))], axis=-1)
    return (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).astype(np.float32)


_ROOM = [((0, 1, 0), -1.5), ((0, -1, 0), -2.0), ((1, 0, 0.3), -3.0), ((-1, 0.1, 0.4), -4.0), ((0.2, 0.1, -1), 8.0)]


def plane_scene(cam: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Exact z-depth ``(H, W)`` and unit normals ``(H, W, 3)`` of a room of five planes
    (floor, ceiling, two walls, a back wall) seen by ``cam``; pixels that see no plane get
    depth 0."""
    field = incidence_field(cam, normalize=False, dtype=np.float64)
    depth = np.full(field.shape[:2], np.inf)
    normal = np.zeros(field.shape)
    for direction, offset in _ROOM:
        n = np.asarray(direction, float) / np.linalg.norm(direction)
        # plane n.P + offset = 0 with P = d v  =>  d = -offset / (n.v)
        with np.errstate(divide="ignore"):
            d = -offset / (field @ n)
        hit = (d > 0) & (d < depth)
        depth[hit] = d[hit]
        normal[hit] = n
    depth[~np.isfinite(depth)] = 0.0
    return depth, normal
