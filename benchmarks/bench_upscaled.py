"""Whole photos enlarged uniformly (no crop back): a video frame scaled to a larger format, a photo
resized for display. Not the paper's edit, which crops the enlargement back to the photo's size.

For ``--per-source`` evenly spaced photos of each benchmark folder (cameras not used for training;
``exif_consumer`` left out: without EXIF its narrow shots measure the network, not the edit),
brought to a long side of at most 800 px, each is enlarged as a whole by each of ``--factors``
(OpenCV ``--interpolation``) and calibrated twice in one run (EXIF ignored):

* ``default``: ``wildcam calibrate`` (the resampling trace finds the enlargement, and the
  shrunk-back copy is read as a crop of an enlargement or as the whole photo,
  :func:`wildcam.enlargement.whole_photo_reading`);
* ``no trace``: ``--no-resampling`` (the photo as it is: right for a whole photo enlarged, since
  the field, the vanishing points and the FoV prior do not depend on the scale).

Prints per factor the mean e_f of both, their ratio, the share of photos read as whole photos and
the factors the trace read. Run: ``python benchmarks/bench_upscaled.py [--factors 1.25,1.5,3]``.

With ``--zoom`` each enlargement is cropped back to the photo's size, centred: a digital zoom,
the paper's edit with one factor on both axes and no offset. There the trace is what tells the
zoom (``no trace`` reads the crop as a genuine photo, its focal ``factor`` times too short if the
content is read right). Session 29's rule for uniform readings at a shrink's short period
(:func:`wildcam.cues.resampling_checks.integer_period`) takes the trace from such zooms at simple ratios
(1.25, 4/3, 1.5) whose columns are not clearly exact; this measures what that costs.
``--zoom --crop-first`` makes the zoom the way a phone does: the centre window of ``1 / factor``
of the photo is cut first and enlarged to the photo's size. Its pattern is then centred on the
photo's origin, as a whole photo's is, and session 37's rule
(:func:`wildcam.cues.resampling.resampled_as_a_whole`) sets the trace aside: this measures what
that costs.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.metrics import e_f

REPO = Path(__file__).resolve().parents[1]
NOT_BENCHMARKED = ("cubefaces", "phone_fox", "chessboard_opencv", "exif_consumer", "tum_fr2_desk")
INTERPOLATIONS = {"bilinear": cv2.INTER_LINEAR, "bicubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--per-source", type=int, default=2)
    parser.add_argument("--factors", default="1.25,1.5,1.8,3")
    parser.add_argument("--interpolation", choices=sorted(INTERPOLATIONS), default="bicubic")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--zoom", action="store_true", help="crop each enlargement back to the photo's size, centred")
    parser.add_argument("--crop-first", action="store_true",
                        help="with --zoom: cut the centre window first, then enlarge it to the photo's size")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    photos = []
    for source, records in sorted(load_shared_sources(args.root).items()):
        if source.split("/")[0] in NOT_BENCHMARKED:
            continue
        for record in records[:: max(1, len(records) // args.per_source)][: args.per_source]:
            pixels, truth = load_image(record.path).pixels, record.intr
            h, w = pixels.shape[:2]
            if max(h, w) > 800:
                s = 800 / max(h, w)
                pixels = cv2.resize(pixels, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
                truth = truth.resized(pixels.shape[1], pixels.shape[0])
            photos.append((pixels, truth))
    edit = "enlarged and cropped back, centred (a digital zoom)" if args.zoom else "enlarged as a whole"
    if args.zoom and args.crop_first:
        edit = "centre window cut and enlarged to the photo's size (a phone's digital zoom)"
    print(f"{len(photos)} photos, {edit} ({args.interpolation}), EXIF ignored")
    print(f"{'factor':>6}  {'default':>8}  {'no trace':>8}  {'ratio':>6}  {'whole':>5}  readings")
    for factor in (float(f) for f in args.factors.split(",")):
        default, plain, whole, readings = [], [], 0, Counter()
        for pixels, truth in photos:
            h, w = pixels.shape[:2]
            if args.zoom and args.crop_first:
                cw, ch = round(w / factor), round(h / factor)
                x0, y0 = (w - cw) // 2, (h - ch) // 2
                window, k = pixels[y0 : y0 + ch, x0 : x0 + cw], truth.cropped(x0, y0, cw, ch)
                big = cv2.resize(window, (w, h), interpolation=INTERPOLATIONS[args.interpolation])
                k = k.resized(w, h)
            else:
                size = (round(w * factor), round(h * factor))
                big = cv2.resize(pixels, size, interpolation=INTERPOLATIONS[args.interpolation])
                k = truth.resized(big.shape[1], big.shape[0])
                if args.zoom:  # back to the photo's size, centred
                    x0, y0 = (big.shape[1] - w) // 2, (big.shape[0] - h) // 2
                    big, k = np.ascontiguousarray(big[y0 : y0 + h, x0 : x0 + w]), k.cropped(x0, y0, w, h)
            result = cal.calibrate(big, use_exif=False)
            default.append(e_f(result.intrinsics, k))
            plain.append(e_f(cal.calibrate(big, use_exif=False, undo_resampling=False).intrinsics, k))
            whole += bool((result.evidence.get("reading") or {}).get("whole_photo"))
            trace = result.evidence.get("resampling") or {}
            readings[tuple(round(v, 2) for v in trace.get("scale", (1.0, 1.0)))] += 1
        d, p = float(np.mean(default)), float(np.mean(plain))
        common = ", ".join(f"{s[0]}x{s[1]}: {n}" for s, n in readings.most_common(3))
        print(f"{factor:6.2f}  {d:8.3f}  {p:8.3f}  {d / p:6.2f}  {whole / len(photos):5.2f}  {common}", flush=True)


if __name__ == "__main__":
    main()
