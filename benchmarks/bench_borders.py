"""Letterboxed and pillarboxed photos (`wildcam calibrate --trim-borders`, the default).

For ``--per-source`` evenly spaced photos of each benchmark folder (cameras not used for training;
``exif_consumer`` left out: without EXIF its narrow shots measure the network, not the bars), the
photo is boxed into bars of one colour, alternately a letterbox (bars of 12 % of the height, grey
level 16, "video black") and a pillarbox (10 % of the width, black), and saved as JPEG at
``--quality``. Each is calibrated three ways in one run (EXIF ignored):

* ``plain``: the photo itself, saved the same way without bars (the baseline);
* ``trimmed``: the boxed photo, default settings (its bars trimmed, K moved back);
* ``kept``: the boxed photo with ``trim_borders=False`` (the bars seen as scene).

e_f and e_b are measured against the true K of each image (the bars move the principal point).
Prints per-photo rows, means, and the ratios to the baseline.
Run: ``python benchmarks/bench_borders.py [--per-source 4] [--quality 85]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.datasets import load_shared_sources
from wildcam.io import jpeg_round_trip, load_image
from wildcam.metrics import e_b, e_f

REPO = Path(__file__).resolve().parents[1]
NOT_BENCHMARKED = ("cubefaces", "phone_fox", "chessboard_opencv", "exif_consumer", "tum_fr2_desk")


def boxed(pixels: np.ndarray, truth: Intrinsics, letterbox: bool) -> tuple[np.ndarray, Intrinsics]:
    """The photo in bars (see the module) and its K."""
    h, w = pixels.shape[:2]
    top, left, colour = (int(0.12 * h) + 3, 0, 16) if letterbox else (0, int(0.10 * w) + 5, 0)
    out = np.full((h + 2 * top, w + 2 * left, 3), colour, np.uint8)
    out[top : top + h, left : left + w] = pixels
    k = Intrinsics(truth.fx, truth.fy, truth.cx + left, truth.cy + top, w + 2 * left, h + 2 * top)
    return out, k


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--per-source", type=int, default=4)
    parser.add_argument("--quality", type=int, default=85)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    rows: dict[str, list[tuple[float, float]]] = {"plain": [], "trimmed": [], "kept": []}
    trimmed = 0
    for source, records in sorted(load_shared_sources(args.root).items()):
        if source.split("/")[0] in NOT_BENCHMARKED:
            continue
        for i, record in enumerate(records[:: max(1, len(records) // args.per_source)][: args.per_source]):
            pixels = load_image(record.path).pixels
            box, truth_box = boxed(pixels, record.intr, letterbox=i % 2 == 0)
            box = jpeg_round_trip(box, args.quality)
            plain = cal.calibrate(jpeg_round_trip(pixels, args.quality), use_exif=False).intrinsics
            default = cal.calibrate(box, use_exif=False)
            kept = cal.calibrate(box, use_exif=False, trim_borders=False).intrinsics
            bars = (default.evidence or {}).get("borders")
            trimmed += bars is not None
            for name, k, t in (("plain", plain, record.intr), ("trimmed", default.intrinsics, truth_box),
                               ("kept", kept, truth_box)):
                rows[name].append((e_f(k, t), e_b(k, t)))
            kind = "letterbox" if i % 2 == 0 else "pillarbox"
            print(f"{source[:30]:30s} {kind:9s} e_f plain {rows['plain'][-1][0]:.3f}  trimmed "
                  f"{rows['trimmed'][-1][0]:.3f}  kept {rows['kept'][-1][0]:.3f}  trim {bars}", flush=True)
    n = len(rows["plain"])
    print(f"\n{n} boxed photos (JPEG quality {args.quality}); bars trimmed on {trimmed}")
    base = np.mean(rows["plain"], axis=0)
    for name, values in rows.items():
        m = np.mean(values, axis=0)
        print(f"  {name:8s} e_f {m[0]:.3f}  e_b {m[1]:.3f}   ratio to plain: e_f {m[0] / base[0]:.2f}  "
              f"e_b {m[1] / base[1]:.2f}")


if __name__ == "__main__":
    main()
