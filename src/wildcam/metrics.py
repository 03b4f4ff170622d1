"""Calibration error metrics, exactly as the paper (Sec. 4, following Hu et al. 2023).

``e_fx = |fx' - fx| / fx``, ``e_fy = |fy' - fy| / fy``, ``e_bx = 2 |cx' - cx| / w``,
``e_by = 2 |cy' - cy| / h``; ``e_f = max(e_fx, e_fy)``, ``e_b = max(e_bx, e_by)``. The image
size is the ground truth's.
"""

from __future__ import annotations

from .camera import Intrinsics

__all__ = ["e_fx", "e_fy", "e_bx", "e_by", "e_f", "e_b", "focal_ratio", "all_errors"]


def e_fx(estimate: Intrinsics, truth: Intrinsics) -> float:
    return abs(estimate.fx - truth.fx) / truth.fx


def e_fy(estimate: Intrinsics, truth: Intrinsics) -> float:
    return abs(estimate.fy - truth.fy) / truth.fy


def e_bx(estimate: Intrinsics, truth: Intrinsics) -> float:
    return 2.0 * abs(estimate.cx - truth.cx) / truth.width


def e_by(estimate: Intrinsics, truth: Intrinsics) -> float:
    return 2.0 * abs(estimate.cy - truth.cy) / truth.height


def e_f(estimate: Intrinsics, truth: Intrinsics) -> float:
    """``max(e_fx, e_fy)``.

    >>> t = Intrinsics(100.0, 100.0, 50.0, 40.0, 100, 80)
    >>> e_f(Intrinsics(110.0, 95.0, 50.0, 40.0, 100, 80), t)
    0.1
    """
    return max(e_fx(estimate, truth), e_fy(estimate, truth))


def e_b(estimate: Intrinsics, truth: Intrinsics) -> float:
    """``max(e_bx, e_by)``."""
    return max(e_bx(estimate, truth), e_by(estimate, truth))


def focal_ratio(estimate: Intrinsics, truth: Intrinsics) -> float:
    """Signed focal ratio ``sqrt(fx' fy') / sqrt(fx fy)``: above 1 means the estimate is too narrow."""
    return ((estimate.fx * estimate.fy) / (truth.fx * truth.fy)) ** 0.5


def all_errors(estimate: Intrinsics, truth: Intrinsics) -> dict[str, float]:
    """All six metrics and the focal ratio in one dict."""
    return {
        "e_f": e_f(estimate, truth),
        "e_b": e_b(estimate, truth),
        "e_fx": e_fx(estimate, truth),
        "e_fy": e_fy(estimate, truth),
        "e_bx": e_bx(estimate, truth),
        "e_by": e_by(estimate, truth),
        "f_ratio": focal_ratio(estimate, truth),
    }
