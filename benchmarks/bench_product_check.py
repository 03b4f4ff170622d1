"""Does ``bench_calibration.py`` measure the product? The same photos and edits, through ``Calibrator.calibrate``.

``bench_calibration.py`` re-runs the calibrator's steps offline from cached solves, so that it can
fit the fusion on a grid and score it leave-one-source-out. That replica can drift from the
product: until session 26 it scored ``camera="auto"`` with a fallback the product lacked. This
script takes the same photos (``--max-per-source`` evenly spaced per folder) and the same edits
(seeded per photo as there), calibrates them as a user would (``Calibrator().calibrate``, the
card's fusion settings: fitted on all folders, so in-sample), and prints per folder and on
average e_f / e_b of the genuine photos with ``--camera auto`` (the default), ``simple`` and
``full`` (EXIF used, as ``bench_calibration.py`` does) and of the edited photos with ``full`` and
``auto`` (no EXIF). They should equal ``bench_calibration.py --in-sample``'s ``fused``,
``f-simple``, ``f-full`` and edited ``f-full``, ``fused`` rows; a folder that differs means the
replica and the product differ. Only at ``--seed 0``: the card was fitted on that draw, and at
another seed ``--in-sample`` refits the settings on that seed's edits (seed 1 picks another
grid point), so the two scripts no longer use the same settings.
Run: ``python benchmarks/bench_product_check.py [--max-per-source 12] [--seed 0] [--edit-convention C]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.camera import RESIZE_CONVENTIONS
from wildcam.data.augment import random_resize_crop
from wildcam.data.datasets import load_shared_sources
from wildcam.io import LoadedImage, load_image
from wildcam.metrics import e_b, e_f

sys.path.insert(0, str(Path(__file__).resolve().parent))

from edit_draws import edit_seed  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--train-sources", nargs="*", default=["cubefaces"])
    parser.add_argument("--max-per-source", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--independent-edits", action="store_true",
                        help="each photo's edit drawn on its own, as bench_calibration.py --independent-edits")
    parser.add_argument("--edit-convention", choices=sorted(RESIZE_CONVENTIONS), default="half_pixel",
                        help="where the edits' resize samples the original, as bench_calibration.py --edit-convention")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    cal = Calibrator()
    sources: dict[str, list] = {}
    for name, records in load_shared_sources(args.root).items():  # as bench_calibration.py groups them
        folder = name.split("/")[0]
        if folder not in args.train_sources:
            sources.setdefault(folder, []).extend(records)
    columns = [("genuine", "auto"), ("genuine", "simple"), ("genuine", "full"), ("edited", "full"), ("edited", "auto")]
    print(f"{'':28s} | " + " | ".join(f"{kind + ' ' + camera:>13s}" for kind, camera in columns))
    print(f"{'source':24s} {'n':>3s} | " + " | ".join(f"{'e_f   e_b':>13s}" for _ in columns))
    rows = []
    for name, records in sorted(sources.items()):
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        errors: dict[tuple[str, str], list[tuple[float, float]]] = {c: [] for c in columns}
        for index in sorted(set(picks.tolist())):
            record = records[index]
            item = load_image(record.path)
            rng = np.random.default_rng(edit_seed(args.seed, name, index, args.independent_edits))
            pixels, truth_edit, _ = random_resize_crop(item.pixels, record.intr, rng, (1.0, 2.0),
                                                     convention=args.edit_convention)
            edited = LoadedImage(pixels=pixels, path=item.path)  # no EXIF, as bench_calibration.py's edits
            photos = {"genuine": (item, record.intr), "edited": (edited, truth_edit)}
            for kind, camera in columns:
                photo, truth = photos[kind]
                k = cal.calibrate(photo, camera, seed=args.seed).intrinsics
                errors[(kind, camera)].append((e_f(k, truth), e_b(k, truth)))
        means = [np.mean(errors[c], axis=0) for c in columns]
        rows.append(means)
        print(f"{name[:24]:24s} {len(errors[columns[0]]):3d} | "
              + " | ".join(f"{m[0]:6.3f} {m[1]:6.3f}" for m in means), flush=True)
    overall = np.mean(np.array(rows), axis=0)
    print(f"{'mean over sources':24s} {'':3s} | " + " | ".join(f"{m[0]:6.3f} {m[1]:6.3f}" for m in overall))
    print(f"the product (Calibrator().calibrate, card settings: in-sample); {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
