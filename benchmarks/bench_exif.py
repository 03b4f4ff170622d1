"""EXIF fusion (`wildcam calibrate --exif`): is a genuine photo's EXIF focal kept, an edited one's flagged?

On ``exif_consumer`` (its ground truth is the EXIF focal itself, so this measures the fusion's
decisions, not the EXIF's accuracy), per photo:

* genuine: the default calibration with ``use_exif=True``; ``agrees`` should be True (the EXIF
  focal is kept) and e_f near 0;
* edited (the paper's protocol: each axis resized by U(1, 2), cropped back; the EXIF is kept, so
  it now understates the focal by the zoom): ``agrees`` (of ``wildcam calibrate --json``'s
  ``exif`` entry: the EXIF focal kept and no resampling trace) should be False once the zoom is
  large (the paper's "broader impact" use: a mismatch flags an edit), and e_f should stay near
  the calibration without EXIF (or, with a trace, use the EXIF focal for the shrunk-back photo).
  ``--no-trace`` measures the focal check alone.

Prints the share kept / flagged, e_f with and without EXIF, split by the edit's zoom (geometric
mean of the two axis scales). Run: ``python benchmarks/bench_exif.py [--weights W]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.cli.calibrate import exif_agreement
from wildcam.data.augment import random_resize_crop
from wildcam.data.datasets import read_manifest
from wildcam.exif import focal_from_exif
from wildcam.io import LoadedImage, load_image
from wildcam.metrics import e_f

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--folder", default=str(REPO.parent / "shared" / "data" / "calibrated" / "exif_consumer"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-trace", dest="trace", action="store_false",
                        help="ignore the resampling trace (`wildcam calibrate --no-resampling`)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    rows = []
    for index, record in enumerate(read_manifest(Path(args.folder) / "manifest.json")):
        item = load_image(record.path)
        rng = np.random.default_rng([args.seed, index])
        pixels, truth_edit, _ = random_resize_crop(item.pixels, record.intr, rng, (1.0, 2.0))
        edited = LoadedImage(pixels=pixels, path=item.path, exif=item.exif)
        zoom = math.sqrt(truth_edit.fx * truth_edit.fy / (record.intr.fx * record.intr.fy))
        if focal_from_exif(item.exif, *item.size) is None:
            continue
        for kind, image, truth in (("genuine", item, record.intr), ("edited", edited, truth_edit)):
            with_exif, without = (
                cal.calibrate(image, use_exif=use, seed=args.seed, undo_resampling=args.trace) for use in (True, False)
            )
            agreement = exif_agreement(with_exif)
            rows.append({"kind": kind, "zoom": zoom if kind == "edited" else 1.0, "kept": agreement["agrees"],
                         "e_f": e_f(with_exif.intrinsics, truth), "e_f_no_exif": e_f(without.intrinsics, truth)})
    print(f"{len({r['zoom'] for r in rows if r['kind'] == 'edited'})} photos with an EXIF focal in {args.folder}")
    print(f"{'photos':28} {'n':>3} {'EXIF kept':>9} {'e_f --exif':>10} {'e_f without':>11}")
    groups = (
        ("genuine", lambda r: r["kind"] == "genuine"),
        ("edited, zoom < 1.2", lambda r: r["kind"] == "edited" and r["zoom"] < 1.2),
        ("edited, zoom >= 1.2", lambda r: r["kind"] == "edited" and r["zoom"] >= 1.2),
    )
    for name, keep in groups:
        sel = [r for r in rows if keep(r)]
        if sel:
            print(f"{name:28} {len(sel):3d} {np.mean([r['kept'] for r in sel]):9.2f} "
                  f"{np.mean([r['e_f'] for r in sel]):10.3f} {np.mean([r['e_f_no_exif'] for r in sel]):11.3f}")
    genuine = [r for r in rows if r["kind"] == "genuine"]
    big = [r for r in rows if r["kind"] == "edited" and r["zoom"] >= 1.2]
    if genuine and big:
        accuracy = (sum(r["kept"] for r in genuine) + sum(not r["kept"] for r in big)) / (len(genuine) + len(big))
        print(f"edit flag accuracy (genuine kept, zoom >= 1.2 flagged): {accuracy:.2f}")


if __name__ == "__main__":
    main()
