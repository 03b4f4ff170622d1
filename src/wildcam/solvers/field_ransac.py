"""Intrinsics from an incidence field: the paper's RANSAC (Sec. 3.4) plus an unbiased refinement.

Along each axis the tangent of a ray is an affine function of the pixel coordinate,
``tx = (x - cx) / fx = a * x + c`` with ``a = 1 / fx`` and ``c = -cx / fx`` (same for y). The
solvers

1. draw seeded random pixels of the field (never the whole field, so the cost does not grow
   with resolution);
2. score hypotheses on a small sample with the paper's inlier count
   ``|(x - b) / f - v| < threshold`` — two-point line hypotheses per axis for 4-DoF, an
   enumeration of focal lengths over a field-of-view range for 1-DoF;
3. refine the best one on a larger sample by iterated least squares of the *tangents on the
   pixel coordinates* (the noise lives in the rays, so this regression is unbiased, whereas
   the two-point estimate and a regression of pixels on rays are not), inside a window of
   three robust standard deviations of the residuals (which may be wider than the scoring
   threshold when the field is noisier than it).

Both accept numpy arrays or torch tensors (CPU or CUDA) and are pure: the only randomness is a
local ``torch.Generator`` seeded by ``seed``.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ..camera import Intrinsics
from .field_samples import FieldSamples, as_field_tensor, cell_to_pixel_affine, sample_field
from .result import CalibrationError, SolverResult

__all__ = ["solve_4dof", "solve_1dof"]


def _image_size(field: torch.Tensor, cell_to_pixel: Any, image_size: tuple[int, int] | None) -> tuple[int, int]:
    if image_size is not None:
        w, h = int(image_size[0]), int(image_size[1])
        if w <= 0 or h <= 0:
            raise ValueError(f"image_size must be positive, got {image_size}")
        return w, h
    sx, _, sy, _ = cell_to_pixel_affine(cell_to_pixel)
    return round(field.shape[1] * sx), round(field.shape[0] * sy)


def _draw(field: Any, n: int, seed: int, mask: Any, cell_to_pixel: Any) -> tuple[torch.Tensor, FieldSamples]:
    """Sample one field, or a list of fields of one camera (pooled: ``n`` draws shared evenly);
    returns the (first) field tensor and the samples."""
    generator = torch.Generator(device="cpu").manual_seed(int(seed))
    if isinstance(field, (list, tuple)):
        if not field:
            raise ValueError("need at least one field")
        tensors = [as_field_tensor(f) for f in field]
        if len({tuple(t.shape) for t in tensors}) != 1:
            raise ValueError("pooled fields must share one shape (frames of one camera at one size)")
        per_field = max(1, -(-n // len(tensors)))
        parts = []
        for tensor in tensors:
            try:
                parts.append(sample_field(tensor, per_field, generator, mask=mask, cell_to_pixel=cell_to_pixel))
            except CalibrationError:
                continue  # an unusable frame does not spoil the pool
        if not parts:
            raise CalibrationError("none of the pooled fields has usable rays")
        samples = FieldSamples(
            *(torch.cat([getattr(p, k) for p in parts]) for k in ("x", "y", "tx", "ty")),
            valid_fraction=sum(p.valid_fraction for p in parts) / len(parts),
        )
        # interleave so that any prefix (the scoring sample) mixes all frames
        order = torch.randperm(len(samples), generator=generator).to(samples.x.device)
        samples = FieldSamples(samples.x[order], samples.y[order], samples.tx[order], samples.ty[order],
                               samples.valid_fraction)
        return tensors[0], samples
    tensor = as_field_tensor(field)
    return tensor, sample_field(tensor, n, generator, mask=mask, cell_to_pixel=cell_to_pixel)


def _weighted_line_fit(u: torch.Tensor, t: torch.Tensor, w: torch.Tensor) -> tuple[float, float, float]:
    """Least squares ``t = a * u + c`` with 0/1 weights ``w``; returns ``(a, c, var_a / sigma^2)``."""
    sw = float(w.sum())
    if sw < 8:
        return math.nan, math.nan, math.nan
    um = float((w * u).sum()) / sw
    tm = float((w * t).sum()) / sw
    du = u - um
    wdu = w * du
    suu = float((wdu * du).sum())
    if not suu > 0:
        return math.nan, math.nan, math.nan
    a = float((wdu * (t - tm)).sum()) / suu
    return a, tm - a * um, 1.0 / suu


def _window_rms(residual: torch.Tensor, w: torch.Tensor) -> float:
    """Root mean square of the residuals inside the window (0/1 weights ``w``).

    Iterating ``window = 3 * rms`` converges to about 2.95 standard deviations for Gaussian
    noise, so the rms is a robust noise estimate without a median.
    """
    sw = float(w.sum())
    return math.sqrt(float((w * residual * residual).sum()) / sw) if sw > 0 else math.nan


_MAX_WINDOW_FACTOR = 10.0


def _initial_window(residual: torch.Tensor, threshold: float) -> float:
    """Three robust standard deviations of the residuals to a hypothesis, from their median
    absolute value within ``10 * threshold``; clamped to ``(0, 10 * threshold]``.

    The inlier threshold decides which hypothesis wins, but refining inside it would truncate a
    field noisier than the threshold and pin the fit to the hypothesis; the window follows the
    noise instead.
    """
    cap = _MAX_WINDOW_FACTOR * threshold
    near = residual.abs()
    near = near[near < cap]
    if near.numel() < 8:
        return threshold
    return min(cap, max(3.0 * 1.4826 * float(near.median()), 1e-9))


def _refine_axis(
    u: torch.Tensor, t: torch.Tensor, a: float, c: float, threshold: float, iterations: int
) -> tuple[float, float, float, float]:
    """Iterated inlier least squares of one axis; returns ``(a, c, sigma, rel_std_f)``."""
    window = _initial_window(a * u + c - t, threshold)
    sigma, var_a = math.nan, math.nan
    for _ in range(iterations):
        w = ((a * u + c - t).abs() < window).to(u.dtype)
        a_new, c_new, var_a = _weighted_line_fit(u, t, w)
        if math.isnan(a_new):
            break
        if not a_new > 0:
            raise CalibrationError("the inlier rays do not grow across the image: no positive focal length fits")
        a, c = a_new, c_new
        sigma = _window_rms(a * u + c - t, w)
        window = min(_MAX_WINDOW_FACTOR * threshold, max(3.0 * sigma, 1e-9))
    rel_std = math.sqrt(var_a) * sigma / a if math.isfinite(var_a) and math.isfinite(sigma) else math.nan
    return a, c, sigma, rel_std


def _two_point_hypotheses(
    u: torch.Tensor, t: torch.Tensor, n: int, generator: torch.Generator, min_spread: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Up to ``n`` line hypotheses ``(a, c)`` from random pairs with ``|u1 - u2| >= min_spread``
    and a positive slope (positive focal length)."""
    m = u.shape[0]
    pairs = torch.randint(m, (2, 3 * n), generator=generator).to(u.device)
    u1, u2, t1, t2 = u[pairs[0]], u[pairs[1]], t[pairs[0]], t[pairs[1]]
    du = u1 - u2
    a = (t1 - t2) / torch.where(du == 0, torch.ones_like(du), du)
    keep = (du.abs() >= min_spread) & (a > 0) & torch.isfinite(a)
    a = a[keep][:n]
    c = 0.5 * (t1[keep][:n] - a * u1[keep][:n] + t2[keep][:n] - a * u2[keep][:n])
    return a, c


def _inlier_counts(
    a: torch.Tensor, c: torch.Tensor, u: torch.Tensor, t: torch.Tensor, threshold: float
) -> torch.Tensor:
    """``(K,)`` number of samples with ``|a_k u + c_k - t| < threshold`` for each hypothesis."""
    a32, c32, u32, t32 = (v.to(torch.float32) for v in (a, c, u, t))
    residual = a32[:, None] * u32[None, :] + (c32[:, None] - t32[None, :])
    return (residual.abs() < threshold).sum(dim=1)


_MIN_FOV_DEG = 0.25


def _check_field_of_view(intr: Intrinsics) -> None:
    """Reject a near-constant field: rays that barely spread imply a field of view under a quarter of a degree."""
    if min(intr.fov_x, intr.fov_y) < _MIN_FOV_DEG:
        raise CalibrationError(
            f"the rays barely spread across the image (field of view {intr.fov_x:.2g} x {intr.fov_y:.2g} degrees): "
            "the field is (nearly) constant"
        )


def _check_inliers(ratio_x: float, ratio_y: float, min_inlier_ratio: float, what: str) -> None:
    if not (ratio_x >= min_inlier_ratio and ratio_y >= min_inlier_ratio):
        raise CalibrationError(
            f"no consistent {what} camera: best inlier ratios x={ratio_x:.3f}, y={ratio_y:.3f} are under "
            f"min_inlier_ratio={min_inlier_ratio} (the field is random or not a pinhole field)"
        )


def solve_4dof(
    field: Any,
    *,
    threshold: float = 0.02,
    seed: int = 0,
    hypotheses: int = 256,
    score_samples: int = 1024,
    refine_samples: int = 16384,
    refine_iterations: int = 4,
    min_inlier_ratio: float = 0.1,
    mask: Any | None = None,
    cell_to_pixel: Any | None = None,
    image_size: tuple[int, int] | None = None,
) -> SolverResult:
    """Recover ``fx, fy, cx, cy`` from an incidence field.

    Args:
        field: ``(H, W, 3)`` rays (numpy or torch, any positive scale per ray), or a list of
            such fields of one camera (frames of a video): their rays are pooled in one solve.
        threshold: inlier threshold on tangent residuals (the paper's 0.02).
        seed: seed of the local random generator.
        hypotheses: two-point hypotheses per axis.
        score_samples: pixels scoring the hypotheses.
        refine_samples: pixels for the least-squares refinement (more: more precise, slower).
        refine_iterations: iterations of the shrinking-window refinement.
        min_inlier_ratio: below this final inlier ratio on either axis the field is rejected.
        mask: optional ``(H, W)`` bool, True where the field may be used.
        cell_to_pixel: optional 3x3 diagonal affine from field cell ``(col, row)`` to image
            pixel, e.g. for a field predicted at reduced resolution; identity by default.
        image_size: ``(width, height)`` of the image the intrinsics are for; by default the
            field's size mapped through ``cell_to_pixel``.

    Returns:
        :class:`SolverResult` with ``camera_model == "full"``.

    Raises:
        CalibrationError: the field is empty, NaN, constant or has no consistent camera.

    >>> from wildcam import Intrinsics, incidence_field
    >>> cam = Intrinsics(500.0, 520.0, 300.0, 250.0, 640, 480)
    >>> K = solve_4dof(incidence_field(cam)).intrinsics
    >>> round(K.fx, 3), round(K.fy, 3), round(K.cx, 3), round(K.cy, 3)
    (500.0, 520.0, 300.0, 250.0)
    """
    tensor, samples = _draw(field, max(score_samples, refine_samples), seed, mask, cell_to_pixel)
    width, height = _image_size(tensor, cell_to_pixel, image_size)
    generator = torch.Generator(device="cpu").manual_seed(int(seed) + 1)
    scoring = samples.head(score_samples)

    axes = []
    total_hypotheses, total_score = 0, 0.0
    for u_all, t_all, u_s, t_s, extent in (
        (samples.x, samples.tx, scoring.x, scoring.tx, width),
        (samples.y, samples.ty, scoring.y, scoring.ty, height),
    ):
        a, c = _two_point_hypotheses(u_s, t_s, hypotheses, generator, min_spread=0.1 * extent)
        if a.numel() == 0:
            raise CalibrationError("the field does not vary across the image: no focal length can be fitted")
        counts = _inlier_counts(a, c, u_s, t_s, threshold)
        best = int(torch.argmax(counts))
        total_hypotheses += int(a.numel())
        total_score += float(counts[best])
        a_ref, c_ref, sigma, rel_std = _refine_axis(
            u_all, t_all, float(a[best]), float(c[best]), threshold, refine_iterations
        )
        ratio = float(((a_ref * u_all + c_ref - t_all).abs() < threshold).double().mean())
        axes.append((a_ref, c_ref, sigma, rel_std, ratio))

    (ax, cxo, sx, rx, ratio_x), (ay, cyo, sy, ry, ratio_y) = axes
    _check_inliers(ratio_x, ratio_y, min_inlier_ratio, "4-DoF")
    fx, fy = 1.0 / ax, 1.0 / ay
    intr = Intrinsics(fx, fy, -cxo * fx, -cyo * fy, width, height)
    _check_field_of_view(intr)
    return SolverResult(
        intrinsics=intr,
        camera_model="full",
        inlier_ratio_x=ratio_x,
        inlier_ratio_y=ratio_y,
        score=total_score,
        hypotheses=total_hypotheses,
        residual_std_x=sx,
        residual_std_y=sy,
        focal_rel_std=max(rx, ry),
        extra={"valid_fraction": samples.valid_fraction},
    )


def solve_1dof(
    field: Any,
    *,
    threshold: float = 0.02,
    seed: int = 0,
    fov_range: tuple[float, float] = (10.0, 160.0),
    focal_candidates: int = 256,
    score_samples: int = 1024,
    refine_samples: int = 16384,
    refine_iterations: int = 4,
    min_inlier_ratio: float = 0.1,
    principal_point: tuple[float, float] | None = None,
    mask: Any | None = None,
    cell_to_pixel: Any | None = None,
    image_size: tuple[int, int] | None = None,
) -> SolverResult:
    """Recover the focal length of a simple camera (``fx = fy = f``, principal point known,
    by default the image centre ``((w - 1) / 2, (h - 1) / 2)``).

    The paper enumerates focal lengths and scores both axes; here the candidates are spaced
    evenly in ``log f`` between the focal lengths of ``fov_range`` (degrees, across the long
    image side), then the best is refined by least squares through the principal point.
    The other arguments are those of :func:`solve_4dof`.

    >>> from wildcam import Intrinsics, incidence_field
    >>> cam = Intrinsics.from_fov(70.0, 640, 480)
    >>> round(solve_1dof(incidence_field(cam)).intrinsics.fov_x, 6)
    70.0
    """
    lo, hi = fov_range
    if not 0.0 < lo < hi < 180.0:
        raise ValueError(f"fov_range must satisfy 0 < lo < hi < 180 degrees, got {fov_range}")
    tensor, samples = _draw(field, max(score_samples, refine_samples), seed, mask, cell_to_pixel)
    width, height = _image_size(tensor, cell_to_pixel, image_size)
    cx, cy = principal_point if principal_point is not None else ((width - 1) / 2.0, (height - 1) / 2.0)

    ux, uy = samples.x - cx, samples.y - cy
    half_long = 0.5 * max(width, height)
    f_min = half_long / math.tan(math.radians(hi) / 2.0)
    f_max = half_long / math.tan(math.radians(lo) / 2.0)
    focals = torch.logspace(
        math.log10(f_min), math.log10(f_max), focal_candidates, dtype=torch.float64, device=ux.device
    )
    a = 1.0 / focals
    zero = torch.zeros_like(a)
    n = min(score_samples, len(samples))
    counts = _inlier_counts(a, zero, ux[:n], samples.tx[:n], threshold) + _inlier_counts(
        a, zero, uy[:n], samples.ty[:n], threshold
    )
    best = int(torch.argmax(counts))
    a_best = float(a[best])

    u = torch.cat([ux, uy])
    t = torch.cat([samples.tx, samples.ty])
    window, sigma, var_a = _initial_window(a_best * u - t, threshold), math.nan, math.nan
    for _ in range(refine_iterations):
        w = ((a_best * u - t).abs() < window).to(u.dtype)
        uu = float((w * u * u).sum())
        if float(w.sum()) < 8 or not uu > 0:
            break
        a_new = float((w * u * t).sum()) / uu
        if not (math.isfinite(a_new) and a_new > 0):
            raise CalibrationError("the inlier rays do not grow away from the centre: no positive focal length fits")
        a_best, var_a = a_new, 1.0 / uu
        sigma = _window_rms(a_best * u - t, w)
        window = min(_MAX_WINDOW_FACTOR * threshold, max(3.0 * sigma, 1e-9))

    ratio_x = float(((a_best * ux - samples.tx).abs() < threshold).double().mean())
    ratio_y = float(((a_best * uy - samples.ty).abs() < threshold).double().mean())
    _check_inliers(ratio_x, ratio_y, min_inlier_ratio, "simple (1-DoF)")
    if counts.max() == counts.min():
        raise CalibrationError("every focal candidate scores the same: the field does not determine the focal length")
    f = 1.0 / a_best
    if not f_min / 1.05 <= f <= f_max * 1.05:
        raise CalibrationError(
            f"the refined focal length {f:.4g} px is outside the searched range {f_min:.4g}-{f_max:.4g} px "
            f"(field of view {lo:g}-{hi:g} degrees)"
        )
    rx, ry = a_best * ux - samples.tx, a_best * uy - samples.ty
    sigma_x = _window_rms(rx, (rx.abs() < threshold).to(rx.dtype))
    sigma_y = _window_rms(ry, (ry.abs() < threshold).to(ry.dtype))
    rel_std = math.sqrt(var_a) * sigma / a_best if math.isfinite(var_a) and math.isfinite(sigma) else math.nan
    return SolverResult(
        intrinsics=Intrinsics(f, f, cx, cy, width, height),
        camera_model="simple",
        inlier_ratio_x=ratio_x,
        inlier_ratio_y=ratio_y,
        score=float(counts[best]),
        hypotheses=focal_candidates,
        residual_std_x=sigma_x,
        residual_std_y=sigma_y,
        focal_rel_std=rel_std,
        extra={"valid_fraction": samples.valid_fraction},
    )
