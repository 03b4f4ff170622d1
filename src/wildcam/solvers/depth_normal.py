"""Intrinsics from a depth map and a surface-normal map (the paper's Sec. 3.2).

On a local plane ``n . P + c = 0`` with ``P = d * K^-1 [x, y, 1]^T`` (``d``: z-depth), two
neighbouring points satisfy ``n . (P(x + 1) - P(x - 1)) = 0``. Writing ``D = d+ - d-`` and
``S = d+ + d-`` for the depths of the two neighbours, and multiplying by ``fy``, the x- and
y-direction constraints are linear in ``X = [fy, by, r * bx, r]`` with ``r = fy / fx``::

    x:  [n3 D, -n2 D, -n1 D, n1 (D x + S)] . X = -n2 D y
    y:  [n3 D, -n2 D, -n1 D, n1 D x]       . X = -n2 (D y + S)

This is the paper's Eq. 11-12 with the central differences made exact for planes (the depth
``d`` of the paper's derivative form becomes the neighbours' mean). A 4-row minimal solver in
a RANSAC picks the consistent rows (pixels whose neighbours lie on the same plane), and a
weighted least-squares solve on the inliers gives the estimate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from ..camera import Intrinsics
from .result import CalibrationError, SolverResult

__all__ = ["solve_from_depth_normal", "depth_normal_equations"]


def _as_tensor(value: Any, name: str) -> torch.Tensor:
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value)).to(torch.float64)
    if isinstance(value, torch.Tensor):
        return value.detach().to(torch.float64)
    raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}")


def depth_normal_equations(
    depth: torch.Tensor, normal: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rows of the linear system at interior pixels ``(xs, ys)`` (``(N,)`` long tensors).

    Returns:
        ``A`` ``(2N, 4)``, ``B`` ``(2N,)`` and the geometry ``(2N, 5)`` = ``[x, y, D, S, axis]``
        needed to normalise residuals (``axis`` 0 for x rows, 1 for y rows).
    """
    n = normal[ys, xs]
    n1, n2, n3 = n[:, 0], n[:, 1], n[:, 2]
    x, y = xs.to(torch.float64), ys.to(torch.float64)
    rows, rhs, geometry = [], [], []
    for axis, (plus, minus) in enumerate(
        ((depth[ys, xs + 1], depth[ys, xs - 1]), (depth[ys + 1, xs], depth[ys - 1, xs]))
    ):
        D, S = plus - minus, plus + minus
        last = n1 * (D * x + S) if axis == 0 else n1 * D * x
        rows.append(torch.stack([n3 * D, -n2 * D, -n1 * D, last], dim=1))
        rhs.append(-n2 * D * y if axis == 0 else -n2 * (D * y + S))
        geometry.append(torch.stack([x, y, D, S, torch.full_like(x, float(axis))], dim=1))
    return torch.cat(rows), torch.cat(rhs), torch.cat(geometry)


def _residual_scale(geometry: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """``fy * |dP|`` for hypotheses ``X`` ``(K, 4)``: dividing a row's residual by it gives
    ``n . dP / |dP|``; returns ``(K, M)``."""
    fy, by, rbx, r = X[:, 0:1], X[:, 1:2], X[:, 2:3], X[:, 3:4]
    x, y, D, S, axis = (geometry[None, :, k] for k in range(5))
    fx, bx = fy / r, rbx / r
    is_x = axis == 0
    dpx = torch.where(is_x, D * (x - bx) + S, D * (x - bx)) / fx
    dpy = torch.where(is_x, D * (y - by), D * (y - by) + S) / fy
    return (fy * torch.sqrt(dpx**2 + dpy**2 + D**2)).clamp_min(1e-30)


def _normalised_residuals(A: torch.Tensor, B: torch.Tensor, geometry: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """``|n . dP| / |dP|`` (sine of the angle between the neighbour step and the local plane)
    for hypotheses ``X`` ``(K, 4)``; returns ``(K, M)``."""
    return ((A @ X.T).T - B[None, :]).abs() / _residual_scale(geometry, X)


def solve_from_depth_normal(
    depth: Any,
    normal: Any,
    *,
    threshold: float = 0.02,
    seed: int = 0,
    hypotheses: int = 512,
    samples: int = 8192,
    refine_iterations: int = 5,
    min_inlier_ratio: float = 0.1,
) -> SolverResult:
    """Recover ``fx, fy, cx, cy`` from a z-depth map and a normal map of the same image.

    Args:
        depth: ``(H, W)`` z-depth (any unit, any global scale); non-finite or ``<= 0`` is invalid.
        normal: ``(H, W, 3)`` surface normals in the camera frame (any sign, any length).
        threshold: inlier threshold on the sine of the angle between a neighbour step and the
            local plane.
        seed: seed of the local random generator.
        hypotheses: minimal 4-row hypotheses.
        samples: random interior pixels (each gives an x and a y equation).
        refine_iterations: weighted least-squares passes on the inliers, the inlier window
            shrinking to three times the rms residual.
        min_inlier_ratio: below this the input is rejected.

    Raises:
        CalibrationError: too few valid pixels or no consistent solution.
    """
    depth_t, normal_t = _as_tensor(depth, "depth"), _as_tensor(normal, "normal")
    if depth_t.ndim != 2 or normal_t.shape != (*depth_t.shape, 3):
        raise ValueError(
            f"depth must be (H, W) and normal (H, W, 3); got {tuple(depth_t.shape)}, {tuple(normal_t.shape)}"
        )
    H, W = depth_t.shape
    if H < 3 or W < 3:
        raise ValueError(f"depth must be at least 3x3, got {H}x{W}")
    generator = torch.Generator(device="cpu").manual_seed(int(seed))
    xs = torch.randint(1, W - 1, (samples,), generator=generator).to(depth_t.device)
    ys = torch.randint(1, H - 1, (samples,), generator=generator).to(depth_t.device)
    A, B, geometry = depth_normal_equations(depth_t, normal_t, xs, ys)
    ok = torch.isfinite(A).all(dim=1) & torch.isfinite(B) & (geometry[:, 3] > 0) & (A.abs().sum(dim=1) > 0)
    for neighbour in (depth_t[ys, xs + 1], depth_t[ys, xs - 1], depth_t[ys + 1, xs], depth_t[ys - 1, xs]):
        ok &= torch.cat([neighbour > 0, neighbour > 0])
    A, B, geometry = A[ok], B[ok], geometry[ok]
    if A.shape[0] < 16:
        raise CalibrationError(f"only {A.shape[0]} usable depth/normal equations; depth or normals are invalid")

    picks = torch.randint(A.shape[0], (hypotheses, 4), generator=generator).to(A.device)
    X, info = torch.linalg.solve_ex(A[picks], B[picks])
    good = (info == 0) & torch.isfinite(X).all(dim=1) & (X[:, 0] > 0) & (X[:, 3] > 0)
    X = X[good]
    if X.shape[0] == 0:
        raise CalibrationError("no minimal sample gave a valid camera: the depth and normals are degenerate")
    counts = (_normalised_residuals(A, B, geometry, X) < threshold).sum(dim=1)
    best = X[int(torch.argmax(counts))]

    window = threshold
    for _ in range(refine_iterations):
        residual = _normalised_residuals(A, B, geometry, best[None])[0]
        inliers = residual < window
        if int(inliers.sum()) < 8:
            break
        # weight rows so that each residual is the normalised one of the current estimate
        weight = 1.0 / _residual_scale(geometry[inliers], best[None])[0]
        solution = torch.linalg.lstsq(A[inliers] * weight[:, None], B[inliers] * weight).solution
        if not (torch.isfinite(solution).all() and solution[0] > 0 and solution[3] > 0):
            break
        best = solution
        refined = _normalised_residuals(A[inliers], B[inliers], geometry[inliers], best[None])[0]
        window = min(threshold, max(3.0 * float(torch.sqrt((refined**2).mean())), 1e-12))

    residual = _normalised_residuals(A, B, geometry, best[None])[0]
    ratio = float((residual < threshold).double().mean())
    if ratio < min_inlier_ratio:
        raise CalibrationError(f"no consistent camera: inlier ratio {ratio:.3f} < {min_inlier_ratio}")
    fy, by, rbx, r = (float(v) for v in best)
    fx, bx = fy / r, rbx / r
    if not all(math.isfinite(v) for v in (fx, fy, bx, by)):
        raise CalibrationError("the depth/normal solve gave non-finite intrinsics")
    per_axis = [float((residual[geometry[:, 4] == k] < threshold).double().mean()) for k in (0, 1)]
    return SolverResult(
        intrinsics=Intrinsics(fx, fy, bx, by, W, H),
        camera_model="full",
        inlier_ratio_x=per_axis[0],
        inlier_ratio_y=per_axis[1],
        score=float(counts.max()),
        hypotheses=int(X.shape[0]),
        residual_std_x=math.nan,
        residual_std_y=math.nan,
        focal_rel_std=math.nan,
        extra={"equations": int(A.shape[0])},
    )
