"""Uncalibrated two-view pose benchmark (the paper's Table 6 setting) on the Strecha MVS scenes.

Run: ``python benchmarks/bench_pose.py [--weights PATH] [--max-pairs 40] [--crop 0.6]``.

For pairs of nearby views in each scene (frames ``i, i + gap``), the same SIFT matches go
through :func:`wildcam.apps.two_view.relative_pose` with three choices of K per image:

(a) the true K from the manifest (upper bound);
(b) K estimated by wildcam from each image alone (1-DoF ``simple`` camera by default);
(c) the FoV-60 guess: ``f = 0.5 max(w, h) / tan(30 deg)``, centred principal point;
(d) without ``--crop`` also "wildcam shared": the two estimates of (b) combined into one K for
    both views (:func:`~wildcam.apps.two_view.shared_intrinsics`), right when one camera took both
    (``wildcam pose --same-camera``).

"+matches" rows refine the focals with the matches. ``wildcam pose`` is what the command does by
default: each photo its own camera, the two estimates refined with the matches. "wildcam shared"
is ``wildcam pose --same-camera`` (the estimates combined, not refined); "shared+matches" refines
that K with the focals tied, which the command leaves out.

and the SuperGlue AUC of ``max(err_R, err_t)`` at 5/10/20 degrees is printed for each, with the
ratio (b)/(a) at 20 degrees (the issue's target: >= 0.8, and clearly above (c)).

All Strecha images come from one camera with a FoV of ~58 degrees, so (c) is nearly exact there;
``--crop F`` cuts each image to a random window of ``F..1`` times its size (seeded, per image,
K cropped accordingly), which gives every image its own camera, as in the paper's setting.
``--zoom LO,HI`` instead zooms the second photo of each pair: a centred window of ``U(LO, HI)``
times its size, resized back to the full size (K updated), so the two photos have one size but
different fields of view, like two cameras (or two zoom settings) with one sensor format.

The manifest's poses follow Strecha: ``x_cam = R^T (X - C)``. The relative pose of camera 2
with respect to camera 1 (``x2 = R_rel x1 + t_rel``) is therefore ``R_rel = R2^T R1`` and
``t_rel = R2^T (C1 - C2)``; :func:`check_relative_pose` verifies it on synthetic points at start.
Castle-P19 and Herz-Jesus-P8 are subsets of castle-P30 and Herz-Jesus-P25 and are left out
unless ``--all-scenes``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.apps.focal_refinement import refine_focals
from wildcam.apps.two_view import (
    Features,
    PoseError,
    detect_features,
    match_descriptors,
    pose_auc,
    pose_error,
    relative_pose,
    shared_intrinsics,
)
from wildcam.camera import Intrinsics
from wildcam.fusion import PRIOR_SIGMA
from wildcam.io import load_image

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "calibrated" / "strecha_mvs"
SUBSET_SCENES = ("castle-P19", "Herz-Jesus-P8")
THRESHOLDS = (5.0, 10.0, 20.0)
DEFAULT = "wildcam pose"  # what `wildcam pose` does by default
VARIANTS = ("true K", "wildcam K", DEFAULT, "FoV-60 K", "FoV-60+matches")
SHARED = "wildcam shared"  # (d), uncropped only: one K for both views, the two estimates combined (--same-camera)
SHARED_REFINED = "shared+matches"  # (e), uncropped only: (d) refined with the matches, focals tied


# ---------------------------------------------------------------------------------- geometry
def relative_from_strecha(R1: np.ndarray, C1: np.ndarray, R2: np.ndarray, C2: np.ndarray):
    """``(R_rel, t_rel)`` with ``x2 = R_rel x1 + t_rel`` from Strecha poses ``x_i = R_i^T (X - C_i)``."""
    return R2.T @ R1, R2.T @ (C1 - C2)


def check_relative_pose(rng: np.random.Generator) -> None:
    """The derivation above on random poses and points; raises AssertionError if wrong."""
    for _ in range(5):
        R1, R2 = (cv2.Rodrigues(rng.normal(size=3))[0] for _ in range(2))
        C1, C2 = rng.normal(size=3), rng.normal(size=3)
        X = rng.normal(size=(10, 3))
        x1, x2 = (X - C1) @ R1, (X - C2) @ R2  # rows: R^T (X - C)
        R, t = relative_from_strecha(R1, C1, R2, C2)
        assert np.allclose(x1 @ R.T + t, x2, atol=1e-9), "relative pose derivation is wrong"


def fov60(width: int, height: int) -> Intrinsics:
    """The FoV-60 guess of (c): ``f = 0.5 max(w, h) / tan(30 deg)``, centred."""
    return Intrinsics.from_fov(60.0, width, height, axis="long")


# ---------------------------------------------------------------------------------- data
@dataclass
class View:
    """One image of the benchmark: pixels as used (possibly cropped), its true K and pose."""

    name: str
    scene: str
    index: int
    path: Path
    K: Intrinsics
    R: np.ndarray
    C: np.ndarray
    crop: tuple[int, int, int, int] | None = None  # x0, y0, w, h
    resize_to: tuple[int, int] | None = None  # (w, h) the crop is resized to (a zoom)
    cache: dict = field(default_factory=dict)

    def pixels(self) -> np.ndarray:
        if "pixels" not in self.cache:
            image = load_image(self.path).pixels
            if self.crop is not None:
                x0, y0, w, h = self.crop
                image = np.ascontiguousarray(image[y0 : y0 + h, x0 : x0 + w])
            if self.resize_to is not None:
                image = cv2.resize(image, self.resize_to, interpolation=cv2.INTER_LINEAR)
            self.cache["pixels"] = image
        return self.cache["pixels"]


def load_views(data: Path, all_scenes: bool, crop: float, seed: int) -> list[View]:
    manifest = json.loads((data / "manifest.json").read_text())["images"]
    rng = np.random.default_rng(seed)
    views = []
    for name in sorted(manifest):
        entry = manifest[name]
        scene = entry["scene"]
        if scene in SUBSET_SCENES and not all_scenes:
            continue
        match = re.search(r"(\d+)\.\w+$", name)
        K = Intrinsics(*(entry[k] for k in ("fx", "fy", "cx", "cy", "width", "height")))
        window = None
        if crop < 1.0:
            scale = rng.uniform(crop, 1.0)
            w, h = round(K.width * scale), round(K.height * scale)
            x0, y0 = int(rng.integers(0, K.width - w + 1)), int(rng.integers(0, K.height - h + 1))
            window = (x0, y0, w, h)
            K = K.cropped(x0, y0, w, h)
        views.append(
            View(
                name,
                scene,
                int(match.group(1)) if match else len(views),
                data / name,
                K,
                np.array(entry["R"], dtype=np.float64),
                np.array(entry["C"], dtype=np.float64),
                window,
            )
        )
    return views


def zoomed(view: View, low: float, high: float, rng: np.random.Generator) -> View:
    """A copy of ``view`` zoomed in: a centred window of ``U(low, high)`` times its size, resized
    back to the full size, with K updated."""
    width, height = view.K.size
    scale = rng.uniform(low, high)
    w, h = round(width * scale), round(height * scale)
    x0, y0 = (width - w) // 2, (height - h) // 2
    K = view.K.cropped(x0, y0, w, h).resized(width, height)
    return View(f"{view.name} zoom {scale:.2f}", view.scene, view.index, view.path, K, view.R, view.C,
                (x0, y0, w, h), (width, height))


def make_pairs(views: list[View], gaps: list[int], max_pairs: int) -> list[tuple[View, View]]:
    """Pairs ``(i, i + gap)`` within each scene, evenly thinned to ``max_pairs``."""
    by_scene: dict[str, list[View]] = {}
    for view in views:
        by_scene.setdefault(view.scene, []).append(view)
    pairs = []
    for scene in sorted(by_scene):
        ordered = sorted(by_scene[scene], key=lambda v: v.index)
        for i in range(len(ordered)):
            for gap in gaps:
                if i + gap < len(ordered):
                    pairs.append((ordered[i], ordered[i + gap]))
    if len(pairs) > max_pairs:
        keep = np.unique(np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int))
        pairs = [pairs[k] for k in keep]
    return pairs


# ---------------------------------------------------------------------------------- run
def features_of(view: View, args: argparse.Namespace) -> Features:
    if "features" not in view.cache:
        view.cache["features"] = detect_features(view.pixels(), max_features=args.max_features, max_side=args.max_side)
    return view.cache["features"]


def estimated_K(view: View, calibrator, args: argparse.Namespace) -> Intrinsics | None:
    if "estimated" not in view.cache:
        try:
            result = calibrator.calibrate(view.pixels(), args.camera, seed=args.seed)
            view.cache["estimated"] = result.intrinsics
            sigma = result.focal_sigma
            view.cache["sigma"] = sigma if math.isfinite(sigma) and sigma > 0 else PRIOR_SIGMA
        except Exception as exc:  # noqa: BLE001 - a failed calibration is a failed pair, reported
            print(f"  calibration failed on {view.name}: {exc}", file=sys.stderr)
            view.cache["estimated"] = None
    return view.cache["estimated"]


def refined_pair(pts1: np.ndarray, pts2: np.ndarray, K1: Intrinsics | None, K2: Intrinsics | None,
                 sigma1: float, sigma2: float, args: argparse.Namespace) -> tuple[Intrinsics | None, Intrinsics | None]:
    """Both K after :func:`refine_focals` (unchanged when it finds no fundamental matrix)."""
    if K1 is None or K2 is None:
        return None, None
    refined = refine_focals(pts1, pts2, K1, K2, sigma1=sigma1, sigma2=sigma2, seed=args.seed)
    return (K1, K2) if refined is None else (refined.K1, refined.K2)


def tied_pair(pts1: np.ndarray, pts2: np.ndarray, shared: Intrinsics, sigma1: float, sigma2: float,
              args: argparse.Namespace) -> tuple[Intrinsics, Intrinsics]:
    """One K for both views, refined with the matches with the focals tied (the "shared+matches"
    row: what ``wildcam pose`` leaves out for one camera); the prior's sigma combines both
    estimates'."""
    sigma = 1.0 / math.hypot(1.0 / sigma1, 1.0 / sigma2)
    refined = refine_focals(pts1, pts2, shared, shared, sigma1=sigma, sigma2=sigma, same_camera=True, seed=args.seed)
    return (shared, shared) if refined is None else (refined.K1, refined.K2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="strecha_mvs folder with manifest.json")
    parser.add_argument("--weights", type=Path, help="network weights (default: the shipped model)")
    parser.add_argument("--camera", choices=("simple", "full", "auto"), default="simple")
    parser.add_argument("--max-pairs", type=int, default=40)
    parser.add_argument("--gaps", default="1,2", help="frame gaps of the pairs (default: 1,2)")
    parser.add_argument("--max-side", type=int, default=1024, help="matching resolution (long side)")
    parser.add_argument("--max-features", type=int, default=4000)
    parser.add_argument("--threshold", type=float, default=1.0, help="inlier threshold in pixels")
    parser.add_argument("--method", choices=("usac", "ransac"), default="usac")
    parser.add_argument(
        "--crop",
        type=float,
        default=1.0,
        help="crop each image to a random window of CROP..1 of its size (default 1: no crop)",
    )
    parser.add_argument(
        "--zoom",
        help="LO,HI: zoom the second photo of each pair to a centred window of U(LO, HI) of its size, resized back "
        "(one image size, two fields of view)",
    )
    parser.add_argument("--all-scenes", action="store_true", help="include the subset scenes castle-P19, Herz-Jesus-P8")
    parser.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--verbose", action="store_true", help="print each pair's errors")
    args = parser.parse_args(argv)

    if not (args.data / "manifest.json").is_file():
        print(f"no manifest.json in {args.data}", file=sys.stderr)
        return 2
    if not 0.1 <= args.crop <= 1.0:
        print(f"--crop must be within 0.1-1, got {args.crop}", file=sys.stderr)
        return 2
    zoom = None
    if args.zoom:
        zoom = tuple(float(v) for v in args.zoom.split(","))
        if len(zoom) != 2 or not 0.1 <= zoom[0] <= zoom[1] <= 1.0 or args.crop < 1.0:
            print(f"--zoom takes LO,HI with 0.1 <= LO <= HI <= 1, without --crop; got {args.zoom}", file=sys.stderr)
            return 2
    torch.set_num_threads(args.threads)  # this script's process only: the machine is shared
    cv2.setNumThreads(args.threads)
    check_relative_pose(np.random.default_rng(args.seed))

    from wildcam.calibrator import Calibrator

    calibrator = Calibrator(args.weights)
    views = load_views(args.data, args.all_scenes, args.crop, args.seed)
    pairs = make_pairs(views, [int(g) for g in args.gaps.split(",")], args.max_pairs)
    if zoom is not None:
        zoom_rng = np.random.default_rng([args.seed, 1])
        pairs = [(first, zoomed(second, *zoom, zoom_rng)) for first, second in pairs]
    wall, cpu = time.perf_counter(), time.process_time()

    variants = VARIANTS + ((SHARED, SHARED_REFINED) if args.crop == 1.0 and zoom is None else ())
    errors: dict[str, list[float]] = {v: [] for v in variants}
    inlier_ratio: dict[str, list[float]] = {v: [] for v in variants}
    n_matches = []
    focal_err: dict[str, list[float]] = {}
    for first, second in pairs:
        f1, f2 = features_of(first, args), features_of(second, args)
        idx1, idx2 = match_descriptors(f1, f2)  # one set of matches shared by all variants
        pts1, pts2 = f1.keypoints[idx1], f2.keypoints[idx2]
        n_matches.append(len(pts1))
        R_gt, t_gt = relative_from_strecha(first.R, first.C, second.R, second.C)
        Ks = {
            "true K": (first.K, second.K),
            "wildcam K": (estimated_K(first, calibrator, args), estimated_K(second, calibrator, args)),
            "FoV-60 K": (fov60(*first.K.size), fov60(*second.K.size)),
        }
        sigmas = (first.cache.get("sigma", PRIOR_SIGMA), second.cache.get("sigma", PRIOR_SIGMA))
        Ks[DEFAULT] = refined_pair(pts1, pts2, *Ks["wildcam K"], *sigmas, args)
        Ks["FoV-60+matches"] = refined_pair(pts1, pts2, *Ks["FoV-60 K"], PRIOR_SIGMA, PRIOR_SIGMA, args)
        if SHARED in variants:
            est = Ks["wildcam K"]
            shared = shared_intrinsics(*est) if None not in est else None
            Ks[SHARED] = (shared, shared)
            Ks[SHARED_REFINED] = (None, None) if shared is None else tied_pair(pts1, pts2, shared, *sigmas, args)
        for variant in (DEFAULT, "FoV-60+matches", SHARED_REFINED):
            if variant not in Ks:
                continue
            for K, view in zip(Ks[variant], (first, second), strict=True):
                if K is not None:
                    truth = 0.5 * (view.K.fx + view.K.fy)
                    focal_err.setdefault(variant, []).append(abs(K.fx - truth) / truth)
        line = []
        for variant, (K1, K2) in Ks.items():
            err, ratio = math.inf, 0.0
            if K1 is not None and K2 is not None:
                try:
                    pose = relative_pose(
                        pts1, pts2, K1, K2, threshold_px=args.threshold, method=args.method, seed=args.seed
                    )
                    err = max(pose_error(pose.R, pose.t, R_gt, t_gt))
                    ratio = pose.n_inliers / max(1, pose.n_matches)
                except PoseError:
                    pass
            errors[variant].append(err)
            inlier_ratio[variant].append(ratio)
            line.append(f"{variant} {err:6.2f}")
        if args.verbose:
            f_ratio = " ".join(
                f"{k.fx / v.K.fx:.3f}" if k else "failed" for k, v in zip(Ks["wildcam K"], (first, second), strict=True)
            )
            print(
                f"  {first.scene} {first.index:02d}-{second.index:02d}: {len(pts1):5d} matches  "
                + "  ".join(line)
                + f"   f_est/f_true {f_ratio}"
            )
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu

    used = {id(v): v for pair in pairs for v in pair}.values()
    focal_err.update({"wildcam K": [], "FoV-60 K": [], "shared": []})
    for view in used:
        truth = 0.5 * (view.K.fx + view.K.fy)
        est = view.cache.get("estimated")
        if est is not None:
            focal_err["wildcam K"].append(abs(0.5 * (est.fx + est.fy) - truth) / truth)
        focal_err["FoV-60 K"].append(abs(fov60(*view.K.size).fx - truth) / truth)

    for first, second in pairs if SHARED in variants else ():
        est = (first.cache.get("estimated"), second.cache.get("estimated"))
        if None not in est:
            truth = 0.5 * (first.K.fx + first.K.fy)
            focal_err["shared"].append(abs(shared_intrinsics(*est).fx - truth) / truth)
            focal_err["mismatch"] = [*focal_err.get("mismatch", []), abs(math.log(est[0].fx / est[1].fx))]

    scenes = sorted({p[0].scene for p in pairs})
    print(
        f"\n{len(pairs)} pairs from {len(scenes)} scenes ({', '.join(scenes)}), gaps {args.gaps}, "
        f"{len(list(used))} images; crop {args.crop:g}" + (f"; second photo zoomed {args.zoom}" if zoom else "")
    )
    print(
        f"SIFT at long side {args.max_side}, {args.max_features} features, ratio 0.8 + mutual; "
        f"{args.method} threshold {args.threshold:g} px; median {int(np.median(n_matches))} matches per pair"
    )
    print(f"weights: {args.weights or 'shipped model'}; wildcam camera: {args.camera}")
    print(
        f"\n{'K used':<14} {'AUC@5':>7} {'AUC@10':>7} {'AUC@20':>7} {'median err':>11} {'failed':>7} "
        f"{'inliers':>8} {'median |df|/f':>14}"
    )
    aucs = {}
    for variant in variants:
        aucs[variant] = pose_auc(errors[variant], THRESHOLDS)
        e = np.array(errors[variant])
        fe = focal_err.get(variant if variant != SHARED else "shared")
        fe_text = f"{100 * np.median(fe):13.1f}%" if fe else f"{'0 (exact)':>14}"
        print(
            f"{variant:<14} "
            + " ".join(f"{100 * aucs[variant][t]:7.1f}" for t in THRESHOLDS)
            + f" {np.median(e):10.2f}° {int(np.sum(~np.isfinite(e))):7d} {np.median(inlier_ratio[variant]):8.2f} "
            + fe_text
        )
    top = aucs["true K"][20.0]
    ratio = aucs["wildcam K"][20.0] / top if top > 0 else float("nan")
    refined = aucs[DEFAULT][20.0] / top if top > 0 else float("nan")
    print(f"\nAUC@20 {DEFAULT} / true K = {refined:.2f} (the command's default; target >= 0.80)")
    print(
        f"AUC@20 wildcam K / true K = {ratio:.2f}; FoV-60 K / true K = "
        f"{aucs['FoV-60 K'][20.0] / top if top > 0 else float('nan'):.2f}"
    )
    if focal_err.get("mismatch"):
        print(
            f"median focal mismatch between the two wildcam estimates of a pair: "
            f"{100 * np.median(focal_err['mismatch']):.1f}% (|log f1/f2|)"
        )
    print(
        f"time: {wall:.1f} s wall, {cpu:.1f} s CPU for {len(pairs)} pairs "
        f"(matching, calibration, {len(variants)} poses each)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
