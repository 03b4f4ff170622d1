"""The training loss of the incidence-field network (:func:`field_loss`), per valid output cell,
padded cells masked out:

* ``tangent``: L1 between predicted and true ray tangents ``(v1 / v3, v2 / v3)`` — the
  quantity the solvers threshold;
* ``focal``: per image and axis, the least-squares slope of the predicted tangents over the
  pixel coordinate against the true slope ``1 / f``, as a relative error — directly ``e_f``;
* ``centre``: the principal point implied by the same fits, in e_b units;
* ``cosine``: the paper's ``1 - cos`` between unit rays (small weight).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

if TYPE_CHECKING:
    from .training_config import TrainConfig

__all__ = ["field_lines", "field_loss"]


def _axis_fit(coord: torch.Tensor, t: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted least squares ``t = a coord + c`` per image over masked cells; ``(B,)`` each."""
    n = mask.sum(dim=(1, 2, 3)).clamp_min(1.0)
    cm = (mask * coord).sum(dim=(1, 2, 3)) / n
    tm = (mask * t).sum(dim=(1, 2, 3)) / n
    dc = coord - cm[:, None, None, None]
    a = (mask * dc * (t - tm[:, None, None, None])).sum(dim=(1, 2, 3)) / (mask * dc * dc).sum(dim=(1, 2, 3)).clamp_min(
        1e-9
    )
    return a, tm - a * cm


def field_lines(
    tangents: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-image least-squares lines ``tx = ax * col + bx`` and ``ty = ay * row + by`` of
    ``(B, 2, h, w)`` tangents over the masked cells (``col, row`` in cells); ``(B,)`` each."""
    B, _, h, w = tangents.shape
    xs = torch.arange(w, dtype=tangents.dtype, device=tangents.device).view(1, 1, 1, w).expand(B, 1, h, w)
    ys = torch.arange(h, dtype=tangents.dtype, device=tangents.device).view(1, 1, h, 1).expand(B, 1, h, w)
    ax, bx = _axis_fit(xs, tangents[:, :1], mask)
    ay, by = _axis_fit(ys, tangents[:, 1:], mask)
    return ax, bx, ay, by


def field_loss(
    pred: torch.Tensor, true: torch.Tensor, mask: torch.Tensor, grid_k: torch.Tensor, cfg: TrainConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts; ``pred``/``true`` are ``(B, 2, h, w)`` tangents."""
    n = mask.sum().clamp_min(1.0)
    tangent = ((pred - true).abs() * mask).sum() / (2 * n)
    ones = torch.ones_like(pred[:, :1])
    pred_rays = F.normalize(torch.cat([pred, ones], 1), dim=1)
    true_rays = F.normalize(torch.cat([true, ones], 1), dim=1)
    cosine = ((1.0 - (pred_rays * true_rays).sum(1, keepdim=True)) * mask).sum() / n
    fx, fy, cx, cy = (grid_k[:, k].to(pred.dtype) for k in range(4))
    ax, bx, ay, by = field_lines(pred, mask)
    focal = ((ax * fx - 1).abs() + (ay * fy - 1).abs()).mean() / 2
    # principal point: the fitted tangent at the true centre should be 0; times the true focal
    # that is the centre's shift in cells (to first order), here in e_b units (2 dc / size).
    wv = mask[:, 0].amax(dim=1).sum(dim=-1).clamp_min(1.0)  # valid width in cells
    hv = mask[:, 0].amax(dim=2).sum(dim=-1).clamp_min(1.0)
    shift_x = (ax * cx + bx) * fx * 2 / wv
    shift_y = (ay * cy + by) * fy * 2 / hv
    zero = torch.zeros_like(shift_x)
    centre = (
        F.smooth_l1_loss(shift_x, zero, beta=0.05, reduction="none")
        + F.smooth_l1_loss(shift_y, zero, beta=0.05, reduction="none")
    ).mean() / 2
    total = cfg.w_tangent * tangent + cfg.w_focal * focal + cfg.w_centre * centre + cfg.w_cosine * cosine
    parts = {
        k: float(v.detach())
        for k, v in (("tangent", tangent), ("focal", focal), ("centre", centre), ("cosine", cosine))
    }
    return total, parts
