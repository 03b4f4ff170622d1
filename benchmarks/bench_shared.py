"""Shared-camera calibration: pooling the fields of many frames of one camera.

Run: ``python benchmarks/bench_shared.py [--weights W] [--frames 12] [--trials 5]``.

For each single-camera source (video frames or a photo series of one camera, at one size), draw
``--trials`` random sets of ``--frames`` frames; compare the e_f of the shared calibration
(:meth:`Calibrator.calibrate_shared`) with the mean e_f of the same frames calibrated one by one
with the same method: ``field`` (the pooled field solve against single-frame field solves) and
``fused`` (the default: pooled field + every frame's vanishing points + prior, against the
default single-frame calibration). Target (issue 4): shared <= 0.7 x single.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.metrics import e_f
from wildcam.solvers import CalibrationError

REPO = Path(__file__).resolve().parents[1]
#: sources whose frames share one camera and one size
SINGLE_CAMERA = ("hololens_video", "kitti_odometry_gray", "tum_fr3_long_office", "strecha_mvs", "eth3d_office")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--camera", default="simple", choices=("simple", "full"))
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(2)
    cal = Calibrator(args.weights)
    sources = load_shared_sources(args.root)
    rng = np.random.default_rng(args.seed)
    print(f"{'source':24} {'frames':>6} | {'field: single':>13} {'pooled':>7} {'ratio':>6} | "
          f"{'fused: single':>13} {'shared':>7} {'ratio':>6}  (camera={args.camera})")
    ratios: dict[str, list[float]] = {"field": [], "fused": []}
    for name in SINGLE_CAMERA:
        records = sources.get(name, [])
        sizes = {r.intr.size for r in records}
        if len(records) < 2 or len(sizes) != 1:
            continue
        singles: dict[str, list[float]] = {"field": [], "fused": []}
        pooled: dict[str, list[float]] = {"field": [], "fused": []}
        for _ in range(args.trials):
            picks = rng.choice(len(records), min(args.frames, len(records)), replace=False)
            frames = [load_image(records[i].path) for i in picks]
            truth = records[picks[0]].intr
            for method in ("field", "fused"):
                for frame, i in zip(frames, picks, strict=True):
                    try:
                        est = cal.calibrate(frame, args.camera, method=method).intrinsics
                    except CalibrationError:
                        est = Intrinsics.from_fov(60.0, *frame.size)
                    singles[method].append(e_f(est, records[i].intr))
                try:
                    est = cal.calibrate_shared(frames, args.camera, method=method).intrinsics
                except CalibrationError:
                    est = Intrinsics.from_fov(60.0, *frames[0].size)
                pooled[method].append(e_f(est, truth))
        row = []
        for method in ("field", "fused"):
            ratio = np.mean(pooled[method]) / max(np.mean(singles[method]), 1e-12)
            ratios[method].append(ratio)
            row.append(f"{np.mean(singles[method]):13.3f} {np.mean(pooled[method]):7.3f} {ratio:6.2f}")
        print(f"{name:24} {len(picks):6d} | " + " | ".join(row))
    print(f"mean ratio shared / single: field {np.mean(ratios['field']):.2f}, fused (default) "
          f"{np.mean(ratios['fused']):.2f}   (target <= 0.7)")


if __name__ == "__main__":
    main()
