"""How far to trust a vanishing-point focal: the probability that it is right.

The estimator's confidence (:mod:`wildcam.cues.vanishing`) ranks answers well but is not a
probability: measured, answers of confidence 0.2-0.4 are right (``|log(f_hat / f)| < 0.1``)
two times in three. :func:`trust` recalibrates it (Platt scaling on ``log confidence``),
``P(right) = 1 / (1 + exp(-(a log c + b)))``, with ``a, b`` fitted by
``scripts/fit_vp_trust.py`` on images no benchmark uses: 247 answered views rendered from the
training panoramas and 122 photos of the training folders (cubefaces, phone_fox,
chessboard_opencv) and tum_fr2_desk. Leave-one-source-out, the confidence alone predicted
rightness better (log loss 0.50) than a model of all nine of the estimator's diagnostics (0.66),
so it is the only input.
"""

from __future__ import annotations

import math

__all__ = ["TRUST_SLOPE", "TRUST_BIAS", "SIGMA_RIGHT", "TOLERANCE", "trust", "confidence_for_trust"]

#: ``a`` and ``b`` of the Platt scaling (``scripts/fit_vp_trust.py``, 369 answers)
TRUST_SLOPE = 1.0538
TRUST_BIAS = 2.1684
#: what "right" means: ``|log(f_hat / f)|`` under this
TOLERANCE = 0.1
#: robust standard deviation of ``log(f_hat / f)`` over the right answers
SIGMA_RIGHT = 0.038


def trust(confidence: float, odds_scale: float = 1.0) -> float:
    """Probability in ``(0, 1)`` that an answer of this confidence is right; ``odds_scale``
    multiplies its odds (1: as fitted). A declined answer (confidence 0) gets 0.

    >>> round(trust(0.3), 2), trust(0.0)
    (0.71, 0.0)
    """
    if not confidence > 0:
        return 0.0
    logit = TRUST_SLOPE * math.log(confidence) + TRUST_BIAS + math.log(odds_scale)
    return 1.0 / (1.0 + math.exp(-max(min(logit, 50.0), -50.0)))


def confidence_for_trust(probability: float) -> float:
    """The confidence whose :func:`trust` (as fitted) is ``probability`` in (0, 1).

    >>> round(trust(confidence_for_trust(0.5)), 6)
    0.5
    """
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    return math.exp((math.log(probability / (1.0 - probability)) - TRUST_BIAS) / TRUST_SLOPE)
