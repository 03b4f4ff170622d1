"""Training-free geometric cues on the camera: line segments and vanishing points."""

from .lines import detect_line_segments
from .vanishing import (
    VanishingPointOptions,
    VanishingPointResult,
    estimate_from_segments,
    estimate_from_vanishing_points,
    focal_from_orthogonal_vps,
    orthocentre_and_focal,
)

__all__ = [
    "detect_line_segments",
    "VanishingPointOptions",
    "VanishingPointResult",
    "estimate_from_segments",
    "estimate_from_vanishing_points",
    "focal_from_orthogonal_vps",
    "orthocentre_and_focal",
]
