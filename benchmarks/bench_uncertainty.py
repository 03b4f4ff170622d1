"""Does wildcam's confidence tell when it is wrong? Held-out cameras, genuine photos.

Run: ``python benchmarks/bench_uncertainty.py [--weights W] [--max-per-source 12]``.

Every calibration reports ``focal_sigma`` (log-focal standard deviation of the fused focal: the
smaller, the more confident). Over photos of cameras not used in training, this prints the
Spearman rank correlation between ``focal_sigma`` and the actual ``|log(f_hat / f)|``, the same
for the field's inlier ratio (expected negative), and the mean e_f in thirds of confidence.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.metrics import e_f

REPO = Path(__file__).resolve().parents[1]


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    return float(np.corrcoef(ra, rb)[0, 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--train-sources", nargs="*", default=["cubefaces"])
    parser.add_argument("--max-per-source", type=int, default=12)
    args = parser.parse_args()
    torch.set_num_threads(2)
    cal = Calibrator(args.weights)
    sigma, ratio, error, inliers = [], [], [], []
    for name, records in sorted(load_shared_sources(args.root).items()):
        if name.split("/")[0] in args.train_sources:
            continue
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            result = cal.calibrate(load_image(record.path), "simple")
            sigma.append(result.focal_sigma)
            inliers.append(result.inlier_ratio if np.isfinite(result.inlier_ratio) else 0.0)
            ratio.append(abs(np.log(result.intrinsics.fx / record.intr.fx)))
            error.append(e_f(result.intrinsics, record.intr))
    sigma, ratio, error, inliers = map(np.asarray, (sigma, ratio, error, inliers))
    print(f"{len(error)} photos")
    print(f"Spearman(focal_sigma, |log f_hat/f|) = {spearman(sigma, ratio):+.3f}  (positive: informative)")
    print(f"Spearman(field inlier ratio, |log f_hat/f|) = {spearman(inliers, ratio):+.3f}   (expected negative)")
    order = np.argsort(sigma)
    for label, part in zip(("most confident third", "middle third", "least confident third"),
                           np.array_split(order, 3), strict=True):
        print(f"  {label:22} focal_sigma {np.median(sigma[part]):.3f}  mean e_f {error[part].mean():.3f}  "
              f"median e_f {np.median(error[part]):.3f}")


if __name__ == "__main__":
    main()
