"""Fusing focal-length evidence: learned field, vanishing points, EXIF and a field-of-view prior.

Each piece of evidence is a focal length with an uncertainty in log-focal units (``sigma`` of
``log f``; 0.05 is about 5 %). The fused focal is the inverse-variance weighted mean in log
space, made robust by dropping, one at a time, the evidence that disagrees most with the others
(more than ``outlier_sigmas`` combined standard deviations) — so a confident but wrong cue (a
non-Manhattan street for vanishing points, an EXIF focal of a cropped photo) is rejected when
the rest agree, and reported as rejected.

The prior is always present and always weakest: with nothing else the answer is the FoV-60°
guess, and every other piece of evidence can only move it where it is confident. The sigmas
below were chosen from held-out measurements (see MODEL.md and ``benchmarks/bench_fusion.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "FocalEvidence",
    "FusedFocal",
    "fuse_focal",
    "prior_evidence",
    "field_evidence",
    "vanishing_point_evidence",
    "exif_evidence",
    "PRIOR_SIGMA",
    "EXIF_SIGMA",
]

#: spread of log(f / f_60) over ordinary cameras (phones, compacts, webcams, driving cameras)
PRIOR_SIGMA = 0.35
#: EXIF focal lengths are nominal (+-5-10 %)
EXIF_SIGMA = 0.08
#: vanishing points: sigma of a confident answer, and how it widens as confidence drops
VP_SIGMA_CONFIDENT = 0.04


@dataclass(frozen=True)
class FocalEvidence:
    """One estimate of the focal length (pixels) with its log-space standard deviation."""

    name: str
    focal: float
    sigma: float
    detail: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.focal) and self.focal > 0):
            raise ValueError(f"{self.name}: focal must be positive and finite, got {self.focal}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"{self.name}: sigma must be positive and finite, got {self.sigma}")


@dataclass(frozen=True)
class FusedFocal:
    """The fused focal length and how it was reached.

    Attributes:
        focal: fused focal in pixels.
        sigma: its log-space standard deviation (from the weights; a confidence, smaller is better).
        used / rejected: names of the evidence kept and dropped as outliers.
        evidence: everything considered, by name: focal, sigma, weight share, kept or not.
    """

    focal: float
    sigma: float
    used: tuple[str, ...]
    rejected: tuple[str, ...]
    evidence: dict[str, dict[str, Any]]


def _weighted_mean(items: list[FocalEvidence]) -> tuple[float, float]:
    weights = [1.0 / e.sigma**2 for e in items]
    total = sum(weights)
    mean = sum(w * math.log(e.focal) for w, e in zip(weights, items, strict=True)) / total
    return mean, 1.0 / math.sqrt(total)


def fuse_focal(evidence: list[FocalEvidence], *, outlier_sigmas: float = 3.0) -> FusedFocal:
    """Robust inverse-variance mean of ``log f``.

    An item is an outlier when its distance to the mean of the *others* exceeds
    ``outlier_sigmas * sqrt(sigma_item^2 + sigma_others^2)``; the worst one is dropped and the
    test repeated. The last remaining item is never dropped.

    >>> a = FocalEvidence("prior", 500.0, 0.35)
    >>> b = FocalEvidence("vp", 600.0, 0.04)
    >>> round(fuse_focal([a, b]).focal)
    599
    """
    if not evidence:
        raise ValueError("need at least one piece of evidence")
    names = [e.name for e in evidence]
    if len(set(names)) != len(names):
        raise ValueError(f"evidence names must be unique, got {names}")
    kept = list(evidence)
    rejected: list[FocalEvidence] = []
    while len(kept) > 1:
        worst, worst_score = None, outlier_sigmas
        for item in kept:
            others = [e for e in kept if e is not item]
            mean, sigma = _weighted_mean(others)
            score = abs(math.log(item.focal) - mean) / math.hypot(item.sigma, sigma)
            if score > worst_score:
                worst, worst_score = item, score
        if worst is None:
            break
        kept.remove(worst)
        rejected.append(worst)
    mean, sigma = _weighted_mean(kept)
    total = sum(1.0 / e.sigma**2 for e in kept)
    table = {
        e.name: {
            "focal": e.focal,
            "sigma": e.sigma,
            "used": e in kept,
            "weight": (1.0 / e.sigma**2) / total if e in kept else 0.0,
            **e.detail,
        }
        for e in evidence
    }
    return FusedFocal(math.exp(mean), sigma, tuple(e.name for e in kept), tuple(e.name for e in rejected), table)


def prior_evidence(width: int, height: int, fov_deg: float = 60.0, sigma: float = PRIOR_SIGMA) -> FocalEvidence:
    """The FoV guess: ``fov_deg`` across the long side."""
    focal = 0.5 * max(width, height) / math.tan(math.radians(fov_deg) / 2)
    return FocalEvidence("prior", focal, sigma, {"fov_deg": fov_deg})


def field_evidence(focal: float, inlier_ratio: float, base_sigma: float) -> FocalEvidence:
    """The learned field's 1-DoF focal. ``base_sigma`` is the field's log-focal error measured on
    held-out cameras (recorded with the weights); a poor fit (low inlier ratio) widens it."""
    widen = math.sqrt(0.8 / min(max(inlier_ratio, 0.1), 0.8))
    return FocalEvidence("field", focal, base_sigma * widen, {"inlier_ratio": inlier_ratio})


def vanishing_point_evidence(
    focal: float,
    confidence: float,
    sigma_confident: float = VP_SIGMA_CONFIDENT,
    power: float = 1.0,
    name: str = "vanishing_points",
) -> FocalEvidence:
    """Vanishing points: confidence is the estimator's probability of being within 5 %; the
    sigma grows as ``sigma_confident / confidence ** power`` (never below ``sigma_confident``).
    ``name`` tells several such estimates apart (e.g. one per frame)."""
    sigma = sigma_confident / max(confidence, 0.02) ** power
    return FocalEvidence(name, focal, sigma, {"confidence": confidence})


def exif_evidence(focal: float, method: str) -> FocalEvidence:
    """EXIF focal length converted to pixels (nominal, +-5-10 %)."""
    return FocalEvidence("exif", focal, EXIF_SIGMA, {"method": method})
