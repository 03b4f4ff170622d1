"""Crop & resize detection and restoration benchmark: the paper's Table 5 protocol.

Per source folder of ``shared/data/calibrated`` (distorted images skipped; ``cubefaces`` left
out: it is a training source; sub-sources such as ``exif_consumer/<camera>`` are pooled into
their folder) up to ``--max-per-source`` images are drawn with a seeded rng, and half of them,
chosen by the same rng, are edited with the paper's protocol
(:func:`wildcam.data.augment.random_resize_crop`: per-axis resize by ``U(1, 2)``, crop back to
the original size at a random offset); the other half stay genuine. Images are first brought
to a long side of at most ``--long-side`` pixels (aspect kept, K exact): that is the "original".

Each image is calibrated (the learned field, 4-DoF camera; as ``wildcam restore`` does, a photo
whose resampling trace shows an enlargement gets the fused calibration of its shrunk-back copy,
and the trace enters both cases: ``--no-trace`` leaves it out), then

* **Case 1** (the true original K given): mIoU of the restored box (the edited image's corners
  through ``delta_K^-1``) against the true crop box, over the edited images; an enlarged
  photo's crop is placed by its vanishing points at the known focal and the field's principal
  point, as ``wildcam restore`` does (``--no-locate``: centred in the enlarged frame;
  ``--no-field-centre``: without the field's principal point; ``--no-chromatic``: without the
  photo's lateral chromatic aberration, :mod:`wildcam.cues.chromatic`);
* **Case 2** (K unknown): accuracy of "edited" vs "genuine" over all images;
* column ``acc1``: Case 1's accuracy of "edited" vs "genuine" over all images, at
  ``--case1-tolerances``. Case 1's estimate of a photo without an enlargement's trace is the
  fused simple camera, as ``wildcam restore`` calibrates it (``--case1-estimate``).

Next to it: the baseline that always answers "genuine, full frame" (mIoU of the whole frame
against the true box; accuracy = the genuine share), Case 1 with our scale but the true
principal point (column ``true pp``: what a perfect placement of the crop would give, so that
the gap to ``mIoU`` is the placement's share of the error) and an oracle that is given the exact K'
and the same trace (mIoU 1; its accuracy is the ceiling of the Case 2 rule at its tolerances:
it cannot see aspect-keeping resizes without a trace or centred crops, and flags genuine photos
whose principal point is off centre). An
image whose field gives no 4-DoF camera counts as "genuine, full frame" (column ``fail``).
Averages are over sources, as in the paper.

``--fit-tolerances`` also fits the Case 2 rule's two tolerances (the shipped defaults of
:mod:`wildcam.apps.restore` come from it) and scores them leave-one-source-out.

``--jpeg-quality Q`` saves every photo (edited and genuine alike) as JPEG at quality Q first, as most
edits are saved. ``--edit-convention`` picks where the edits' resize samples the original
(:data:`wildcam.camera.RESIZE_CONVENTIONS`; default OpenCV's ``half_pixel``, ``paper_code`` as the
paper's released code edits its test images).

Run: ``python benchmarks/bench_restore.py [--weights PATH] [--max-per-source 10] [--jpeg-quality Q]
[--edit-convention C] [--fit-tolerances]``
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import torch

from wildcam.apps.restore import (
    SCALE_TOL,
    SHIFT_TOL,
    box_iou,
    edit_box,
    frame_box,
    locate_crop_principal_point,
    restore_known,
    restore_unknown,
)
from wildcam.calibrator import Calibrator
from wildcam.camera import RESIZE_CONVENTIONS
from wildcam.cues.resampling import detect_resampling, undoes_enlargement
from wildcam.data.augment import random_resize_crop, resize_long_side
from wildcam.data.datasets import ImageRecord, load_image, load_shared_sources
from wildcam.io import jpeg_round_trip
from wildcam.solvers import CalibrationError

ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "calibrated"
EXCLUDED = ("cubefaces",)


def grouped_sources(root: Path) -> dict[str, list[ImageRecord]]:
    """Undistorted records per top-level folder, training sources excluded."""
    groups: dict[str, list[ImageRecord]] = {}
    for source, records in load_shared_sources(root).items():
        folder = source.split("/")[0]
        if folder not in EXCLUDED:
            groups.setdefault(folder, []).extend(records)
    return {name: sorted(recs, key=lambda r: str(r.path)) for name, recs in sorted(groups.items())}


def evaluate_source(name: str, records: list[ImageRecord], calibrator: Calibrator, args: argparse.Namespace) -> dict:
    """Per-image Case 1 IoU / Case 2 verdicts of ours, the baseline and the oracle."""
    key = zlib.crc32(name.encode())
    rng = np.random.default_rng([args.seed, key])
    n = min(args.max_per_source, len(records))
    chosen = sorted(rng.choice(len(records), size=n, replace=False).tolist())
    edited_flags = rng.permutation(n) < (n + 1) // 2
    rows = {"iou": [], "iou_base": [], "iou_true_pp": [], "iou_oracle": [], "correct": [], "correct_base": [],
            "correct_oracle": [], "correct1": [], "fail": 0, "case2": []}
    for i, (index, edited) in enumerate(zip(chosen, edited_flags, strict=True)):
        record = records[index]
        image, intr, _ = resize_long_side(load_image(record.path), record.intr, min(args.long_side,
                                                                                   max(record.intr.size)))
        if edited:
            image, truth, T = random_resize_crop(image, intr, np.random.default_rng([args.seed, key, i]),
                                                 convention=args.edit_convention)
        else:
            truth, T = intr, np.eye(3)
        if args.jpeg_quality is not None:  # every photo, so that compression itself tells nothing
            image = jpeg_round_trip(image, args.jpeg_quality)
        trace = detect_resampling(image) if args.trace else None
        undo = trace is not None and undoes_enlargement(trace, "full")
        method = "fused" if undo else args.method  # as `wildcam restore`
        try:
            calibration = calibrator.calibrate(image, "full", method=method, seed=args.seed, trace=trace)
            estimate, lines = calibration.intrinsics, calibration.crop_lines
            full = calibration.full.intrinsics if calibration.full is not None else None
        except CalibrationError:
            estimate, full, lines = None, None, None
            rows["fail"] += 1
        true_box = edit_box(T, truth.size)
        case1_estimate = estimate
        if estimate is not None and not undo and args.case1_estimate != "field":
            camera = "simple" if args.case1_estimate == "fused-simple" else "auto"
            case1_estimate = calibrator.calibrate(image, camera, seed=args.seed, trace=trace).intrinsics
        field = None if full is None or not args.field_centre else (full.cx, full.cy)
        located = (None if trace is None or not args.locate
                   else locate_crop_principal_point(image, intr, trace, field_centre=field, seed=args.seed,
                                                    chromatic="find" if args.chromatic else None,
                                                    lines=lines))
        if edited:
            if estimate is None:
                box = true_pp_box = frame_box(*intr.size)
            else:
                ours = restore_known(case1_estimate, intr, trace=trace, principal_point=located)
                box = ours.box
                true_pp_box = restore_known(dataclasses.replace(ours.estimate, cx=truth.cx, cy=truth.cy), intr).box
            rows["iou"].append(box_iou(box, true_box))
            rows["iou_true_pp"].append(box_iou(true_pp_box, true_box))
            rows["iou_base"].append(box_iou(frame_box(*intr.size), true_box))
            rows["iou_oracle"].append(box_iou(restore_known(truth, intr).box, true_box))
        if case1_estimate is not None:
            rows["correct1"].append(restore_known(case1_estimate, intr, trace=trace, principal_point=located,
                                                  scale_tol=args.case1_tolerances[0],
                                                  shift_tol=args.case1_tolerances[1]).edited == bool(edited))
        else:
            rows["correct1"].append(not edited)
        said_edited = False
        if estimate is not None:
            case2 = restore_unknown(estimate, trace=trace)
            said_edited = case2.edited
            m = case2.measures
            traced = trace is not None and trace.detected
            rows["case2"].append((bool(edited), abs(m["log_aspect"]), max(m["centre_x"], m["centre_y"]), traced))
        rows["correct"].append(said_edited == bool(edited))
        rows["correct_base"].append(not edited)
        rows["correct_oracle"].append(restore_unknown(truth, trace=trace).edited == bool(edited))
    rows["n"], rows["n_edited"] = n, int(edited_flags.sum())
    return rows


#: Case 2 tolerances searched by ``--fit-tolerances``
ASPECT_GRID = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 10.0)
CENTRE_GRID = (0.04, 0.08, 0.15, 0.25, 0.35, 0.5, 0.7, 10.0)


def fit_tolerances(case2: dict[str, list[tuple[bool, float, float, bool]]]) -> None:
    """Print the Case 2 tolerances that maximise the mean per-source accuracy, fitted on all
    sources and leave-one-source-out (each source scored with the pair fitted on the others)."""

    def accuracy(rows: list[tuple[bool, float, float, bool]], tol: tuple[float, float]) -> float:
        return float(np.mean([(a > tol[0] or c > tol[1] or traced) == edited for edited, a, c, traced in rows]))

    def best(sources: list[str]) -> tuple[float, float]:
        pairs = itertools.product(ASPECT_GRID, CENTRE_GRID)
        return max(pairs, key=lambda tol: np.mean([accuracy(case2[s], tol) for s in sources]))

    names = sorted(case2)
    held_out = []
    for name in names:
        tol = best([n for n in names if n != name])
        held_out.append(accuracy(case2[name], tol))
        print(f"  held out {name:<22} tolerances fitted on the others {tol}: accuracy {held_out[-1]:.3f}")
    print(f"Case 2 tolerances fitted on all sources: {best(names)}; "
          f"leave-one-source-out accuracy {np.mean(held_out):.3f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", type=Path, help="weights file (default: the shipped model)")
    parser.add_argument("--method", choices=("field", "fused"), default="field",
                        help="calibration method; fused keeps the field's aspect and principal point")
    parser.add_argument("--max-per-source", type=int, default=10, help="images per source folder (default 10)")
    parser.add_argument("--root", type=Path, default=ROOT, help="the calibrated folders")
    parser.add_argument("--long-side", type=int, default=640, help="originals are downsized to this (default 640)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    parser.add_argument("--no-trace", dest="trace", action="store_false",
                        help="ignore the resampling trace (the geometry alone, as before it)")
    parser.add_argument("--no-locate", dest="locate", action="store_false",
                        help="Case 1: leave an enlarged photo's crop centred instead of placing it by its vanishing "
                             "points (as `wildcam restore` does)")
    parser.add_argument("--no-field-centre", dest="field_centre", action="store_false",
                        help="Case 1: place the crop by its vanishing points alone, without the learned field's "
                             "principal point as a second measurement")
    parser.add_argument("--no-chromatic", dest="chromatic", action="store_false",
                        help="Case 1: place the crop without the photo's lateral chromatic aberration as a measurement")
    parser.add_argument("--case1-estimate", choices=("fused-simple", "field", "fused"), default="fused-simple",
                        help="Case 1's K' of a photo without an enlargement's trace: the fused simple camera (default, "
                        "as `wildcam restore`), the learned field's 4-DoF calibration (before session 16) or the "
                        "default calibration (fused, camera auto)")
    parser.add_argument("--case1-tolerances", type=lambda v: tuple(float(x) for x in v.split(",")),
                        default=(SCALE_TOL, SHIFT_TOL), metavar="SCALE,SHIFT",
                        help=f"Case 1's tolerances for the acc1 column (default {SCALE_TOL},{SHIFT_TOL})")
    parser.add_argument("--edit-convention", choices=sorted(RESIZE_CONVENTIONS), default="half_pixel",
                        help="where the edits' resize samples the original (default: half_pixel, OpenCV's)")
    parser.add_argument("--jpeg-quality", type=int, choices=range(1, 101), metavar="Q",
                        help="save every photo, edited or genuine, as JPEG at quality Q before restoring it "
                        "(as most edits are saved; default: kept exact)")
    parser.add_argument("--fit-tolerances", action="store_true",
                        help="also fit the Case 2 tolerances (aspect, centre) on these sources, leave-one-source-out")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    calibrator = Calibrator(args.weights)
    groups = grouped_sources(args.root)
    start = time.perf_counter()

    def mean(values: list) -> float:
        return float(np.mean(values)) if values else math.nan

    saved = "" if args.jpeg_quality is None else f", every photo saved as JPEG at quality {args.jpeg_quality}"
    if args.edit_convention != "half_pixel":
        saved += f", edits resized by the {args.edit_convention} convention"
    print(f"weights: {args.weights or 'shipped'}; {args.max_per_source} images per source, seed {args.seed}, "
          f"resampling trace {'used' if args.trace else 'ignored'}{saved}")
    header = (f"{'source':<22} {'n':>3} {'edit':>4} {'fail':>4} | {'mIoU':>6} {'base':>6} {'truepp':>6} "
              f"{'oracle':>6} | {'acc':>6} {'base':>6} {'oracle':>6} | {'acc1':>6}")
    print(header)
    print("-" * len(header))
    table, fails, total, case2 = [], 0, 0, {}
    for name, records in groups.items():
        r = evaluate_source(name, records, calibrator, args)
        row = (mean(r["iou"]), mean(r["iou_base"]), mean(r["iou_true_pp"]), mean(r["iou_oracle"]), mean(r["correct"]),
               mean(r["correct_base"]), mean(r["correct_oracle"]), mean(r["correct1"]))
        table.append(row)
        case2[name] = r["case2"]
        fails, total = fails + r["fail"], total + r["n"]
        print(f"{name:<22} {r['n']:>3} {r['n_edited']:>4} {r['fail']:>4} | {row[0]:6.3f} {row[1]:6.3f} {row[2]:6.3f} "
              f"{row[3]:6.3f} | {row[4]:6.3f} {row[5]:6.3f} {row[6]:6.3f} | {row[7]:6.3f}", flush=True)
    avg = np.nanmean(np.array(table), axis=0)
    print("-" * len(header))
    print(f"{'average (of sources)':<22} {total:>3} {'':>4} {fails:>4} | {avg[0]:6.3f} {avg[1]:6.3f} {avg[2]:6.3f} "
          f"{avg[3]:6.3f} | {avg[4]:6.3f} {avg[5]:6.3f} {avg[6]:6.3f} | {avg[7]:6.3f}")
    print(f"targets: mIoU >= 0.75 (baseline ~0.52), accuracy >= 0.85; {time.perf_counter() - start:.0f} s")
    if args.fit_tolerances:
        fit_tolerances(case2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
