"""The shipped field's 1-DoF focal error on panorama views at ordinary fields of view
(docs/model_history.md, session 32).

Renders ``--views`` views (640x480, yaw uniform, pitch +-10, roll +-3 degrees) of each held-out
panorama (every 10th, as training holds them out) at 45 / 60 / 75 / 90 degrees and prints the
mean ``|log(f_field / f)|`` of the field's 1-DoF focal and its signed mean. ``--train`` takes
every 9th training panorama instead: equal figures mean that the network fits the panoramas it
was trained on no better than unseen ones (it underfits them).

Run: ``python scripts/field_on_panorama_views.py [--train] [--views 3] [--seed 5] [--weights W]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.panorama import load_equirect, render_view, rotation_from_ypr
from wildcam.data.panorama_views import panorama_paths
from wildcam.field_calibration import solve_field

REPO = Path(__file__).resolve().parents[1]
FOVS = (45.0, 60.0, 75.0, 90.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "panoramas"))
    parser.add_argument("--train", action="store_true", help="training panoramas instead of held-out ones")
    parser.add_argument("--views", type=int, default=3, help="views per panorama and field of view")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--weights", help="weights file (default: the shipped model)")
    args = parser.parse_args()

    calibrator = Calibrator(args.weights)
    options = calibrator.settings().solver_options()
    paths = panorama_paths(args.root)
    held_out = paths[::10]
    chosen = [p for p in paths if p not in held_out][::9] if args.train else held_out
    rng = np.random.default_rng(args.seed)
    print(f"{'training' if args.train else 'held-out'} panoramas: {len(chosen)}, {args.views} views each")
    for fov in FOVS:
        errors = []
        for path in chosen:
            panorama = load_equirect(path, max_width=4096)
            for _ in range(args.views):
                truth = Intrinsics.from_fov(fov, 640, 480)
                yaw, pitch, roll = rng.uniform(-180, 180), rng.uniform(-10, 10), rng.uniform(-3, 3)
                image = render_view(panorama, truth, rotation_from_ypr(float(yaw), float(pitch), float(roll)))
                ((field, cell_to_pixel),) = calibrator.predict_fields([image])
                _, _, simple = solve_field(field, cell_to_pixel, (640, 480), "simple", **options)
                if simple is not None:
                    errors.append(math.log(simple.intrinsics.fx / truth.fx))
        e = np.asarray(errors)
        print(f"{fov:.0f} deg: n={len(e)}  mean |log error| {np.abs(e).mean():.3f}  signed {e.mean():+.3f}")


if __name__ == "__main__":
    main()
