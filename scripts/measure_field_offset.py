"""Measure a trained network's shift of its field (:mod:`wildcam.model.field_offset`) and keep it
on the weights' card, so that :class:`~wildcam.calibrator.Calibrator` undoes it.

Views are rendered from the training panoramas only (every ``--holdout-every``-th panorama, the
training runs' validation set, is left out; no benchmark photo is used) with a centred principal
point, square pixels, a field of view log-uniform over 40-90 degrees on the long side, pitch
+-15 and roll +-5 degrees. For each aspect ratio of the table the network's 4-DoF solve gives the
principal point; the table holds the median of ``c_solved - c_true`` in network pixels.

Usage: ``python scripts/measure_field_offset.py [--weights W] [--views-per-aspect 40] [--write-card]``
(without ``--write-card`` the table is printed only; with it the card of ``--weights``, or the
shipped card, gets ``meta["field_offset"]``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.panorama import Equirect, load_equirect, render_view, rotation_from_ypr
from wildcam.data.panorama_views import panorama_paths
from wildcam.model.field_offset import FieldOffset
from wildcam.model.weights import DEFAULT_WEIGHTS
from wildcam.solvers import CalibrationError

REPO = Path(__file__).resolve().parents[1]
#: input aspect ratios (width / height) of the table: portrait phones to KITTI's 3.3:1
ASPECTS = (9 / 16, 2 / 3, 3 / 4, 1.0, 5 / 4, 4 / 3, 3 / 2, 16 / 9, 2.0, 2.4, 3.3)
#: the rendered views' long side (pixels); the network sees them at its own long side
VIEW_LONG_SIDE = 480


def measure_field_offset(
    calibrator: Calibrator,
    panoramas: list[Path],
    *,
    views_per_aspect: int = 40,
    aspects: tuple[float, ...] = ASPECTS,
    seed: int = 0,
) -> tuple[FieldOffset, dict[str, list[float]]]:
    """The median principal-point shift of ``calibrator``'s raw field (its 4-DoF solve without
    the card's correction) on views of ``panoramas``; returns the table and, per aspect, the
    spread (``dx_sd``, ``dy_sd``, network pixels) and the number of views solved (``n``)."""
    rng = np.random.default_rng(seed)
    loaded: dict[int, Equirect] = {}
    dx, dy, spread = [], [], {"dx_sd": [], "dy_sd": [], "n": []}
    for aspect in aspects:
        long_side = VIEW_LONG_SIDE
        w, h = (long_side, round(long_side / aspect)) if aspect >= 1 else (round(long_side * aspect), long_side)
        shifts = []
        for _ in range(views_per_aspect):
            k = int(rng.integers(len(panoramas)))
            if k not in loaded:
                loaded[k] = load_equirect(panoramas[k], max_width=2048)
            fov = math.exp(rng.uniform(math.log(40.0), math.log(90.0)))
            f = 0.5 * max(w, h) / math.tan(math.radians(fov) / 2)
            truth = Intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h)
            R = rotation_from_ypr(rng.uniform(-180, 180), rng.uniform(-15, 15), rng.uniform(-5, 5))
            image = render_view(loaded[k], truth, R)
            field, cell_to_pixel = calibrator.predict_fields([image])[0]
            try:
                _, full, _ = calibrator.solve_field(
                    field, cell_to_pixel, (w, h), "full", seed=seed, threshold=calibrator.solver_threshold
                )
            except CalibrationError:
                continue
            assert full is not None
            scale = calibrator.long_side / max(w, h)  # network pixels per view pixel
            shifts.append(((full.intrinsics.cx - truth.cx) * scale, (full.intrinsics.cy - truth.cy) * scale))
        if not shifts:
            raise RuntimeError(f"no view of aspect {aspect:.2f} could be solved")
        values = np.asarray(shifts)
        dx.append(float(np.median(values[:, 0])))
        dy.append(float(np.median(values[:, 1])))
        spread["dx_sd"].append(float(values[:, 0].std()))
        spread["dy_sd"].append(float(values[:, 1].std()))
        spread["n"].append(len(values))
    return FieldOffset(calibrator.long_side, tuple(aspects), tuple(dx), tuple(dy)), spread


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", type=Path, help="weights file (default: the shipped model)")
    parser.add_argument("--panoramas", type=Path, default=REPO.parent / "shared" / "data" / "panoramas")
    parser.add_argument("--holdout-every", type=int, default=10, help="the training runs' held-out panoramas (skipped)")
    parser.add_argument("--views-per-aspect", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--axes", choices=("x", "xy"), default="xy",
                        help="which shifts the table undoes (default xy; x keeps the measured dy as dy_measured)")
    parser.add_argument("--write-card", action="store_true", help="write the table into the weights' card")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    calibrator = Calibrator(args.weights)
    panoramas = [p for i, p in enumerate(panorama_paths(args.panoramas)) if i % args.holdout_every != 0]
    table, spread = measure_field_offset(
        calibrator, panoramas, views_per_aspect=args.views_per_aspect, seed=args.seed
    )
    for i, aspect in enumerate(table.aspects):
        print(f"aspect {aspect:5.2f}: dx {table.dx[i]:+6.1f} (sd {spread['dx_sd'][i]:4.1f})  "
              f"dy {table.dy[i]:+6.1f} (sd {spread['dy_sd'][i]:4.1f})  network px, {spread['n'][i]} views")
    kept: dict[str, list[float]] = {}
    if args.axes == "x":  # the vertical shift left alone (it mixes with where the horizon lies)
        kept["dy_measured"] = list(table.dy)
        table = FieldOffset(table.long_side, table.aspects, table.dx, tuple(0.0 for _ in table.dy))
    entry = {**table.to_card(), "axes": args.axes, **kept,
             "views_per_aspect": args.views_per_aspect, "seed": args.seed,
             "measured_on": "views of the training panoramas, centred principal point "
                            "(scripts/measure_field_offset.py)"}
    if args.write_card:
        card_path = (args.weights or DEFAULT_WEIGHTS).with_suffix(".json")
        card = json.loads(card_path.read_text())
        card["meta"]["field_offset"] = entry
        card_path.write_text(json.dumps(card, indent=2) + "\n")
        print(f"wrote meta.field_offset into {card_path}")
    else:
        print(json.dumps(entry))


if __name__ == "__main__":
    main()
