"""Does the learned field read blur as a focal-length cue?

Run: ``python benchmarks/bench_blur.py [--weights W] [--per-source 4]``.

For a few photos of every held-out source, the photo is downscaled to the network's long side
(320), and a copy of it is blurred by an area-downscale by 2 and a bilinear upscale back (what an
upsampled photo looks like). Both get the field's 1-DoF focal (``--method field``). A network
that measures geometry gives the same focal for both; one that learned "soft image -> narrow field
of view" from its training views gives the blurred copy a longer focal. Prints, per source, the
median f_hat / f of each, and their ratio (1 = blur-blind).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.data.augment import soften
from wildcam.data.datasets import load_image, load_shared_sources
from wildcam.solvers import CalibrationError

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--per-source", type=int, default=4)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    print(f"weights: {args.weights or 'shipped'}")
    print(f"{'source':58} {'n':>2} {'sharp f/f':>9} {'blurred':>8} {'ratio':>6}")
    ratios = []
    for name, records in sorted(load_shared_sources(args.root).items()):
        if name == "cubefaces":
            continue
        picks = np.linspace(0, len(records) - 1, min(args.per_source, len(records))).round().astype(int)
        pairs = []
        for index in sorted(set(picks.tolist())):
            record = records[index]
            image = load_image(record.path)
            h, w = image.shape[:2]
            scale = cal.long_side / max(h, w)
            size = (round(w * scale), round(h * scale))
            small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            truth = record.intr.resized(*size).fx
            try:
                sharp = cal.calibrate(small, "simple", method="field").intrinsics.fx / truth
                blurred = cal.calibrate(soften(small, 2.0), "simple", method="field").intrinsics.fx / truth
            except CalibrationError:
                continue
            pairs.append((sharp, blurred))
        if not pairs:
            continue
        sharp, blurred = np.median(np.array(pairs), axis=0)
        ratios.append(blurred / sharp)
        print(f"{name[:58]:58} {len(pairs):2d} {sharp:9.3f} {blurred:8.3f} {blurred / sharp:6.2f}")
    print(f"\nmedian ratio blurred / sharp over sources: {np.median(ratios):.2f}; sources with ratio > 1.05: "
          f"{sum(r > 1.05 for r in ratios)} of {len(ratios)}")


if __name__ == "__main__":
    main()
