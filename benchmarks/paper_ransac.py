"""A faithful re-implementation of the paper's published RANSAC, the benchmarks' baseline.

As published (Sec. 3.4 and Implementation Details, and the authors' ``MonocularCalibrator``):
draw ``K_c = 20000`` pixels without replacement; the first ``2 * K_r`` of them form
``K_r = 2048`` two-point hypotheses per axis, ``f = (x1 - x2) / (v1 - v2)``,
``b = (x1 - v1 f + x2 - v2 f) / 2``; every hypothesis is scored on all ``K_c`` pixels by
``sum |(x - b) / f - v| < 0.02``; the best per axis is returned, with no refinement. The 1-DoF
variant scores 2048 focal lengths ``linspace(100, 4096)`` (pixels at 640 px width, scaled with
the image) with the principal point at the image centre (the published ``(w / 2, h / 2)`` is in
coordinates whose origin is the top-left pixel corner).

Written for this benchmark in torch, like wildcam's solvers, so both run on the same
framework and thread settings.
"""

from __future__ import annotations

import numpy as np
import torch

from wildcam.camera import Intrinsics


def _tangents(field: np.ndarray, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    H, W, _ = field.shape
    rays = torch.from_numpy(np.ascontiguousarray(field)).reshape(-1, 3)[index].to(torch.float32)
    x = torch.remainder(index, W).to(torch.float32)
    y = torch.div(index, W, rounding_mode="floor").to(torch.float32)
    return x, y, rays[:, 0] / rays[:, 2], rays[:, 1] / rays[:, 2]


def paper_ransac_4dof(
    field: np.ndarray, seed: int = 0, trials: int = 2048, samples: int = 20000, threshold: float = 0.02
) -> Intrinsics:
    """The published 4-DoF RANSAC; ``field`` is ``(H, W, 3)``."""
    H, W, _ = field.shape
    generator = torch.Generator().manual_seed(seed)
    index = torch.randperm(H * W, generator=generator)[:samples]
    x, y, tx, ty = _tangents(field, index)
    estimate = []
    for u, t in ((x, tx), (y, ty)):
        u1, u2 = u[0 : 2 * trials : 2], u[1 : 2 * trials : 2]
        t1, t2 = t[0 : 2 * trials : 2], t[1 : 2 * trials : 2]
        f = (u1 - u2) / (t1 - t2 + 1e-10)
        b = 0.5 * (u1 - t1 * f + u2 - t2 * f)
        keep = f >= 1e-2
        f, b = f[keep], b[keep]
        score = (((u[None, :] - b[:, None]) / f[:, None] - t[None, :]).abs() < threshold).sum(dim=1)
        best = int(torch.argmax(score))
        estimate += [float(f[best]), float(b[best])]
    fx, cx, fy, cy = estimate
    return Intrinsics(fx, fy, cx, cy, W, H)


def paper_ransac_1dof(
    field: np.ndarray, seed: int = 0, trials: int = 2048, samples: int = 20000, threshold: float = 0.02
) -> Intrinsics:
    """The published 1-DoF focal enumeration; ``field`` is ``(H, W, 3)``."""
    H, W, _ = field.shape
    generator = torch.Generator().manual_seed(seed)
    index = torch.randperm(H * W, generator=generator)[:samples]
    x, y, tx, ty = _tangents(field, index)
    focals = torch.linspace(100.0, 4096.0, trials) * (W / 640.0)
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0  # the image centre, (w / 2, h / 2) in corner coordinates
    score = (((x[None, :] - cx) / focals[:, None] - tx[None, :]).abs() < threshold).sum(dim=1)
    score += (((y[None, :] - cy) / focals[:, None] - ty[None, :]).abs() < threshold).sum(dim=1)
    f = float(focals[int(torch.argmax(score))])
    return Intrinsics(f, f, cx, cy, W, H)
