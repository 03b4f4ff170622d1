"""Photos turned by 90 degrees without an EXIF orientation, and the quarter-turn check.

A photo whose pixels are stored turned (a camera held sideways, then its EXIF orientation lost)
reaches wildcam portrait-shaped, and the network reads a stretch of its own into portrait-shaped
inputs: with ``camera="auto"`` such photos were judged edited (stretched) far more often than
upright ones. The quarter-turn check (:func:`wildcam.camera_choice.quarter_turned_choice`) keeps a
stretch read from the field's aspect alone only when the photo turned by 90 degrees shows it too.

For ``--per-source`` evenly spaced photos of each benchmark folder (cameras not used for training;
``exif_consumer`` left out: without EXIF its narrow shots measure the network, not the turn), each
photo is calibrated with the default settings (EXIF ignored) upright (the baseline), turned
counter-clockwise and clockwise (``np.rot90``), and upside down; the turned ones also with the
check switched off, as before it existed (``quarter_turned_choice`` replaced in this process).
Prints the mean e_f and e_b per source and over sources, the share of photos answered with the
full camera, and the ratios to the upright baseline.
Run: ``python benchmarks/bench_orientation.py [--per-source 12]``.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

import wildcam.calibrator as calibrator_module
from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.metrics import e_b, e_f

REPO = Path(__file__).resolve().parents[1]
NOT_BENCHMARKED = ("cubefaces", "phone_fox", "chessboard_opencv", "exif_consumer", "tum_fr2_desk")


def turned(pixels: np.ndarray, truth: Intrinsics, quarter_turns: int) -> tuple[np.ndarray, Intrinsics]:
    """The photo turned by ``quarter_turns`` x 90 degrees counter-clockwise (``np.rot90``) and
    its K: each turn takes pixel ``(x, y)`` to ``(y, w - 1 - x)``."""
    k = truth
    for _ in range(quarter_turns % 4):
        k = Intrinsics(k.fy, k.fx, k.cy, k.width - 1 - k.cx, k.height, k.width)
    return np.ascontiguousarray(np.rot90(pixels, quarter_turns)), k


@contextlib.contextmanager
def without_quarter_turn_check() -> Iterator[None]:
    """The calibrator as it was before the check: a stretch read from the aspect always stands."""
    original = calibrator_module.quarter_turned_choice

    def unchecked(chosen: str, full: Any, simple: Any, *args: Any, **kwargs: Any) -> tuple[str, Any, None]:
        return chosen, simple, None

    calibrator_module.quarter_turned_choice = unchecked
    try:
        yield
    finally:
        calibrator_module.quarter_turned_choice = original


CASES = (("upright", 0, True), ("turned ccw", 1, True), ("turned cw", 3, True), ("upside down", 2, True),
         ("ccw, no check", 1, False), ("cw, no check", 3, False))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--per-source", type=int, default=12)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator()
    sources: dict[str, list] = {}
    for name, records in load_shared_sources(args.root).items():
        folder = name.split("/")[0]
        if folder not in NOT_BENCHMARKED:
            sources.setdefault(folder, []).extend(records)
    table: dict[str, dict[str, list[tuple[float, float, bool]]]] = {}
    for folder, records in sorted(sources.items()):
        picks = np.linspace(0, len(records) - 1, min(args.per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            pixels = load_image(record.path).pixels
            for case, turns, checked in CASES:
                image, truth = turned(pixels, record.intr, turns)
                with contextlib.nullcontext() if checked else without_quarter_turn_check():
                    result = cal.calibrate(image, use_exif=False)
                row = (e_f(result.intrinsics, truth), e_b(result.intrinsics, truth), result.camera_model == "full")
                table.setdefault(folder, {}).setdefault(case, []).append(row)
    names = [case for case, _, _ in CASES]
    print(f"{'source':22s} {'n':>3s} | " + " | ".join(f"{n:>20s}" for n in names))
    print(f"{'':22s} {'':3s} | " + " | ".join(f"{'e_f   e_b  full':>20s}" for _ in names))
    means = {case: [] for case in names}
    for folder, cases in table.items():
        cells = []
        for case in names:
            rows = np.array(cases[case], dtype=float)
            mean = rows.mean(axis=0)
            means[case].append(mean)
            cells.append(f"{mean[0]:.3f} {mean[1]:.3f} {mean[2]:5.2f}")
        print(f"{folder:22s} {len(cases['upright']):3d} | " + " | ".join(f"{c:>20s}" for c in cells))
    overall = {case: np.mean(means[case], axis=0) for case in names}
    print(f"{'mean over sources':22s} {'':3s} | "
          + " | ".join(f"{overall[c][0]:.3f} {overall[c][1]:.3f} {overall[c][2]:5.2f}" for c in names))
    base = overall["upright"][0]
    print("e_f / upright e_f: " + ", ".join(f"{c} {overall[c][0] / base:.2f}" for c in names[1:]))


if __name__ == "__main__":
    main()
