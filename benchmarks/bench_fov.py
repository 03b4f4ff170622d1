"""How the default calibration fares away from the ~60° of ordinary cameras: narrower and wider views.

The benchmark folders' cameras span 37-81° across the long side, so ``bench_calibration.py``
says little about telephoto shots or ultra-wide cameras, where the FoV-60° prior is far off.
Two families of views with exact K, on cameras and scenes never used for training:

* **narrower, real pixels**: centred crops of the benchmark folders' genuine photos (the same
  aspect, fractions ``--crops`` of the side, kept at their own pixels: no resize, so no
  resampling trace). A centred crop is what a longer lens would have seen: K keeps the focal
  and moves the principal point with the crop, which stays centred.
* **wider, rendered**: 640 x 480 pinhole views of the panoramas the training runs hold out
  (every 10th, sorted; only those at least ``--min-panorama-width`` wide, so the views are not
  upsampled), field of view ``--wide-fovs`` across the long side, yaw uniform, pitch +-15°, roll
  +-5°, saved as JPEG at quality 90.

Each view is calibrated as ``wildcam calibrate --no-exif`` does (fused, ``camera="auto"``), and
by the learned field alone (``camera="simple"``, ``method="field"``). Printed per field-of-view
band: the views, the mean e_f of fused, field and the FoV-60° guess, and the median signed
ratio f^/f of each (below 1: read wider than it is). The crops' rows average the folders' means
(each folder once); the rendered rows average the views.
``--prior-fov`` measures ``wildcam calibrate --prior-fov`` (a user who knows the camera class).
Run: ``python benchmarks/bench_fov.py [--per-source 8] [--views 12] [--prior-fov DEG]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.augment import centred_crop
from wildcam.data.datasets import load_shared_sources
from wildcam.data.panorama import load_equirect, render_view, rotation_from_ypr
from wildcam.data.panorama_views import panorama_paths
from wildcam.io import displayed_size, jpeg_round_trip, load_image
from wildcam.metrics import e_f
from wildcam.solvers import CalibrationError

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
#: folders that are not the benchmark's held-out cameras (training data, or distorted)
NOT_BENCHMARKED = ("cubefaces", "phone_fox", "chessboard_opencv", "tum_fr2_desk")
METHODS = ("fused", "field", "fov60")


def estimates(cal: Calibrator, image: np.ndarray, truth: Intrinsics, seed: int,
              failures: list[str], label: str) -> dict[str, Intrinsics]:
    """Each method's K for ``image`` (an array: no EXIF). A field that no camera fits
    (``--method field`` fails) is scored as the FoV-60 guess, as ``bench_calibration.py`` does, and
    ``label`` is added to ``failures``."""
    guess = Intrinsics.from_fov(60.0, truth.width, truth.height)
    try:
        field = cal.calibrate(image, "simple", method="field", seed=seed).intrinsics
    except CalibrationError:
        failures.append(label)
        field = guess
    return {"fused": cal.calibrate(image, seed=seed).intrinsics, "field": field, "fov60": guess}


def fov_of(k: Intrinsics) -> float:
    """Field of view across the long side, degrees."""
    return k.fov_x if k.width >= k.height else k.fov_y


def row(label: str, n: int, errors: dict[str, float], ratios: dict[str, float]) -> str:
    return (f"{label:26s} {n:4d} | " + " ".join(f"{errors[m]:6.3f}" for m in METHODS) + " | "
            + " ".join(f"{ratios[m]:6.3f}" for m in METHODS))


def crop_rows(cal: Calibrator, fractions: list[float], per_source: int, seed: int, failures: list[str]
              ) -> list[str]:
    sources: dict[str, list] = {}
    for name, records in load_shared_sources(SHARED / "calibrated").items():
        folder = name.split("/")[0]
        if folder not in NOT_BENCHMARKED:
            sources.setdefault(folder, []).extend(records)
    # per fraction, per folder: lists of (method -> e_f) and (method -> f^/f)
    table: dict[float, dict[str, list[tuple[dict, dict, float]]]] = {f: {} for f in fractions}
    for folder, records in sorted(sources.items()):
        picks = np.linspace(0, len(records) - 1, min(per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            pixels = load_image(record.path).pixels
            for fraction in fractions:
                image, truth, _ = centred_crop(pixels, record.intr, fraction)
                ks = estimates(cal, image, truth, seed, failures, f"{record.path.name} crop {fraction:.2f}")
                errors = {m: e_f(k, truth) for m, k in ks.items()}
                ratios = {m: math.sqrt(k.fx * k.fy / (truth.fx * truth.fy)) for m, k in ks.items()}
                table[fraction].setdefault(folder, []).append((errors, ratios, fov_of(truth)))
    lines = []
    for fraction in fractions:
        per_folder = table[fraction].values()
        errors = {m: statistics.fmean(statistics.fmean(r[0][m] for r in rows) for rows in per_folder)
                  for m in METHODS}
        ratios = {m: statistics.median(r[1][m] for rows in per_folder for r in rows) for m in METHODS}
        fovs = [r[2] for rows in per_folder for r in rows]
        n = sum(len(rows) for rows in per_folder)
        lines.append(row(f"crop {fraction:.2f} ({min(fovs):.0f}-{max(fovs):.0f} deg)", n, errors, ratios))
    return lines


def wide_rows(cal: Calibrator, fovs: list[float], views: int, min_width: int, seed: int, failures: list[str]
              ) -> list[str]:
    held_out = panorama_paths(SHARED / "panoramas")[::10]
    sharp = [p for p in held_out if displayed_size(p)[0] >= min_width]
    if not sharp:
        raise SystemExit(f"no held-out panorama is at least {min_width} px wide")
    rng = np.random.default_rng(seed)
    panoramas = {}
    lines = []
    for fov in fovs:
        results = []
        for _ in range(views):
            path = sharp[int(rng.integers(len(sharp)))]
            if path not in panoramas:
                panoramas[path] = load_equirect(path, max_width=4096)
            truth = Intrinsics.from_fov(fov, 640, 480)
            R = rotation_from_ypr(rng.uniform(-180, 180), rng.uniform(-15, 15), rng.uniform(-5, 5))
            image = jpeg_round_trip(render_view(panoramas[path], truth, R), 90)
            ks = estimates(cal, image, truth, seed, failures, f"{path.name} at {fov:.0f} deg")
            results.append(({m: e_f(k, truth) for m, k in ks.items()},
                            {m: math.sqrt(k.fx * k.fy) / truth.fx for m, k in ks.items()}))
        errors = {m: statistics.fmean(r[0][m] for r in results) for m in METHODS}
        ratios = {m: statistics.median(r[1][m] for r in results) for m in METHODS}
        lines.append(row(f"rendered {fov:.0f} deg", len(results), errors, ratios))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--crops", default="1,0.7,0.5,0.35", help="centred crop fractions of the side")
    parser.add_argument("--per-source", type=int, default=8, help="photos per benchmark folder")
    parser.add_argument("--wide-fovs", default="60,75,90,105,120", help="rendered views' FoV, degrees")
    parser.add_argument("--views", type=int, default=12, help="rendered views per field of view")
    parser.add_argument("--min-panorama-width", type=int, default=2048)
    parser.add_argument("--prior-fov", type=float, help="the fusion's prior FoV (as --prior-fov; default 60)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    cal = Calibrator(prior_fov=args.prior_fov)
    header = f"{'views':26s} {'n':>4s} | " + " ".join(f"{m:>6s}" for m in METHODS) + " | " + \
        " ".join(f"{m:>6s}" for m in METHODS)
    print(f"{'':26s} {'':4s} | {'mean e_f':^20s} | {'median f^/f':^20s}")
    print(header)
    failures: list[str] = []
    for line in crop_rows(cal, [float(x) for x in args.crops.split(",")], args.per_source, args.seed, failures):
        print(line, flush=True)
    for line in wide_rows(cal, [float(x) for x in args.wide_fovs.split(",")], args.views,
                          args.min_panorama_width, args.seed, failures):
        print(line, flush=True)
    if failures:
        print(f"the field's solve failed on {len(failures)} views (scored as FoV-60 there): {', '.join(failures)}")
    prior = "" if args.prior_fov is None else f" --prior-fov {args.prior_fov:g}"
    print(f"fused = wildcam calibrate --no-exif{prior} (camera auto); field = --camera simple --method field; "
          f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
