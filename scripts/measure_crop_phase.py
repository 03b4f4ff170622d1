"""How well the crop phase (:mod:`wildcam.cues.crop_phase`) places the crop, on folders no
benchmark uses: the mean log posterior mass its likelihood alone puts within 0.5 px of the true
principal point, per axis of the paper's edit.

Photos: up to 10 evenly spaced ones of each of ``--folders`` (by default the four that no
benchmark reads: tum_fr2_desk, chessboard_opencv, phone_fox, cubefaces), shrunk to a long side of
at most 1024 px, each edited ``--draws`` times (per-axis enlargement by ``U(1, 2)``, crop back;
``--convention`` picks the resize convention, :data:`wildcam.camera.RESIZE_CONVENTIONS`),
optionally re-saved as JPEG. Axes the resampling trace finds (and does not dealias) are read with
the trace's factor. Printed: the axes read, the mean log mass of the true principal point
(floored at 1e-6: a miss scores -13.8; a uniform guess over a 200-px interval about -5.3), the
share above 0.1 mass, the posterior mean's error against the interval's middle's (in units of
the interval), the best readings' conventions and the time per axis.

Usage: ``python scripts/measure_crop_phase.py [--convention half_pixel] [--interpolation bilinear]
[--jpeg-quality 90] [--draws 1]``
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from wildcam.camera import RESIZE_CONVENTIONS, Intrinsics
from wildcam.cues.crop_phase import crop_offsets
from wildcam.cues.lines import to_grey
from wildcam.cues.resampling import detect_resampling
from wildcam.cues.resampling_signals import axis_lines
from wildcam.data.augment import random_resize_crop
from wildcam.io import jpeg_round_trip, load_image

REPO = Path(__file__).resolve().parents[1]
INTERPOLATIONS = {"bilinear": cv2.INTER_LINEAR, "bicubic": cv2.INTER_CUBIC}
FOLDERS = ("tum_fr2_desk", "chessboard_opencv", "phone_fox", "cubefaces")


def photos(root: Path, folders: tuple[str, ...], per_folder: int = 10) -> list[Path]:
    """Up to ``per_folder`` evenly spaced JPEG / PNG files of each folder, sorted by name."""
    chosen = []
    for folder in folders:
        files = sorted(p for p in (root / folder).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        chosen += files[:: max(1, len(files) // per_folder)][:per_folder]
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "calibrated")
    parser.add_argument("--folders", nargs="*", default=list(FOLDERS))
    parser.add_argument("--convention", choices=sorted(RESIZE_CONVENTIONS), default="half_pixel")
    parser.add_argument("--interpolation", choices=sorted(INTERPOLATIONS), default="bilinear",
                        help="the enlargement's kernel (OpenCV; other than bilinear with half_pixel only)")
    parser.add_argument("--jpeg-quality", type=int, choices=range(1, 101), metavar="Q")
    parser.add_argument("--draws", type=int, default=1, help="edits per photo")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    log_mass, errors, middles, seconds, conventions = [], [], [], [], Counter()
    for path in photos(args.root, tuple(args.folders)):
        image = load_image(path).pixels
        h, w = image.shape[:2]
        if max(w, h) > 1024:
            s = 1024 / max(w, h)
            image = cv2.resize(image, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
            h, w = image.shape[:2]
        genuine = Intrinsics.from_fov(60.0, w, h)
        for _ in range(args.draws):
            edited, truth, _ = random_resize_crop(image, genuine, rng, enlarge=INTERPOLATIONS[args.interpolation],
                                                 convention=args.convention)
            if args.jpeg_quality:
                edited = jpeg_round_trip(edited, args.jpeg_quality)
            trace, grey = detect_resampling(edited, crop_phase=False), to_grey(edited)
            for axis, found, c0, true_c in ((1, trace.x, genuine.cx, truth.cx), (0, trace.y, genuine.cy, truth.cy)):
                if not found.detected or found.aliased:
                    continue
                start = time.perf_counter()
                phase = crop_offsets(axis_lines(grey, axis), found.factor)
                seconds.append(time.perf_counter() - start)
                if phase is None:
                    continue
                points = phase.principal_points(c0)
                low, high = float(points.min()), float(points.max())
                if high - low < 3.0:
                    continue
                p = np.exp(phase.log_likelihood - phase.log_likelihood.max())
                p /= p.sum()
                log_mass.append(math.log(max(float(p[np.abs(points - true_c) <= 0.5].sum()), 1e-6)))
                errors.append(abs(float(p @ points) - true_c) / (high - low))
                middles.append(abs((low + high) / 2 - true_c) / (high - low))
                conventions[phase.convention] += 1
    saved = f", saved at JPEG quality {args.jpeg_quality}" if args.jpeg_quality else ""
    print(f"{args.convention} {args.interpolation} edits{saved}: {len(log_mass)} axes read, "
          f"{1e3 * np.mean(seconds):.0f} ms per axis")
    print(f"  mean log mass of the true principal point {np.mean(log_mass):.2f}, "
          f"share above 0.1 {np.mean(np.array(log_mass) > math.log(0.1)):.2f}")
    print(f"  |posterior mean - truth| / interval {np.mean(errors):.3f} (the interval's middle {np.mean(middles):.3f})")
    print(f"  best readings' conventions {dict(conventions)}")


if __name__ == "__main__":
    main()
