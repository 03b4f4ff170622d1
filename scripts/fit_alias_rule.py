"""Measure the rule that reads a resampling trace as an enlargement by more than 2.

An enlargement by ``s > 2`` leaves its periodic pattern at the frequency of ``s / (s - 1)``, so
:func:`wildcam.cues.resampling.detect_resampling` reads it as that (a reading in ``(1, 2)``). The
rule (``ALIAS_READINGS``, ``ALIAS_MAX_SCORE``) takes a reading as its alias when the photo is
band-limited at the alias's cut-off (:func:`~wildcam.cues.resampling_checks.band_limit_score`).

Each photo is brought to a long side of 640 (area averaging, which leaves no trace), then,
``--trials`` times, enlarged per axis by U(1.05, 2) (half the trials) or U(2.2, 6), with one of
five kernels (OpenCV linear, cubic, Lanczos-4; PIL bicubic, Lanczos), cut to at most 1200 x 1200
and saved as JPEG of quality 80, 90 or 95, or not at all. For every axis the trace finds, the
script records its reading (the rule switched off) and the score, then counts, per split, the
axes whose factor is right (within 3 %) with the raw reading and with the rule, and those the
rule breaks (right before, wrong after) or fixes.

The ``fit`` split is three folders no benchmark uses (``cubefaces``, ``chessboard_opencv``,
``tum_fr2_desk``); the rule's two numbers were chosen there. ``check`` is the seven benchmark
folders.

Run: ``python scripts/fit_alias_rule.py [--per-folder 40] [--readings 1.125,1.3] [--max-score -0.7]``
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pool
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from wildcam.cues import resampling, resampling_checks, resampling_signals
from wildcam.cues.lines import to_grey

REPO = Path(__file__).resolve().parents[1]
SPLITS = {
    "fit": ["cubefaces", "chessboard_opencv", "tum_fr2_desk"],
    "check": ["eth3d_office", "exif_consumer", "hololens_video", "kitti_odometry_gray", "slambook_mixed",
              "strecha_mvs", "tum_fr3_long_office"],
}
KERNELS = ("cv_linear", "cv_cubic", "cv_lanczos", "pil_bicubic", "pil_lanczos")
QUALITIES = (None, 95, 90, 80)


def enlarge(rgb: np.ndarray, sx: float, sy: float, kernel: str) -> np.ndarray:
    h, w = rgb.shape[:2]
    size = (round(w * sx), round(h * sy))
    if kernel.startswith("pil"):
        pil = {"pil_bicubic": Image.Resampling.BICUBIC, "pil_lanczos": Image.Resampling.LANCZOS}[kernel]
        return np.asarray(Image.fromarray(rgb).resize(size, pil))
    cv = {"cv_linear": cv2.INTER_LINEAR, "cv_cubic": cv2.INTER_CUBIC, "cv_lanczos": cv2.INTER_LANCZOS4}[kernel]
    return cv2.resize(rgb, size, interpolation=cv)


def measure(job: tuple[str, Path, int, int]) -> list[tuple[str, float, float, float]]:
    """``(split, truth, reading, score)`` of every axis the trace finds in ``trials`` edits."""
    split, path, seed, trials = job
    rng = np.random.default_rng(seed)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        return []
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    k = 640 / max(rgb.shape[:2])
    if k < 1:
        rgb = cv2.resize(rgb, (round(rgb.shape[1] * k), round(rgb.shape[0] * k)), interpolation=cv2.INTER_AREA)
    out = []
    for trial in range(trials):
        low, high = (2.2, 6.0) if trial % 2 else (1.05, 2.0)
        sx, sy = rng.uniform(low, high, 2)
        big = enlarge(rgb, sx, sy, KERNELS[rng.integers(len(KERNELS))])
        y0 = rng.integers(0, max(1, big.shape[0] - 1200))
        x0 = rng.integers(0, max(1, big.shape[1] - 1200))
        big = np.ascontiguousarray(big[y0 : y0 + 1200, x0 : x0 + 1200])
        quality = QUALITIES[rng.integers(len(QUALITIES))]
        if quality:
            big = cv2.imdecode(cv2.imencode(".jpg", big, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], cv2.IMREAD_COLOR)
        grey = to_grey(big)
        trace = resampling.detect_resampling(big, dealias=False)
        for axis, found, truth in ((1, trace.x, sx), (0, trace.y, sy)):
            if found.detected:
                score = resampling_checks.band_limit_score(resampling_signals.axis_lines(grey, axis), found.factor)
                out.append((split, float(truth), found.factor, score))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "calibrated")
    parser.add_argument("--per-folder", type=int, default=40)
    parser.add_argument("--trials", type=int, default=4, help="edits per photo (half of them over 2)")
    parser.add_argument("--readings", default=",".join(map(str, resampling_checks.ALIAS_READINGS)),
                        help="the rule's range of readings (default: the module's)")
    parser.add_argument("--max-score", type=float, default=resampling_checks.ALIAS_MAX_SCORE)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    low, high = (float(v) for v in args.readings.split(","))

    jobs, seed = [], 0
    for split, folders in SPLITS.items():
        for folder in folders:
            names = sorted(json.loads((args.root / folder / "manifest.json").read_text())["images"])
            for name in names[:: max(1, len(names) // args.per_folder)][: args.per_folder]:
                jobs.append((split, args.root / folder / name, seed, args.trials))
                seed += 1
    with Pool(args.workers) as pool:
        axes = [row for rows in pool.imap(measure, jobs) for row in rows]

    def right(factor: float, truth: float) -> bool:
        return abs(factor / truth - 1) < 0.03

    print(f"rule: readings {low}-{high} taken as their alias when the band-limit score < {args.max_score}")
    print("split   found axes | right: raw  rule | broken (truth <= 2)  fixed")
    for split in SPLITS:
        counts = dict(n=0, raw=0, rule=0, broken=0, broken_low=0, fixed=0)
        for s, truth, reading, score in axes:
            if s != split:
                continue
            aliased = low <= reading <= high and score < args.max_score  # NaN compares False
            final = reading / (reading - 1) if aliased else reading
            before, after = right(reading, truth), right(final, truth)
            counts["n"] += 1
            counts["raw"] += before
            counts["rule"] += after
            counts["broken"] += before and not after
            counts["broken_low"] += before and not after and truth <= 2
            counts["fixed"] += after and not before
        print(f"{split:6s} {counts['n']:11d} | {counts['raw']:10d} {counts['rule']:5d} | "
              f"{counts['broken']:6d} ({counts['broken_low']}) {counts['fixed']:14d}")


if __name__ == "__main__":
    main()
