"""Genuine photos shrunk by a simple ratio, calibrated: the resampling trace's exactness check against
the trace without it, in one run.

A shrink by ``p / q`` (lowest terms) repeats its kernel's phases every ``p`` pixels, the pattern
an enlargement leaves, so the trace can read a shrunk genuine photo as a crop of an enlargement
and calibrate it as one. Since session 18 a reading counts only where some columns are exact
linear mixes of their neighbours (:func:`wildcam.cues.resampling_checks.column_exactness`), which an
enlargement makes and a shrink does not. Photos over 1600 px are commonly brought to 1600 (as the
data in ``shared/data`` were): 1920 -> 1600 is 5/6, 2048 -> 1600 is 25/32.

For ``--per-source`` evenly spaced photos of each benchmark folder (cameras not used for training;
``exif_consumer`` left out, as in ``bench_upscaled.py``: without EXIF its narrow shots measure the
network, not the shrink), at their stored size, shrunk by each ratio with OpenCV's area and PIL's
bicubic kernels, each is calibrated (EXIF ignored) with the trace as shipped and with the trace of
``detect_resampling(..., exact=False)``. Prints per ratio and kernel the mean over folders of e_f,
and the share of photos with a detected trace.

Run: ``python benchmarks/bench_shrunk.py [--per-source 6] [--ratios 0.9,0.8333,0.75]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from PIL import Image

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.cues.resampling import detect_resampling
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.metrics import e_f

REPO = Path(__file__).resolve().parents[1]
NOT_BENCHMARKED = ("cubefaces", "phone_fox", "chessboard_opencv", "exif_consumer", "tum_fr2_desk")
#: shrinks by kernel: ``(image, width, height) -> shrunk image``
KERNELS = {
    "OpenCV area": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA),
    "PIL bicubic": lambda im, w, h: np.asarray(Image.fromarray(im).resize((w, h), Image.Resampling.BICUBIC)),
}


def shrunk(pixels: np.ndarray, truth: Intrinsics, ratio: float, kernel: str) -> tuple[np.ndarray, Intrinsics]:
    """``pixels`` (``(H, W, 3)`` uint8) shrunk by ``ratio`` with ``kernel``, and its intrinsics."""
    h, w = pixels.shape[:2]
    size = max(16, round(w * ratio)), max(16, round(h * ratio))
    return KERNELS[kernel](pixels, *size), truth.resized(*size)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--per-source", type=int, default=6)
    parser.add_argument("--ratios", default="0.9,0.8333333,0.78125,0.75,0.6")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    cal = Calibrator(args.weights)
    photos: list[tuple[str, np.ndarray, Intrinsics]] = []
    for source, records in sorted(load_shared_sources(args.root).items()):
        folder = source.split("/")[0]
        if folder in NOT_BENCHMARKED:
            continue
        picks = np.linspace(0, len(records) - 1, min(args.per_source, len(records))).round().astype(int)
        photos += [(folder, load_image(records[i].path).pixels, records[i].intr) for i in sorted(set(picks.tolist()))]
    cases = [(1.0, "OpenCV area")] + [(float(r), k) for r in args.ratios.split(",") for k in KERNELS]
    print(f"{len(photos)} genuine photos at their stored size, shrunk, calibrated with EXIF ignored; "
          "mean over folders of e_f (share of photos with a trace)")
    print(f"{'ratio':>6}  {'kernel':12} | {'with the check':>16} | {'without it':>16} | ratio")
    for ratio, kernel in cases:
        errors: dict[bool, dict[str, list[float]]] = {True: {}, False: {}}
        traced: dict[bool, list[bool]] = {True: [], False: []}
        for folder, pixels, truth in photos:
            image, k = (pixels, truth) if ratio == 1.0 else shrunk(pixels, truth, ratio, kernel)
            for exact in (True, False):
                trace = detect_resampling(image, exact=exact)
                result = cal.calibrate(image, use_exif=False, trace=trace)
                errors[exact].setdefault(folder, []).append(e_f(result.intrinsics, k))
                traced[exact].append(trace.detected)
        means = {e: float(np.mean([np.mean(v) for v in errors[e].values()])) for e in (True, False)}
        cells = [f"{means[e]:.3f} ({np.mean(traced[e]):.2f})" for e in (True, False)]
        label = "(as stored)" if ratio == 1.0 else kernel
        print(f"{ratio:6.3f}  {label:12} | {cells[0]:>16} | {cells[1]:>16} | {means[True] / means[False]:.2f}",
              flush=True)
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
