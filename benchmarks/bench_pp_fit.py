"""Speed of the crop's principal-point fit: its starts fitted as one batch against one at a time.

Run: ``python benchmarks/bench_pp_fit.py [--per-folder 3] [--repeat 5] [--seed 0]``.

The fit (:func:`wildcam.cues.vp_principal_point.principal_point_given_focal`) places an edited
photo's principal point: Gauss-Newton from five starts on the photo's line segments mapped onto
its shrunk-back copy (:func:`wildcam.cues.crop_position.crop_lines`). Since session 46 the starts
run as one batch (:func:`~wildcam.cues.vp_principal_point._fit_principal_points`); each start's
steps, convergence and drop-out are its own, so fitting each start alone is the baseline that
gives the same fits. The photos are real ones from ``../shared/data/calibrated`` (evenly spaced,
``--per-folder`` per folder, ``cubefaces`` left out), brought to 640 px on the long side and
given the paper's edit (each axis enlarged by U(1, 2), cropped back; seeded). Those whose trace
shows both axes and whose crop lines have a Manhattan frame are fitted at their true focal with
a focal sigma of 0.2, as the product does with an estimated one. Prints, measured in this run on
one thread: the calls, the median ms per call of each way (each call timed ``--repeat`` times,
its minimum kept), their ratio, and the largest difference of the principal points (pixels) and
of the focals (relative).

No timing assertions anywhere: the table is the measurement.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.cues.crop_position import crop_lines
from wildcam.cues.resampling import detect_resampling
from wildcam.cues.vanishing import VanishingPointOptions, VanishingPointResult
from wildcam.cues.vp_principal_point import _PP_PRIOR_SIGMA, _PP_STARTS, _fit_principal_points, _fit_problem
from wildcam.data.augment import random_resize_crop
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image

ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "calibrated"
FOCAL_SIGMA = 0.2
ITERATIONS = 8  # principal_point_given_focal's default


def edited_fits(root: Path, per_folder: int, seed: int) -> list[tuple[VanishingPointResult, float]]:
    """``(crop lines' Manhattan frame, the copy's true focal in pixels)`` of the edited photos that have them."""
    cases = []
    for name, records in sorted(load_shared_sources(root).items()):
        if name.split("/")[0] == "cubefaces":
            continue
        for index in np.linspace(0, len(records) - 1, min(per_folder, len(records))).round().astype(int):
            record = records[int(index)]
            pixels = load_image(record.path).pixels
            scale = 640 / max(pixels.shape[:2])
            size = (round(pixels.shape[1] * scale), round(pixels.shape[0] * scale))
            pixels = cv2.resize(pixels, size, interpolation=cv2.INTER_AREA)
            rng = np.random.default_rng([seed, len(cases), int(index)])
            edited, truth, _ = random_resize_crop(pixels, record.intr.resized(*size), rng, (1.0, 2.0))
            trace = detect_resampling(edited)
            lines = crop_lines(edited, trace, seed=seed)
            if lines is None or lines.vanishing_points is None:
                continue
            sx = trace.scale[0]
            cases.append((lines.vanishing_points, truth.fx / sx))
    return cases


def fit_inputs(vp: VanishingPointResult, focal: float) -> tuple[tuple, float]:
    """``(arguments of _fit_principal_points, pixels per normalised unit)``, as
    :func:`principal_point_given_focal` builds them (:func:`_fit_problem`, the default prior)."""
    problem = _fit_problem(vp, focal, None, _PP_PRIOR_SIGMA)
    return ((problem.s, problem.f, problem.R, problem.starts, problem.mean, _PP_PRIOR_SIGMA,
             VanishingPointOptions().inlier_threshold, ITERATIONS, FOCAL_SIGMA, None), problem.norm.scale)


def one_at_a_time(s, f: float, R: np.ndarray, starts: np.ndarray, *rest) -> list:
    """The baseline: each start fitted by itself."""
    return [_fit_principal_points(s, f, R, start[None], *rest)[0] for start in starts]


def best_time(run, inputs: tuple, repeat: int) -> tuple[float, list]:
    """The minimum wall time of ``repeat`` calls ``run(*inputs)`` (seconds) and its last answer."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = run(*inputs)
        times.append(time.perf_counter() - start)
    return min(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=ROOT)
    parser.add_argument("--per-folder", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    cases = edited_fits(args.root, args.per_folder, args.seed)
    batched, alone, dc, df = [], [], 0.0, 0.0
    for vp, focal in cases:
        inputs, scale = fit_inputs(vp, focal)
        t_batch, together = best_time(_fit_principal_points, inputs, args.repeat)
        t_alone, one_by_one = best_time(one_at_a_time, inputs, args.repeat)
        batched.append(t_batch)
        alone.append(t_alone)
        for a, b in zip(together, one_by_one, strict=True):
            if (a is None) != (b is None):
                dc = float("inf")
            elif a is not None:
                dc = max(dc, float(np.abs(a.c - b.c).max()) * scale)
                df = max(df, abs(a.f / b.f - 1.0))
    if not cases:
        print("no edited photo with crop lines: nothing measured")
        return
    print(f"{len(cases)} principal-point fits (edited 640-px photos, seed {args.seed}), one thread, "
          f"{len(_PP_STARTS)} starts each, best of {args.repeat}")
    print(f"{'':22s} {'ms per call':>12s}")
    print(f"{'starts one at a time':22s} {1000 * np.median(alone):12.1f}")
    print(f"{'starts as one batch':22s} {1000 * np.median(batched):12.1f}")
    print(f"ratio (one at a time / batch, medians): {np.median(alone) / np.median(batched):.2f}x; "
          f"largest difference: principal point {dc:.1e} px, focal {df:.1e} (relative)")


if __name__ == "__main__":
    main()
