"""Does ``bench_calibration.py`` measure the product? The same photos and edits, through ``Calibrator.calibrate``.

``bench_calibration.py`` re-runs the calibrator's steps offline from cached solves, so that it can
fit the fusion on a grid and score it leave-one-source-out. That replica can drift from the
product: until session 26 it scored ``camera="auto"`` with a fallback the product lacked. This
script takes the same photos (``--max-per-source`` evenly spaced per folder) and the same edits
(seeded per photo as there), calibrates them as a user would (``Calibrator().calibrate``, the
card's fusion settings: fitted on all folders, so in-sample), and prints per folder and on
average the default's genuine e_f / e_b (EXIF used, as ``bench_calibration.py`` does) and the
edited photos' ``--camera full`` e_f / e_b (no EXIF). Compare them with ``bench_calibration.py``'s
``fused`` and ``f-full`` rows: held out there, in-sample here, so these should be the same or a
little better; a folder much worse here means the replica and the product differ.
Run: ``python benchmarks/bench_product_check.py [--max-per-source 12] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.data.augment import random_resize_crop
from wildcam.data.datasets import load_shared_sources
from wildcam.io import LoadedImage, load_image
from wildcam.metrics import e_b, e_f

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--train-sources", nargs="*", default=["cubefaces"])
    parser.add_argument("--max-per-source", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    cal = Calibrator()
    sources: dict[str, list] = {}
    for name, records in load_shared_sources(args.root).items():  # as bench_calibration.py groups them
        folder = name.split("/")[0]
        if folder not in args.train_sources:
            sources.setdefault(folder, []).extend(records)
    print(f"{'source':24s} {'n':>3s} | {'genuine e_f  e_b':>17s} | {'edited full e_f  e_b':>21s}")
    rows = []
    for name, records in sorted(sources.items()):
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        genuine, edited = [], []
        for index in sorted(set(picks.tolist())):
            record = records[index]
            item = load_image(record.path)
            k = cal.calibrate(item, seed=args.seed).intrinsics
            genuine.append((e_f(k, record.intr), e_b(k, record.intr)))
            rng = np.random.default_rng([args.seed, index])
            pixels, truth, _ = random_resize_crop(item.pixels, record.intr, rng, (1.0, 2.0))
            k = cal.calibrate(LoadedImage(pixels=pixels, path=item.path), "full", seed=args.seed).intrinsics
            edited.append((e_f(k, truth), e_b(k, truth)))
        g, e = np.mean(genuine, axis=0), np.mean(edited, axis=0)
        rows.append((g, e))
        print(f"{name[:24]:24s} {len(genuine):3d} | {g[0]:8.3f} {g[1]:6.3f} | {e[0]:12.3f} {e[1]:6.3f}", flush=True)
    g = np.mean([r[0] for r in rows], axis=0)
    e = np.mean([r[1] for r in rows], axis=0)
    print(f"{'mean over sources':24s} {'':3s} | {g[0]:8.3f} {g[1]:6.3f} | {e[0]:12.3f} {e[1]:6.3f}")
    print(f"the product (Calibrator().calibrate, card settings: in-sample); {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
