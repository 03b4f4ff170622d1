"""Core solver benchmark: accuracy and speed of wildcam's solvers against the published RANSAC.

Run: ``python benchmarks/bench_solvers.py [--cameras 50]``. Everything is measured in this run,
side by side, on one CPU thread (``torch.set_num_threads(1)``). Prints:

1. clean fields at several sizes: worst relative error of each parameter;
2. noise sigma = 0.01 on the ray tangents + 30 % wild outliers: median e_f / e_b of
   ``solve_4dof`` and ``solve_1dof`` next to the paper's RANSAC (2048 x 20000, threshold 0.02);
3. speed at 640x480: median ms per solve and the ratio to the paper's RANSAC;
4. depth + normal solver on exact depth and normals of a few-plane scene.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from paper_ransac import paper_ransac_1dof, paper_ransac_4dof  # noqa: E402

from wildcam.camera import Intrinsics  # noqa: E402
from wildcam.incidence import incidence_field  # noqa: E402
from wildcam.metrics import e_b, e_f  # noqa: E402
from wildcam.solvers import solve_1dof, solve_4dof, solve_from_depth_normal  # noqa: E402
from wildcam.synthetic import corrupt_field, plane_scene, random_camera  # noqa: E402

SIZES = [(640, 480), (1241, 376), (1920, 1080), (480, 640), (320, 240)]


def relative_errors(est: Intrinsics, cam: Intrinsics) -> dict[str, float]:
    return {k: abs(getattr(est, k) - getattr(cam, k)) / abs(getattr(cam, k)) for k in ("fx", "fy", "cx", "cy")}


def clean_fields(n: int, rng: np.random.Generator) -> None:
    print("\n[1] clean fields: worst relative error per parameter over", n, "random cameras per size")
    print(f"{'size':>10} {'fx':>10} {'fy':>10} {'cx':>10} {'cy':>10} {'1-DoF f':>10}")
    for w, h in SIZES:
        worst = dict.fromkeys(("fx", "fy", "cx", "cy"), 0.0)
        worst_simple = 0.0
        for k in range(n):
            cam = random_camera(rng, w, h)
            for key, err in relative_errors(solve_4dof(incidence_field(cam), seed=k).intrinsics, cam).items():
                worst[key] = max(worst[key], err)
            simple = Intrinsics.from_fov(rng.uniform(25, 110), w, h)
            worst_simple = max(worst_simple, e_f(solve_1dof(incidence_field(simple), seed=k).intrinsics, simple))
        cells = " ".join(f"{worst[k]:10.1e}" for k in ("fx", "fy", "cx", "cy"))
        print(f"{w:>5}x{h:<4} {cells} {worst_simple:10.1e}   (target < 1e-4)")


def noisy_fields(n: int, rng: np.random.Generator) -> None:
    print(f"\n[2] noise sigma=0.01 on tangents + 30% outliers, 640x480, {n} cameras: median errors")
    rows = {
        "4-DoF wildcam": ([], []),
        "4-DoF paper RANSAC": ([], []),
        "1-DoF wildcam": ([], []),
        "1-DoF paper RANSAC": ([], []),
    }
    for k in range(n):
        cam = random_camera(rng)
        field = corrupt_field(incidence_field(cam), rng, 0.01, 0.3)
        for name, est in (
            ("4-DoF wildcam", solve_4dof(field, seed=k).intrinsics),
            ("4-DoF paper RANSAC", paper_ransac_4dof(field, seed=k)),
        ):
            rows[name][0].append(e_f(est, cam))
            rows[name][1].append(e_b(est, cam))
        simple = Intrinsics.from_fov(rng.uniform(25, 110), 640, 480)
        field = corrupt_field(incidence_field(simple), rng, 0.01, 0.3)
        for name, est in (
            ("1-DoF wildcam", solve_1dof(field, seed=k).intrinsics),
            ("1-DoF paper RANSAC", paper_ransac_1dof(field, seed=k)),
        ):
            rows[name][0].append(e_f(est, simple))
            rows[name][1].append(e_b(est, simple))
    print(f"{'solver':>20} {'median e_f':>11} {'median e_b':>11} {'p90 e_f':>9}")
    for name, (ef, eb) in rows.items():
        print(f"{name:>20} {np.median(ef):11.2e} {np.median(eb):11.2e} {np.percentile(ef, 90):9.2e}")
    for dof in ("4-DoF", "1-DoF"):
        ours, paper = rows[f"{dof} wildcam"][0], rows[f"{dof} paper RANSAC"][0]
        print(
            f"{dof}: paper median e_f / wildcam median e_f = {np.median(paper) / np.median(ours):.1f}x "
            "(target >= 2x, and wildcam <= 1e-3)"
        )


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def speed(rng: np.random.Generator, repeats: int) -> None:
    print("\n[3] speed at 640x480, one thread, median of", repeats, "runs")
    cam = random_camera(rng)
    field = corrupt_field(incidence_field(cam), rng, 0.01, 0.3)
    simple = corrupt_field(incidence_field(Intrinsics.from_fov(60, 640, 480)), rng, 0.01, 0.3)
    rows = [
        ("4-DoF", timed(lambda: solve_4dof(field), repeats), timed(lambda: paper_ransac_4dof(field), repeats)),
        ("1-DoF", timed(lambda: solve_1dof(simple), repeats), timed(lambda: paper_ransac_1dof(simple), repeats)),
    ]
    print(f"{'solver':>8} {'wildcam ms':>11} {'paper ms':>9} {'speed-up':>9}")
    for name, ours, paper in rows:
        print(f"{name:>8} {ours:11.2f} {paper:9.1f} {paper / ours:8.0f}x   (target >= 50x for 4-DoF)")


def depth_normal(n: int, rng: np.random.Generator) -> None:
    print(f"\n[4] depth + normal solver on exact depth/normals of a five-plane room, {n} cameras, 320x240")
    ef, eb = [], []
    for k in range(n):
        cam = random_camera(rng, 320, 240)
        depth, normal = plane_scene(cam)
        est = solve_from_depth_normal(depth, normal, seed=k).intrinsics
        ef.append(e_f(est, cam))
        eb.append(e_b(est, cam))
    print(
        f"median e_f {np.median(ef):.2e}  max e_f {max(ef):.2e}  median e_b {np.median(eb):.2e}  "
        f"max e_b {max(eb):.2e}   (target <= 0.02)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cameras", type=int, default=50, help="random cameras per experiment")
    parser.add_argument("--repeats", type=int, default=15, help="timing repeats")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}")
    clean_fields(max(5, args.cameras // 5), rng)
    noisy_fields(args.cameras, rng)
    speed(rng, args.repeats)
    depth_normal(max(5, args.cameras // 5), rng)


if __name__ == "__main__":
    main()
