"""Two-view pose on video folders without ground-truth poses, against the pose the true K gives.

Run: ``python benchmarks/bench_pose_reference.py [--sources a,b] [--max-pairs 30] [--weights PATH]``.

``bench_pose.py`` measures ``wildcam pose`` against ground truth on the Strecha scenes, whose one
camera has a field of view of about 58 degrees, so the FoV-60 guess is nearly exact there. The
folders here hold consecutive frames of one camera each, with its calibration but no poses:
KITTI's 82-degree driving camera (the guess 1.5 times too long), TUM's two Kinect sequences and
the HoloLens. They measure what a K's error does to the pose where the guess is not right.

**The reference** of each pair (frames ``i, i + gap``) is its relative pose from the true K and a
denser set of matches (:data:`REFERENCE_FEATURES` SIFT features at full resolution, inliers at
:data:`REFERENCE_THRESHOLD` px), not a measured pose. The variants of ``bench_pose.py`` run on the
default set (4000 features at a long side of 1024, 1 px): the "true K" row therefore measures
how far the matching alone moves the pose from the reference, the floor of every other row. A
pair whose true-K pose on the default set lies more than ``--max-floor`` degrees (5) from its
reference is left out: its matches do not fix its pose (a short baseline, little texture), so
no K could be judged on it. The choice uses the true K only, never an estimate.
Errors are ``max(err_R, err_t)`` in degrees against the reference, summarised as the SuperGlue
AUC at 5/10/20 degrees, per folder and averaged over folders (each folder once).

Rows (as in ``bench_pose.py``): "wildcam K", each frame calibrated alone (``--camera``, simple
by default); "wildcam pose", those refined with the matches (what ``wildcam pose`` does);
"FoV-60 K" and "FoV-60+matches"; "wildcam shared", the two estimates pooled into one K
(``wildcam pose --same-camera``, right here: one camera took both frames).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pose import (  # noqa: E402 - the sibling benchmark's helpers
    DEFAULT,
    SHARED,
    THRESHOLDS,
    VARIANTS,
    View,
    estimated_K,
    features_of,
    fov60,
    make_pairs,
    refined_pair,
)

from wildcam.apps.two_view import (  # noqa: E402
    PoseError,
    detect_features,
    match_descriptors,
    pose_auc,
    pose_error,
    relative_pose,
    shared_intrinsics,
)
from wildcam.camera import Intrinsics  # noqa: E402
from wildcam.fusion import PRIOR_SIGMA  # noqa: E402

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "calibrated"
#: folder -> frame gaps of its pairs (TUM fr2's frames are 0.1 s apart, the others 0.1-1 s)
SOURCES = {"kitti_odometry_gray": (1, 2), "tum_fr3_long_office": (1, 2), "tum_fr2_desk": (2, 4),
           "hololens_video": (1, 2)}
#: the reference's matches: this many SIFT features at full resolution, inliers within this (px)
REFERENCE_FEATURES = 8000
REFERENCE_THRESHOLD = 0.5
ROWS = ("true K", *[v for v in VARIANTS if v != "true K"], SHARED)


def load_frames(folder: Path) -> list[View]:
    """The folder's frames in name order, each with its manifest K (pose fields unused)."""
    manifest = json.loads((folder / "manifest.json").read_text())["images"]
    views = []
    for index, name in enumerate(sorted(manifest)):
        entry = manifest[name]
        K = Intrinsics(*(entry[k] for k in ("fx", "fy", "cx", "cy", "width", "height")))
        views.append(View(name, folder.name, index, folder / name, K, np.eye(3), np.zeros(3)))
    return views


def reference_pose(first: View, second: View, args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray] | None:
    """The pair's reference: the true K on the dense match set (None when no pose is found)."""
    dense = []
    for view in (first, second):
        if "dense" not in view.cache:
            view.cache["dense"] = detect_features(view.pixels(), max_features=REFERENCE_FEATURES, max_side=None)
        dense.append(view.cache["dense"])
    idx1, idx2 = match_descriptors(*dense)
    try:
        pose = relative_pose(dense[0].keypoints[idx1], dense[1].keypoints[idx2], first.K, second.K,
                             threshold_px=REFERENCE_THRESHOLD, seed=args.seed)
    except PoseError:
        return None
    return pose.R, pose.t


def pair_Ks(first: View, second: View, pts1: np.ndarray, pts2: np.ndarray, calibrator,
            args: argparse.Namespace) -> dict[str, tuple[Intrinsics | None, Intrinsics | None]]:
    """Each row's two K for the pair."""
    estimates = (estimated_K(first, calibrator, args), estimated_K(second, calibrator, args))
    sigmas = (first.cache.get("sigma", PRIOR_SIGMA), second.cache.get("sigma", PRIOR_SIGMA))
    guesses = (fov60(*first.K.size), fov60(*second.K.size))
    shared = shared_intrinsics(*estimates) if None not in estimates else None
    return {
        "true K": (first.K, second.K),
        "wildcam K": estimates,
        DEFAULT: refined_pair(pts1, pts2, *estimates, *sigmas, args),
        "FoV-60 K": guesses,
        "FoV-60+matches": refined_pair(pts1, pts2, *guesses, PRIOR_SIGMA, PRIOR_SIGMA, args),
        SHARED: (shared, shared),
    }


def measure_folder(folder: Path, gaps: tuple[int, ...], calibrator, args: argparse.Namespace) -> dict:
    """Per row, the pose errors (degrees) against the reference and the log focal ratios of its K
    (``log(f / f_true)``), over the pairs kept (see the module)."""
    pairs = make_pairs(load_frames(folder), list(gaps), args.max_pairs)
    errors: dict[str, list[float]] = {row: [] for row in ROWS}
    focal: dict[str, list[float]] = {row: [] for row in ROWS}
    skipped = 0
    for first, second in pairs:
        reference = reference_pose(first, second, args)
        if reference is None:
            skipped += 1
            continue
        f1, f2 = features_of(first, args), features_of(second, args)
        idx1, idx2 = match_descriptors(f1, f2)
        pts1, pts2 = f1.keypoints[idx1], f2.keypoints[idx2]
        pair_errors, pair_focal = {}, {}
        for row, (K1, K2) in pair_Ks(first, second, pts1, pts2, calibrator, args).items():
            err, pair_focal[row] = math.inf, []
            if K1 is not None and K2 is not None:
                for K, view in ((K1, first), (K2, second)):
                    truth = 0.5 * (view.K.fx + view.K.fy)
                    pair_focal[row].append(math.log(0.5 * (K.fx + K.fy) / truth))
                try:
                    pose = relative_pose(pts1, pts2, K1, K2, threshold_px=args.threshold, seed=args.seed)
                    err = max(pose_error(pose.R, pose.t, *reference))
                except PoseError:
                    pass
            pair_errors[row] = err
        if not pair_errors["true K"] <= args.max_floor:  # the matches do not fix the pose (or none)
            skipped += 1
            continue
        for row in ROWS:
            errors[row].append(pair_errors[row])
            focal[row].extend(pair_focal[row])
    return {"pairs": len(pairs) - skipped, "skipped": skipped, "errors": errors, "focal": focal}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    parser.add_argument("--sources", default=",".join(SOURCES), help="folders (default: %(default)s)")
    parser.add_argument("--weights", type=Path, help="network weights (default: the shipped model)")
    parser.add_argument("--camera", choices=("simple", "full", "auto"), default="simple")
    parser.add_argument("--max-pairs", type=int, default=30, help="per folder")
    parser.add_argument("--max-side", type=int, default=1024)
    parser.add_argument("--max-features", type=int, default=4000)
    parser.add_argument("--threshold", type=float, default=1.0)
    parser.add_argument("--max-floor", type=float, default=5.0,
                        help="leave out pairs whose true-K pose moves more than this (degrees) between the match sets")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    names = [s for s in args.sources.split(",") if s]
    unknown = [s for s in names if s not in SOURCES or not (args.root / s / "manifest.json").is_file()]
    if unknown:
        print(f"unknown or missing folders: {', '.join(unknown)} (known: {', '.join(SOURCES)})", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    from wildcam.calibrator import Calibrator

    calibrator = Calibrator(args.weights)
    wall = time.perf_counter()
    results = {name: measure_folder(args.root / name, SOURCES[name], calibrator, args) for name in names}
    wall = time.perf_counter() - wall

    print(f"pose against the reference (true K, {REFERENCE_FEATURES} SIFT features at full resolution, "
          f"{REFERENCE_THRESHOLD:g} px); rows on {args.max_features} features at long side {args.max_side}, "
          f"{args.threshold:g} px; wildcam camera: {args.camera}; weights: {args.weights or 'shipped model'}")
    print("cells: AUC@5 / AUC@10 / AUC@20 (median error in degrees) [median f/f_true]")
    header = f"{'K used':<15}" + "".join(f" | {name[:24]:>32}" for name in names) + f" | {'mean over folders':>17}"
    print(header)
    print("pairs          " + "".join(f" | {results[n]['pairs']:>32d}" for n in names) + f" | {'':>17}")
    for row in ROWS:
        cells, auc20 = [], []
        for name in names:
            errs = results[name]["errors"][row]
            auc = pose_auc(errs, THRESHOLDS)
            auc20.append(auc[20.0])
            f = results[name]["focal"][row]
            ratio = f"{math.exp(np.median(f)):.3f}" if f else "-"
            cells.append(f"{100 * auc[5.0]:4.1f} / {100 * auc[10.0]:4.1f} / {100 * auc[20.0]:4.1f} "
                         f"({np.median(errs):5.2f}) [{ratio}]")
        print(f"{row:<15}" + "".join(f" | {c:>32}" for c in cells) + f" | {100 * np.mean(auc20):17.1f}")
    skipped = ", ".join(f"{name} {results[name]['skipped']}" for name in names)
    print(f"pairs left out (no reference pose, or its true-K pose over {args.max_floor:g} degrees from it): "
          f"{skipped}; time {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
