"""Fusing focal-length evidence: learned field, vanishing points, EXIF and a field-of-view prior.

Each piece of evidence is a focal length with an uncertainty in log-focal units (``sigma`` of
``log f``; 0.05 is about 5 %) and a ``trust``: the probability that it is right at all. A
piece that is right says ``log f ~ N(log focal, sigma)``; one that is wrong says nothing
(a flat density over a 20x range of focal lengths). The fused focal is the most probable
``log f`` under the product of these mixtures (its posterior median):

* with every trust at 1 it is the inverse-variance weighted mean in log space;
* a trusted-but-not-certain cue that disagrees with the rest (a non-Manhattan street for
  vanishing points, an EXIF focal of a cropped photo) is not averaged in part, it is explained
  as wrong and reported as rejected; where it agrees it is followed closely.

The prior is always present and proper: ``log f`` is normal around the FoV-60° guess, with a
heavy tail (a wider normal of probability ``PRIOR_TAIL_PROBABILITY``) for zoomed-in and very
wide shots, so strong evidence far from 60° (a telephoto's EXIF focal) is believed rather than
outvoted. With nothing else the answer is the FoV-60° guess.
The sigmas and trusts of the learned field and of the vanishing points are fitted on held-out
cameras (``benchmarks/bench_calibration.py``) and recorded on the weights' card.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .cues.vp_trust import SIGMA_RIGHT, trust

__all__ = [
    "FocalEvidence",
    "FusedFocal",
    "FusionSettings",
    "fuse_focal",
    "dominant_mode",
    "prior_evidence",
    "field_evidence",
    "vanishing_point_evidence",
    "exif_evidence",
    "PRIOR_FOV_RANGE",
    "PRIOR_SIGMA",
    "PRIOR_TAIL_PROBABILITY",
    "PRIOR_TAIL_SIGMA",
    "EXIF_SIGMA",
    "EXIF_TRUST",
    "EXIF_TRUST_FULL_FRAME",
]

#: the field-of-view prior's centre (degrees across the long side) that a user may set
PRIOR_FOV_RANGE = (1.0, 170.0)
#: spread of log(f / f_60) over ordinary cameras (phones, compacts, webcams, driving cameras)
PRIOR_SIGMA = 0.35
#: the prior's heavy tail: with this probability a photo is not an ordinary wide-to-normal shot
#: (a zoom lens at its long end, a fisheye-like wide camera) and ``log f`` is spread with
#: ``PRIOR_TAIL_SIGMA`` around the same centre. A modelling choice: consumer zoom compacts take
#: many photos at 15-30 deg (``exif_consumer``: 8 of 14 EXIF focals lie 1 to 1.6 log units from
#: the 60-deg guess), where a Gaussian prior alone outvotes even a correct EXIF focal. A heavier
#: tail also lets distant vanishing points through: measured (``bench_calibration.py``,
#: leave-one-source-out) 0 / 0.05 / 0.15 gave fused genuine e_f 0.104 / 0.095 / 0.091,
#: exif_consumer 0.281 / 0.221 / 0.171, but eth3d_office 0.069 / 0.071 / 0.104.
PRIOR_TAIL_PROBABILITY = 0.05
PRIOR_TAIL_SIGMA = 1.0
#: EXIF focal lengths are nominal (+-5-10 %) ...
EXIF_SIGMA = 0.08
#: ... and belong to the photo as shot: a crop or resize makes them wrong. Most photos whose
#: EXIF survives are unedited, and the learned field is biased towards ~55 deg, so a lower trust
#: drops right EXIF focals of narrow shots: on exif_consumer (``benchmarks/bench_exif.py``)
#: 0.9 / 0.97 / 0.99 gave genuine e_f 0.283 / 0.228 / 0.216 with --exif (0.378 without).
EXIF_TRUST = 0.99
#: ... and more when the photo still has the camera's frame (:func:`wildcam.exif.exif_describes_frame`:
#: EXIF's recorded pixel dimensions have the photo's aspect): then only wrong metadata, or a crop
#: that kept the aspect and was shrunk, makes the EXIF focal wrong, and the content has to be
#: a thousand times likelier elsewhere to overrule it. With 0.99 a right EXIF focal of a narrow
#: shot (18 deg) lost to the prior, the field and weak vanishing points agreeing on ~55 deg.
EXIF_TRUST_FULL_FRAME = 0.999
#: no cue is ever certain except the prior
MAX_TRUST = 0.99
#: density of a wrong answer: flat over 3 units of log f (a 20x range of focal lengths)
OUTLIER_DENSITY = 1.0 / 3.0


@dataclass(frozen=True)
class FocalEvidence:
    """One estimate of the focal length (pixels): its log-space standard deviation when right,
    and ``trust``, the probability (0, 1] that it is right."""

    name: str
    focal: float
    sigma: float
    detail: dict[str, Any] = field(default_factory=dict)
    trust: float = 1.0
    #: when set, a wrong answer is not flat but ``N(log focal, tail_sigma)``: a heavy-tailed,
    #: proper density (the prior's), so the evidence constrains the answer even when wrong
    tail_sigma: float | None = None

    @property
    def proper(self) -> bool:
        """Whether the evidence alone is a proper density over ``log f`` (no flat part)."""
        return self.trust == 1.0 or self.tail_sigma is not None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.focal) and self.focal > 0):
            raise ValueError(f"{self.name}: focal must be positive and finite, got {self.focal}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"{self.name}: sigma must be positive and finite, got {self.sigma}")
        if not (0.0 < self.trust <= 1.0):
            raise ValueError(f"{self.name}: trust must be in (0, 1], got {self.trust}")
        if self.tail_sigma is not None and not (math.isfinite(self.tail_sigma) and self.tail_sigma > self.sigma):
            raise ValueError(f"{self.name}: tail_sigma must be finite and wider than sigma, got {self.tail_sigma}")


@dataclass(frozen=True)
class FusedFocal:
    """The fused focal length and how it was reached.

    Attributes:
        focal: fused focal in pixels.
        sigma: its log-space standard deviation (from the weights; a confidence, smaller is better).
        used / rejected: names of the evidence kept and dropped as outliers.
        evidence: everything considered, by name: focal, sigma, weight share, kept or not.
        log_evidence: ``log`` of the integral over ``log f`` of the product of the pieces'
            densities: how well the pieces agree, comparable between fusions of the same cues
            under two priors (a Bayes factor; see :func:`wildcam.staging.finish_photo`).
    """

    focal: float
    sigma: float
    used: tuple[str, ...]
    rejected: tuple[str, ...]
    evidence: dict[str, dict[str, Any]]
    log_evidence: float = math.nan


def _log_mixtures(
    x: np.ndarray, mu: np.ndarray, sigma: np.ndarray, trust: np.ndarray, tail: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(log density (n,), responsibilities (n, k))`` of ``n`` points ``x`` under ``k`` pieces;
    ``tail`` is each piece's ``tail_sigma`` (NaN: a wrong answer is flat)."""
    z = (x[:, None] - mu[None, :]) / sigma[None, :]
    right = trust * np.exp(-0.5 * z * z) / (sigma * math.sqrt(2.0 * math.pi))
    with np.errstate(invalid="ignore"):
        zt = (x[:, None] - mu[None, :]) / tail[None, :]
        tailed = np.exp(-0.5 * zt * zt) / (tail * math.sqrt(2.0 * math.pi))
    wrong = (1.0 - trust) * np.where(np.isnan(tail)[None, :], OUTLIER_DENSITY, tailed)
    total = right + wrong
    with np.errstate(divide="ignore"):
        log_density = np.log(np.maximum(total, 1e-300)).sum(axis=1)
    return log_density, right / np.maximum(total, 1e-300)


def dominant_mode(mass: np.ndarray, dip: float = 0.5) -> slice:
    """The grid cells of the posterior's mode of largest probability mass.

    ``mass`` ``(n,)`` is a normalised density on a uniform grid. The grid is cut at every local
    minimum lower than ``dip`` times the lower of the two peaks it separates; the piece holding
    the most mass is returned (the whole grid when the density is unimodal).

    >>> x = np.linspace(-5, 5, 1001)
    >>> m = 0.6 * np.exp(-0.5 * (x + 2) ** 2) + 0.4 * np.exp(-0.5 * (x - 2) ** 2)
    >>> s = dominant_mode(m / m.sum()); bool(x[s.start] < -2 < x[s.stop - 1] < 2)
    True
    """
    n = len(mass)
    interior = np.arange(1, n - 1)
    minima = interior[(mass[1:-1] < mass[:-2]) & (mass[1:-1] <= mass[2:])].tolist()
    bounds = [0, *minima, n]
    cuts = [0]
    for k, i in enumerate(minima, start=1):
        left_peak = float(mass[cuts[-1] : i].max())
        right_peak = float(mass[i : bounds[k + 1]].max())
        if mass[i] < dip * min(left_peak, right_peak):
            cuts.append(i)
    cuts.append(n)
    pieces = [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
    return max(pieces, key=lambda sl: float(mass[sl].sum()))


def fuse_focal(evidence: list[FocalEvidence], *, step: float = 1e-3, split_modes: bool = False) -> FusedFocal:
    """Posterior median of ``log f`` under the product of the evidence's mixtures (see the module).

    The posterior is evaluated on a grid of ``step`` (log units; finer when a piece is narrower
    than 8 steps) spanning every piece's ``focal`` +- 4 sigma. The median is the estimate that
    minimises the expected absolute log error, which e_f measures. Where the posterior has two
    modes (a cue that may be wrong) it goes with the one of larger probability mass, not the
    taller peak. ``sigma`` is the posterior's standard deviation (wide when the evidence
    disagrees); a piece is used when its probability of being right is at least 0.5 at the
    answer. With ``split_modes`` the median is taken inside :func:`dominant_mode` only, so a
    posterior with two well-separated modes is not answered between them (measured worse on
    ``bench_calibration.py``, off by default; see docs/model_history.md, session 12).

    >>> a = FocalEvidence("prior", 500.0, 0.35)
    >>> b = FocalEvidence("vp", 600.0, 0.04, trust=0.9)
    >>> round(fuse_focal([a, b]).focal)
    598
    >>> c = FocalEvidence("vp", 1500.0, 0.04, trust=0.3)
    >>> fuse_focal([a, c]).rejected, round(fuse_focal([a, c]).focal)
    (('vp',), 502)
    """
    if not evidence:
        raise ValueError("need at least one piece of evidence")
    names = [e.name for e in evidence]
    if len(set(names)) != len(names):
        raise ValueError(f"evidence names must be unique, got {names}")
    if not any(e.proper for e in evidence):
        raise ValueError(
            "one piece of evidence (the prior) must be proper (trust 1 or a tail), or the posterior has flat tails"
        )
    mu = np.array([math.log(e.focal) for e in evidence])
    sigma = np.array([e.sigma for e in evidence])
    trust = np.array([e.trust for e in evidence])
    tail = np.array([np.nan if e.tail_sigma is None else e.tail_sigma for e in evidence])
    reach = np.where(np.isnan(tail), sigma, tail)  # a tail is always wider than its piece
    lo, hi = float((mu - 4 * reach).min()), float((mu + 4 * reach).max())
    step = max(min(step, float(sigma.min()) / 8.0), (hi - lo) / 200_000)  # resolve the narrowest piece
    grid = np.linspace(lo, hi, max(int(math.ceil((hi - lo) / step)), 2) + 1)
    log_density, _ = _log_mixtures(grid, mu, sigma, trust, tail)
    mass = np.exp(log_density - log_density.max())
    log_evidence = float(log_density.max() + math.log(float(mass.sum()) * float(grid[1] - grid[0])))
    mass /= mass.sum()
    if split_modes:  # the median of the mode of largest mass, not a compromise between modes
        mode = dominant_mode(mass)
        inside = np.zeros_like(mass)
        inside[mode] = mass[mode]
        mass = inside / inside.sum()
    cumulative = np.cumsum(mass)
    k = int(np.searchsorted(cumulative, 0.5))
    # grid point k carries the mass of the cell [grid_k - step / 2, grid_k + step / 2]
    below = cumulative[k - 1] if k > 0 else 0.0
    width = grid[1] - grid[0]
    answer = grid[k] + width * ((0.5 - below) / max(mass[k], 1e-300) - 0.5)
    mean = float((mass * grid).sum())
    spread = math.sqrt(max(float((mass * (grid - mean) ** 2).sum()), 0.0))
    _, resp = _log_mixtures(np.array([answer]), mu, sigma, trust, tail)
    r = resp[0]
    precision = r / sigma**2
    share = precision / float(precision.sum()) if precision.sum() > 0 else np.zeros_like(precision)
    used = r >= 0.5
    table = {
        e.name: {"focal": e.focal, "sigma": e.sigma, "trust": e.trust, "used": bool(u), "weight": float(wt), **e.detail}
        | ({"tail_sigma": e.tail_sigma} if e.tail_sigma is not None else {})
        for e, u, wt in zip(evidence, used, share, strict=True)
    }
    return FusedFocal(
        math.exp(float(answer)),
        spread,
        tuple(e.name for e, u in zip(evidence, used, strict=True) if u),
        tuple(e.name for e, u in zip(evidence, used, strict=True) if not u),
        table,
        log_evidence,
    )


def prior_evidence(
    width: int,
    height: int,
    fov_deg: float = 60.0,
    sigma: float = PRIOR_SIGMA,
    tail_probability: float = PRIOR_TAIL_PROBABILITY,
) -> FocalEvidence:
    """The FoV guess: ``fov_deg`` across the long side, log-normal with ``sigma``, and with
    ``tail_probability`` of the wide ``PRIOR_TAIL_SIGMA`` instead (0: no tail)."""
    focal = 0.5 * max(width, height) / math.tan(math.radians(fov_deg) / 2)
    if tail_probability <= 0:
        return FocalEvidence("prior", focal, sigma, {"fov_deg": fov_deg})
    return FocalEvidence("prior", focal, sigma, {"fov_deg": fov_deg}, 1.0 - tail_probability, PRIOR_TAIL_SIGMA)


def field_evidence(focal: float, inlier_ratio: float, base_sigma: float, trust: float = 1.0) -> FocalEvidence:
    """The learned field's 1-DoF focal. ``base_sigma`` is the field's log-focal error measured on
    held-out cameras (recorded with the weights); a poor fit (low inlier ratio) widens it.
    ``trust`` is the probability that the field is right at all (fitted with the weights)."""
    widen = math.sqrt(0.8 / min(max(inlier_ratio, 0.1), 0.8))
    return FocalEvidence("field", focal, base_sigma * widen, {"inlier_ratio": inlier_ratio}, trust)


def vanishing_point_evidence(
    focal: float,
    confidence: float,
    sigma: float = SIGMA_RIGHT,
    odds_scale: float = 1.0,
    name: str = "vanishing_points",
) -> FocalEvidence:
    """Vanishing points: ``confidence`` (0, 1] is the estimator's score, turned into the
    probability of being right by :func:`wildcam.cues.vp_trust.trust` (its odds times
    ``odds_scale``); a right answer has log-space ``sigma``. ``name`` tells several such
    estimates apart (e.g. one per frame)."""
    if not confidence > 0:
        raise ValueError(f"{name}: confidence must be positive, got {confidence}")
    belief = min(MAX_TRUST, trust(confidence, odds_scale))
    return FocalEvidence(name, focal, sigma, {"confidence": confidence}, belief)


def exif_evidence(focal: float, method: str, full_frame: bool = False) -> FocalEvidence:
    """EXIF focal length converted to pixels (nominal, +-5-10 %); ``full_frame``: the photo still
    has the frame the camera recorded (trusted more, :data:`EXIF_TRUST_FULL_FRAME`)."""
    trust = EXIF_TRUST_FULL_FRAME if full_frame else EXIF_TRUST
    return FocalEvidence("exif", focal, EXIF_SIGMA, {"method": method, "full_frame": full_frame}, trust)


@dataclass(frozen=True)
class FusionSettings:
    """How much each cue is believed: fitted on held-out cameras and kept on the weights' card
    (``meta["fusion"]``). One place builds the evidence, for the calibrator and the benchmark.

    Attributes:
        field_sigma: log-focal sigma of the learned field's 1-DoF focal at a good fit.
        field_trust: probability that the field's focal is right at all (1: always believed;
            lower lets strong evidence far from it, e.g. a telephoto's EXIF, overrule it).
        vp_sigma, vp_odds_scale: ``sigma`` and ``odds_scale`` of :func:`vanishing_point_evidence`.
        vp_min_confidence: vanishing points under this confidence are not used at all.
        full_aspect_weight, full_centre_weight: a fused 4-DoF answer takes the field's
            ``log(fy / fx)`` and principal-point offset from the centre times these: the
            posterior mean when the field is a noisy measurement of them and the genuine camera
            (square pixels, centred) is the prior; 1 keeps the field's values.
        prior_fov: the centre of the field-of-view prior across the long side, degrees (60:
            ordinary cameras; not on the card: a user's knowledge of the camera class, e.g. a
            wide driving camera, ``wildcam calibrate --prior-fov``).
    """

    field_sigma: float = 0.3
    field_trust: float = 1.0
    vp_sigma: float = SIGMA_RIGHT
    vp_odds_scale: float = 1.0
    vp_min_confidence: float = 0.0
    full_aspect_weight: float = 1.0
    full_centre_weight: float = 1.0
    prior_fov: float = 60.0

    def __post_init__(self) -> None:
        low, high = PRIOR_FOV_RANGE
        if not low <= self.prior_fov <= high:
            raise ValueError(
                f"the prior's field of view must be within {low:g}-{high:g} degrees, got {self.prior_fov:g}"
            )

    @classmethod
    def from_card(cls, fusion: dict[str, Any]) -> FusionSettings:
        """Settings from a card's ``fusion`` dict; unknown keys (camera-choice settings) are ignored."""
        names = cls.__dataclass_fields__
        return cls(**{k: float(v) for k, v in fusion.items() if k in names})

    def prior(self, width: int, height: int) -> FocalEvidence:
        """The FoV prior (``prior_fov``, 60 by default) for a ``width`` x ``height`` photo
        (:func:`prior_evidence`)."""
        return prior_evidence(width, height, self.prior_fov)

    def field(self, focal: float, inlier_ratio: float) -> FocalEvidence:
        return field_evidence(focal, inlier_ratio, self.field_sigma, self.field_trust)

    def vanishing_points(self, focal: float, confidence: float, name: str = "vanishing_points") -> FocalEvidence | None:
        """The evidence of one vanishing-point answer, or None when its confidence is too low."""
        if not (confidence > 0 and confidence >= self.vp_min_confidence):
            return None
        return vanishing_point_evidence(focal, confidence, self.vp_sigma, self.vp_odds_scale, name)
