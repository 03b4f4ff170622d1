"""The answer for one photo: :class:`Calibration` (K, the camera model, the field, the solves and
the evidence behind them), as :class:`~wildcam.calibrator.Calibrator` returns it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import Intrinsics
from .cues.chromatic import ChromaticCentre
from .cues.crop_position import CropLines
from .solvers import SolverResult

__all__ = ["Calibration"]



@dataclass(frozen=True)
class Calibration:
    """The answer for one image.

    Attributes:
        intrinsics: K for the image as given (as displayed, for files: EXIF orientation applied).
        camera_model: ``"simple"`` (fx = fy, centred principal point) or ``"full"`` (4-DoF).
        requested: the ``camera`` argument (``"auto"``, ``"simple"`` or ``"full"``).
        inlier_ratio: the chosen solve's smaller per-axis inlier ratio (threshold 0.02).
        field: ``(h, w, 3)`` float32 predicted unit rays on the network's output grid.
        cell_to_pixel: 3x3 map from grid cell ``(col, row)`` to image pixel.
        full: the 4-DoF solve (None if it failed or the field was not used).
        simple: the 1-DoF solve (None if it failed or was not asked for).
        method: ``"fused"``, ``"field"`` or ``"vp"``.
        evidence: each focal estimate considered (focal, sigma, trust, weight, used), by name.
        focal_sigma: log-space standard deviation of the focal length (a confidence: 0.05 is
            about +-5 %); NaN when unknown.
        crop_lines: for a photo enlarged on both axes (undone by its resampling trace), the
            line segments and Manhattan frame its crop's principal point was placed by, for
            placing it again at another focal (``restore`` Case 1, :mod:`wildcam.apps.restore`);
            else None.
        log_evidence: the fusion's :attr:`~wildcam.fusion.FusedFocal.log_evidence` (NaN when the
            field answered alone).
        chromatic: the principal point the photo's lateral chromatic aberration shows
            (:func:`~wildcam.cues.chromatic.chromatic_centre`) where it entered the answer: with
            ``crop_lines`` a further measurement of the crop's place (None when it shows none),
            or merged into an unplaced 4-DoF principal point (:func:`~wildcam.crop_placement.with_chromatic_centre`);
            else None.
    """

    intrinsics: Intrinsics
    camera_model: str
    requested: str
    inlier_ratio: float
    field: np.ndarray | None
    cell_to_pixel: np.ndarray | None
    full: SolverResult | None
    simple: SolverResult | None
    method: str = "field"
    evidence: dict[str, dict[str, Any]] | None = None
    focal_sigma: float = math.nan
    crop_lines: CropLines | None = None
    log_evidence: float = math.nan
    chromatic: ChromaticCentre | None = None

    @property
    def field_principal_point(self) -> tuple[float, float] | None:
        """``(cx, cy)`` of the field's own 4-DoF solve (pixels of the image as given), the
        learned field's measurement of the principal point; None without that solve."""
        return None if self.full is None else (self.full.intrinsics.cx, self.full.intrinsics.cy)

    def to_dict(self) -> dict[str, Any]:
        """Flat JSON-ready summary (no field); ``K`` is the 3x3 matrix of ``fx, fy, cx, cy``, rows."""
        k = self.intrinsics
        return {
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "K": k.K.tolist(),
            "camera": self.camera_model,
            "method": self.method,
            "inlier_ratio": self.inlier_ratio,
            "focal_sigma": self.focal_sigma,
            "fov_x": k.fov_x,
            "fov_y": k.fov_y,
            "evidence": self.evidence or {},
        }
