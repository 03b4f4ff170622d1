"""Does wildcam's confidence tell when it is wrong? Held-out cameras, genuine photos.

Run: ``python benchmarks/bench_uncertainty.py [--weights W] [--max-per-source 12]``.

Every calibration reports ``focal_sigma`` (log-focal standard deviation of the fused focal: the
smaller, the more confident). Over photos of cameras not used in training, this prints the
Spearman rank correlation between ``focal_sigma`` and the actual ``|log(f_hat / f)|``, the same
for the field's inlier ratio (expected negative), and the mean e_f in thirds of confidence. It
then asks whether ``focal_sigma`` is a calibrated standard deviation: the share of photos whose
``|log(f_hat / f)|`` lies within one and two ``focal_sigma`` (a normal error would give 0.68
and 0.95), overall and per source, and the multiple of ``focal_sigma`` that holds 68 % and 95 %
of the errors of the *other* sources, with the share of each source's own errors inside it.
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
    sigma, ratio, error, inliers, source = [], [], [], [], []
    for name, records in sorted(load_shared_sources(args.root).items()):
        if name.split("/")[0] in args.train_sources:
            continue
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            result = cal.calibrate(load_image(record.path), "simple")
            sigma.append(result.focal_sigma)
            source.append(name.split("/")[0])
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
    print_coverage(ratio / sigma, np.asarray(source))


def print_coverage(z: np.ndarray, source: np.ndarray) -> None:
    """How many errors ``z = |log(f_hat / f)| / focal_sigma`` lie within 1 and 2 sigma, and the
    multiples of sigma that hold 68 % and 95 % of the other sources' errors (leave-one-source-out)."""
    print(f"\nerrors within 1 / 2 focal_sigma: {np.mean(z <= 1):.2f} / {np.mean(z <= 2):.2f} "
          "(a normal error: 0.68 / 0.95)")
    print(f"multiples of focal_sigma holding 68 % / 95 % of all errors: {np.quantile(z, 0.68):.2f} / "
          f"{np.quantile(z, 0.95):.2f}")
    print(f"{'source':22} {'n':>3} {'in 1 sd':>8} {'in 2 sd':>8} | {'k68 (others)':>12} {'in it':>6} | "
          f"{'k95 (others)':>12} {'in it':>6}")
    for name in sorted(set(source.tolist())):
        own, others = z[source == name], z[source != name]
        k68, k95 = np.quantile(others, 0.68), np.quantile(others, 0.95)
        print(f"{name[:22]:22} {len(own):3d} {np.mean(own <= 1):8.2f} {np.mean(own <= 2):8.2f} | {k68:12.2f} "
              f"{np.mean(own <= k68):6.2f} | {k95:12.2f} {np.mean(own <= k95):6.2f}")


if __name__ == "__main__":
    main()
