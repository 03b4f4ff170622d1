"""Result and error types shared by the solvers."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..camera import Intrinsics

__all__ = ["CalibrationError", "SolverResult"]


class CalibrationError(ValueError):
    """The input does not determine the intrinsics (too few valid rays, degenerate or random
    field, no consistent hypothesis). Raised instead of returning NaN intrinsics."""


@dataclass(frozen=True)
class SolverResult:
    """What a solver found.

    Attributes:
        intrinsics: the estimate, in the image's pixels (see the solvers' ``cell_to_pixel``).
        camera_model: ``"full"`` (4-DoF: fx, fy, cx, cy) or ``"simple"`` (1-DoF: fx = fy = f,
            principal point at the image centre).
        inlier_ratio_x, inlier_ratio_y: fraction of sampled rays whose tangent residual along
            that axis is under ``threshold`` for the final estimate.
        score: inlier count of the best hypothesis on the scoring sample (both axes summed for
            ``simple``; per-axis maxima summed for ``full``).
        hypotheses: number of hypotheses scored.
        residual_std_x, residual_std_y: robust standard deviation (rms inside the final window) of the inliers' tangent
            residuals, dimensionless.
        focal_rel_std: relative standard deviation of the focal length(s) implied by the
            least-squares fit (``std(f) / f``, assuming independent residuals: a lower bound).
        extra: solver-specific diagnostics.
    """

    intrinsics: Intrinsics
    camera_model: str
    inlier_ratio_x: float
    inlier_ratio_y: float
    score: float
    hypotheses: int
    residual_std_x: float
    residual_std_y: float
    focal_rel_std: float
    extra: dict = field(default_factory=dict)

    @property
    def inlier_ratio(self) -> float:
        """The smaller of the two per-axis inlier ratios."""
        return min(self.inlier_ratio_x, self.inlier_ratio_y)
