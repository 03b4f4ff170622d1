"""Fit the trust of vanishing-point answers: the probability that a focal is right.

The estimator's confidence (``wildcam.cues.vanishing``) is a product of hand-made terms. This
script measures how often an answer is actually right, as a function of those terms, on
images that no benchmark uses, and fits a logistic model ``P(|log(f_hat / f)| < tol)``:

* perspective views rendered from the training panoramas (exact K; genuine-like: centred
  principal point, square pixels, FoV 25-110 degrees, 640 px long side), ``--views`` of them;
* the real calibrated folders used for training (``cubefaces``, ``phone_fox``,
  ``chessboard_opencv``) and ``tum_fr2_desk``, undistorted first.

It prints the reliability table (predicted vs. measured rate of right answers per bin, the
benchmark's held-out cameras are never used), the spread (sigma of log f) of the right answers,
and writes the coefficients as JSON; ``src/wildcam/cues/vp_trust.py`` holds the fitted values.

Run: ``python scripts/fit_vp_trust.py [--views 600] [--out vp_trust.json] [--cache measured.pkl] [--mixture]``
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np

from wildcam.camera import Intrinsics
from wildcam.cues.vanishing import VanishingPointResult, estimate_from_vanishing_points
from wildcam.data.augment import resize_long_side, undistort
from wildcam.data.datasets import load_image, load_shared_sources
from wildcam.data.panorama import load_equirect, render_view
from wildcam.data.panorama_views import ViewConfig, panorama_paths, sample_view_params

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
REAL_SOURCES = ("cubefaces", "phone_fox", "chessboard_opencv", "tum_fr2_desk")


#: the estimator's diagnostics a model may read (see features_of)
FEATURES = (
    "log_confidence",
    "log_conditioning",
    "log_support",
    "agreement",
    "explained_share",
    "log_sigma",
    "log_support_segments",
    "inlier_fraction",
    "free_principal_point",
)


def _log(x: float, floor: float = 1e-3) -> float:
    return math.log(max(x, floor)) if math.isfinite(x) else math.log(1e3)


def features_of(result: VanishingPointResult) -> dict[str, float]:
    """Every candidate input of one answered estimate (``result.intrinsics`` not None)."""
    terms = result.confidence_terms
    centred = result.intrinsics_centred
    free = result.intrinsics is not None and centred is not None and (
        result.intrinsics.cx != centred.cx or result.intrinsics.cy != centred.cy
    )
    return {
        "log_confidence": _log(result.confidence),
        "log_conditioning": _log(terms.get("conditioning", 0.0)),
        "log_support": _log(terms.get("support", 0.0)),
        "agreement": float(terms.get("agreement", 0.0)),
        "explained_share": float(terms.get("explained_share", 0.0)),
        "log_sigma": _log(terms.get("sigma_total", math.inf), 1e-4),
        "log_support_segments": math.log1p(max(terms.get("support_segments", 0.0), 0.0)),
        "inlier_fraction": result.n_inliers / max(result.n_segments, 1),
        "free_principal_point": float(free),
    }


def measure_views(n_views: int, seed: int) -> list[dict]:
    """VP answers on genuine-like views rendered from panoramas at least 2048 px wide."""
    config = ViewConfig(long_side=640, min_long_side=480, fov_range=(25.0, 110.0), p_stretch=0.0, p_offcentre=0.0)
    paths = panorama_paths(SHARED / "panoramas")
    rng = np.random.default_rng(seed)
    rows: list[dict] = []
    per_pano = max(1, math.ceil(n_views / len(paths)))
    for k, path in enumerate(paths):
        pano = load_equirect(path, max_width=4096)
        if pano.width < 2048:
            continue
        for _ in range(per_pano):
            spec = sample_view_params(rng, pano.width, config)
            image = render_view(pano, spec.intr, spec.R)
            rows.append(_row(image, spec.intr, "views", seed + k))
        if len(rows) >= n_views:
            break
        print(f"\r  views {len(rows)}/{n_views}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return rows


def measure_real(max_per_source: int) -> list[dict]:
    rows: list[dict] = []
    sources = load_shared_sources(SHARED / "calibrated", include_distorted=True, splits={})
    for name in REAL_SOURCES:
        records = sources.get(name, [])
        picks = np.linspace(0, len(records) - 1, min(max_per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            image, intr = load_image(record.path), record.intr
            if record.dist is not None:
                image, intr = undistort(image, intr, record.dist)
            if max(intr.width, intr.height) > 1024:
                image, intr, _ = resize_long_side(image, intr, 1024)
            rows.append(_row(image, intr, name, index))
        print(f"  {name}: {len(picks)} images", file=sys.stderr)
    return rows


def _row(image: np.ndarray, truth: Intrinsics, source: str, seed: int) -> dict:
    result = estimate_from_vanishing_points(image, seed=seed)
    row = {"source": source, "answered": result.intrinsics is not None and result.confidence > 0}
    if row["answered"]:
        row["log_ratio"] = math.log(result.focal / math.sqrt(truth.fx * truth.fy))
        row["features"] = features_of(result)
        row["confidence"] = result.confidence
    return row


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1.0, iterations: int = 50) -> np.ndarray:
    """Weights ``(d + 1,)`` (bias last) of an L2-regularised logistic regression, by Newton steps."""
    design = np.hstack([x, np.ones((len(x), 1))])
    w = np.zeros(design.shape[1])
    penalty = np.full(design.shape[1], l2)
    penalty[-1] = 0.0
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-design @ w))
        gradient = design.T @ (p - y) + penalty * w
        hessian = design.T @ (design * (p * (1 - p))[:, None]) + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hessian, gradient)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return w


def _design(rows: list[dict], features: list[str] | tuple[str, ...]) -> np.ndarray:
    return np.array([[r["features"][k] for k in features] for r in rows])


def _fit(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """``(coefficients, bias)`` on raw features (fitted on standardised ones)."""
    mean, std = x.mean(axis=0), x.std(axis=0) + 1e-9
    w = fit_logistic((x - mean) / std, y)
    return w[:-1] / std, float(w[-1] - (w[:-1] * mean / std).sum())


def _log_loss(p: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(p, 1e-3, 1 - 1e-3)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def _loso_log_loss(rows: list[dict], y: np.ndarray, sources: np.ndarray, features: tuple[str, ...]) -> float:
    x = _design(rows, features)
    out = np.zeros(len(y))
    for name in set(sources.tolist()):
        test = sources == name
        coef, bias = _fit(x[~test], y[~test])
        out[test] = 1.0 / (1.0 + np.exp(-(x[test] @ coef + bias)))
    return _log_loss(out, y)


#: ``--mixture``: the broadest sigma of a right answer (log-focal units)
MIXTURE_SIGMA_MAX = 0.5


def mixture_nll(theta: np.ndarray, confidence: np.ndarray, log_ratio: np.ndarray) -> float:
    """Negative log-likelihood of the answers under ``--mixture``'s model: right with
    probability ``logistic(a log c + b)`` and then ``log_ratio ~ N(0, sigma(c))``,
    ``sigma(c) = min(exp(s0) c^-beta, MIXTURE_SIGMA_MAX)``; else flat over 3 log units.
    ``theta = (a, b, s0, beta)``."""
    a, b, s0, beta = theta
    log_c = np.log(np.maximum(confidence, 1e-3))
    right = 1.0 / (1.0 + np.exp(-(a * log_c + b)))
    sigma = np.minimum(np.exp(s0 - beta * log_c), MIXTURE_SIGMA_MAX)
    density = right * np.exp(-0.5 * (log_ratio / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)) + (1 - right) / 3.0
    return float(-np.log(density).sum())


def report_mixture(answered: list[dict]) -> None:
    """``--mixture``: fit the model of :func:`mixture_nll` by maximum likelihood (and with
    ``beta = 0``, one sigma for all), leave-one-source-out too, and print the right answers'
    share and sigma per confidence sextile (EM per bin)."""
    from scipy.optimize import minimize

    c = np.array([r["confidence"] for r in answered])
    e = np.array([r["log_ratio"] for r in answered])
    src = np.array([r["source"] for r in answered])
    models = {
        "sigma by confidence": (lambda t, m: mixture_nll(t, c[m], e[m]), np.array([1.0, 2.0, math.log(0.03), 0.5])),
        "one sigma": (lambda t, m: mixture_nll(np.append(t, 0.0), c[m], e[m]), np.array([1.0, 2.0, math.log(0.03)])),
    }
    print("\nmixture model (right: N(0, sigma(c)) with probability logistic(a log c + b); else flat):")
    for name, (nll, start) in models.items():
        fit = minimize(nll, start, args=(np.ones(len(e), bool),), method="Nelder-Mead", options={"maxiter": 4000})
        held = 0.0
        for source in np.unique(src):
            train = minimize(nll, fit.x, args=(src != source,), method="Nelder-Mead", options={"maxiter": 4000})
            held += nll(train.x, src == source)
        print(f"  {name:20} parameters {np.round(fit.x, 4).tolist()}  NLL {fit.fun:.1f}  "
              f"leave-one-source-out NLL {held:.1f}")
    edges = np.quantile(c, np.linspace(0, 1, 7))
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        x = e[(c >= lo) & (c <= hi)]
        share, sigma = 0.5, 0.1
        for _ in range(200):  # EM of a normal around 0 and the flat part
            a = share * np.exp(-0.5 * (x / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
            w = a / (a + (1 - share) / 3.0)
            share, sigma = float(w.mean()), float(np.sqrt((w * x**2).sum() / w.sum()))
        print(f"  confidence [{lo:.3f}, {hi:.3f}]  n {len(x):3d}  right share {share:.2f}  right sigma {sigma:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--views", type=int, default=600)
    parser.add_argument("--max-per-source", type=int, default=40)
    parser.add_argument("--tolerance", type=float, default=0.1, help="|log f error| counted as right")
    parser.add_argument(
        "--features", nargs="+", default=["log_confidence"], choices=FEATURES,
        help="model inputs (default: the confidence alone, which measured best leave-one-source-out)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache", help="pickle of the measured answers (read if present, else written)")
    parser.add_argument("--out", help="write the fitted model here (JSON)")
    parser.add_argument("--mixture", action="store_true",
                        help="also fit a mixture whose right answers' sigma depends on the confidence (measured in "
                             "session 11, not used by the fusion; needs scipy)")
    args = parser.parse_args()

    if args.cache and Path(args.cache).is_file():
        with open(args.cache, "rb") as fh:
            rows = pickle.load(fh)  # noqa: S301 - a file this script wrote
    else:
        rows = measure_real(args.max_per_source) + measure_views(args.views, args.seed)
        if args.cache:
            with open(args.cache, "wb") as fh:
                pickle.dump(rows, fh)

    answered = [r for r in rows if r["answered"]]
    print(f"{len(rows)} images, {len(answered)} answered")
    y = np.array([abs(r["log_ratio"]) < args.tolerance for r in answered], dtype=float)
    sources = np.array([r["source"] for r in answered])
    print("leave-one-source-out log loss (lower is better; a constant rate scores "
          f"{_log_loss(np.full(len(y), y.mean()), y):.3f}):")
    for features in dict.fromkeys([tuple(args.features), ("log_confidence",), FEATURES]):
        loss = _loso_log_loss(answered, y, sources, features)
        print(f"  {len(features)} feature(s) {', '.join(features)[:60]:60} {loss:.3f}")
    x = _design(answered, args.features)
    coef, bias = _fit(x, y)
    predicted = 1.0 / (1.0 + np.exp(-(x @ coef + bias)))
    old = np.array([r["confidence"] for r in answered])
    right = np.array([r["log_ratio"] for r in answered])[y > 0]
    sigma = float(1.4826 * np.median(np.abs(right - np.median(right))))
    print(f"right (|log err| < {args.tolerance}): {y.mean():.2f} of answers; their sigma of log f {sigma:.3f}")
    for name, score in (("fitted trust (in-sample)", predicted), ("the confidence", old)):
        print(f"\nreliability of {name}: bin, n, mean predicted, measured right rate")
        edges = np.quantile(score, np.linspace(0, 1, 6))
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (score >= lo) & (score <= hi)
            print(f"  [{lo:.2f}, {hi:.2f}]  {sel.sum():4d}  {score[sel].mean():.2f}  {y[sel].mean():.2f}")
    by_source: dict[str, list[int]] = {}
    for i, r in enumerate(answered):
        by_source.setdefault(r["source"], []).append(i)
    print("\nper source: n answered, right rate, mean fitted trust")
    for name, idx in by_source.items():
        print(f"  {name:20} {len(idx):4d}  {y[idx].mean():.2f}  {predicted[idx].mean():.2f}")
    model = {
        "features": list(args.features),
        "coefficients": [float(c) for c in coef],
        "bias": bias,
        "tolerance": args.tolerance,
        "sigma_right": sigma,
        "fitted_on": {name: len(idx) for name, idx in by_source.items()},
    }
    if args.mixture:
        report_mixture(answered)
    print("\n" + json.dumps(model))
    if args.out:
        Path(args.out).write_text(json.dumps(model, indent=1) + "\n")


if __name__ == "__main__":
    main()
