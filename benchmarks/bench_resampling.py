"""How well the resampling trace finds the paper's edits, and how often it is fooled by genuine photos.

Run: ``python benchmarks/bench_resampling.py [--max-per-source 30]``.

For up to ``--max-per-source`` photos of every folder of ``../shared/data/calibrated`` except
``cubefaces`` (rendered from panoramas, so resampled by construction), at the stored resolution
and brought to a long side of 640 (``bench_restore.py``'s originals), per photo:

* genuine: whether :func:`wildcam.cues.resampling.detect_resampling` reports an enlargement
  (a false alarm), as stored and after a JPEG re-save;
* edited with the paper's protocol (each axis resized by ``U(1, 2)``, cropped back; seeded per
  photo): the share of photos with a detected trace, of axes enlarged by more than 1.03 that are
  detected, and of detected axes whose factor is within 2 % of the truth; also after a JPEG
  re-save at quality ``--quality`` (90; columns ``q``), which blurs the trace.

With ``--interpolations`` it measures instead how the trace depends on the interpolation of the
enlargement (OpenCV's and PIL's kernels; the same photos at a long side of 640, factors and crops
drawn per photo): the shares of photos found, of enlarged axes found, and of found axes whose
factor is within 2 % (a wrong factor misleads the calibration; a missed one only leaves the
photo to the other cues).

With ``--downscales`` it measures false alarms on genuine photos *shrunk* by common ratios
(0.9, 5/6 and 25/32 (1920 and 2048 px brought to 1600), 0.8, 0.75, 2/3, 0.6, 0.5; the same photos
at a long side of at most 640, then shrunk with OpenCV's area and bilinear and PIL's bicubic and
Lanczos kernels): the share of photos the trace reads as enlarged, per ratio and kernel, with the
exactness check (:func:`wildcam.cues.resampling_checks.column_exactness`) and, in the same run, without
it (``exact=False``, the trace before session 18). A shrink by ``p / q`` (lowest terms) repeats
its kernel's phases every ``p`` output pixels, the pattern an enlargement leaves, and small ``p``
(3 for 0.75 and 0.6, 4 for 0.8, 5 for 5/6, 9 for 0.9) shows it clearly.

No network, no timing assertions: the table is the measurement.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from wildcam.cues.resampling import detect_resampling
from wildcam.data.augment import random_resize_crop, resize_long_side
from wildcam.data.datasets import ImageRecord, load_shared_sources
from wildcam.io import jpeg_round_trip, load_image

REPO = Path(__file__).resolve().parents[1]
EXCLUDED = ("cubefaces",)


def measure(image: np.ndarray, truth: tuple[float, float]) -> dict[str, list[float]]:
    trace = detect_resampling(image)
    out: dict[str, list[float]] = {"photo_detected": [float(trace.detected)], "axis_detected": [], "axis_right": []}
    for axis, s in ((trace.x, truth[0]), (trace.y, truth[1])):
        if s > 1.03:
            out["axis_detected"].append(float(axis.detected))
        if axis.detected:
            out["axis_right"].append(float(abs(axis.factor / s - 1) < 0.02))
    return out


#: enlargements by interpolation kernel: ``(image, width, height) -> enlarged image``
INTERPOLATIONS = {
    "OpenCV bilinear": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_LINEAR),
    "OpenCV bicubic": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_CUBIC),
    "OpenCV Lanczos-4": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_LANCZOS4),
    "OpenCV area": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA),
    "OpenCV nearest": lambda im, w, h: cv2.resize(im, (w, h), interpolation=cv2.INTER_NEAREST),
    "PIL bilinear": lambda im, w, h: np.asarray(Image.fromarray(im).resize((w, h), Image.Resampling.BILINEAR)),
    "PIL bicubic": lambda im, w, h: np.asarray(Image.fromarray(im).resize((w, h), Image.Resampling.BICUBIC)),
    "PIL Lanczos": lambda im, w, h: np.asarray(Image.fromarray(im).resize((w, h), Image.Resampling.LANCZOS)),
}


def sampled_records(args: argparse.Namespace) -> Iterator[tuple[str, np.random.Generator, ImageRecord]]:
    """``(folder, generator, record)`` of up to ``--max-per-source`` evenly spaced photos of every
    folder but :data:`EXCLUDED`; each photo's generator is seeded by ``--seed`` and the photo."""
    for name, records in sorted(load_shared_sources(args.root).items()):
        folder = name.split("/")[0]
        if folder in EXCLUDED:
            continue
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            yield folder, np.random.default_rng([args.seed, index, len(name)]), records[index]


def by_interpolation(args: argparse.Namespace) -> None:
    """The ``--interpolations`` table (see the module docstring)."""
    start = time.perf_counter()
    cells: dict[str, dict[str, dict[str, list[float]]]] = {}
    for folder, rng, record in sampled_records(args):
        image, _, _ = resize_long_side(load_image(record.path).pixels, record.intr, min(640, max(record.intr.size)))
        h, w = image.shape[:2]
        sx, sy = rng.uniform(1.0, 2.0, 2)
        big_w, big_h = round(w * sx), round(h * sy)
        x0, y0 = int(rng.integers(0, big_w - w + 1)), int(rng.integers(0, big_h - h + 1))
        for kernel, enlarge in INTERPOLATIONS.items():
            edited = np.ascontiguousarray(enlarge(image, big_w, big_h)[y0 : y0 + h, x0 : x0 + w])
            cell = cells.setdefault(kernel, {}).setdefault(folder, {})
            for key, values in measure(edited, (big_w / w, big_h / h)).items():
                cell.setdefault(key, []).extend(values)
    print("edited at a long side of 640 (U(1, 2) per axis, cropped back), mean over sources")
    print(f"{'interpolation':18} | photos found | enlarged axes found | found axes within 2 %")
    for kernel, per_source in cells.items():
        photo = np.mean([np.mean(c["photo_detected"]) for c in per_source.values()])
        axes = np.mean([np.mean(c["axis_detected"]) for c in per_source.values() if c["axis_detected"]])
        rights = [np.mean(c["axis_right"]) for c in per_source.values() if c["axis_right"]]
        right = f"{np.mean(rights):21.2f}" if rights else f"{'-':>21}"
        print(f"{kernel:18} | {photo:12.2f} | {axes:19.2f} | {right}")
    print(f"{time.perf_counter() - start:.0f} s")


#: shrinks by kernel: ``(image, width, height) -> shrunk image``
SHRINKS = {
    "OpenCV area": INTERPOLATIONS["OpenCV area"],
    "OpenCV bilinear": INTERPOLATIONS["OpenCV bilinear"],
    "PIL bicubic": INTERPOLATIONS["PIL bicubic"],
    "PIL Lanczos": INTERPOLATIONS["PIL Lanczos"],
}
SHRINK_RATIOS = (0.9, 5 / 6, 0.8, 25 / 32, 0.75, 2 / 3, 0.6, 0.5)


def by_downscale(args: argparse.Namespace) -> None:
    """The ``--downscales`` table (see the module docstring)."""
    start = time.perf_counter()
    alarms: dict[tuple[float, str, bool], dict[str, list[float]]] = {}
    baseline: dict[bool, dict[str, list[float]]] = {}
    for folder, _, record in sampled_records(args):
        image, _, _ = resize_long_side(load_image(record.path).pixels, record.intr, min(640, max(record.intr.size)))
        h, w = image.shape[:2]
        for exact in (True, False):
            baseline.setdefault(exact, {}).setdefault(folder, []).append(
                float(detect_resampling(image, exact=exact).detected))
        for ratio in SHRINK_RATIOS:
            for kernel, shrink in SHRINKS.items():
                small = shrink(image, max(16, round(w * ratio)), max(16, round(h * ratio)))
                for exact in (True, False):
                    alarms.setdefault((ratio, kernel, exact), {}).setdefault(folder, []).append(
                        float(detect_resampling(small, exact=exact).detected))

    def share(per_folder: dict[str, list[float]]) -> float:
        return float(np.mean([np.mean(v) for v in per_folder.values()]))

    print("genuine photos at a long side of <= 640, shrunk by a ratio: share read as enlarged (false alarms), "
          "mean over sources; each cell: with the exactness check / without it")
    print(f"{'ratio':>6} | " + " | ".join(f"{k:>15}" for k in SHRINKS))
    print(f"{'1':>6} | " + " | ".join(f"{share(baseline[True]):6.3f} / {share(baseline[False]):5.3f}" for _ in SHRINKS)
          + "   (not shrunk)")
    for ratio in SHRINK_RATIOS:
        cells = [f"{share(alarms[(ratio, k, True)]):6.3f} / {share(alarms[(ratio, k, False)]):5.3f}" for k in SHRINKS]
        print(f"{ratio:6.3f} | " + " | ".join(cells))
    print(f"{time.perf_counter() - start:.0f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--max-per-source", type=int, default=30)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality of the re-saved copies (default 90)")
    parser.add_argument("--interpolations", action="store_true",
                        help="measure the paper's edits made with each interpolation kernel instead")
    parser.add_argument("--downscales", action="store_true",
                        help="measure false alarms on genuine photos shrunk by common ratios instead")
    args = parser.parse_args()
    if args.interpolations:
        by_interpolation(args)
        return
    if args.downscales:
        by_downscale(args)
        return
    start = time.perf_counter()
    table: dict[str, dict[str, dict[str, list[float]]]] = {}
    for folder, rng, record in sampled_records(args):
        pixels = load_image(record.path).pixels
        state = rng.bit_generator.state  # both resolutions get the same edit draws
        for res in ("stored", "640"):
            image, intr = pixels, record.intr
            if res == "640":
                image, intr, _ = resize_long_side(pixels, record.intr, min(640, max(record.intr.size)))
            rng.bit_generator.state = state
            edited, _, T = random_resize_crop(image, intr, rng, (1.0, 2.0))
            truth = (float(T[0, 0]), float(T[1, 1]))
            cells = table.setdefault(folder, {})
            for kind, im, t in (
                (f"genuine {res}", image, (1.0, 1.0)),
                (f"genuine {res} q", jpeg_round_trip(image, args.quality), (1.0, 1.0)),
                (f"edited {res}", edited, truth),
                (f"edited {res} q", jpeg_round_trip(edited, args.quality), truth),
            ):
                cell = cells.setdefault(kind, {})
                for key, values in measure(im, t).items():
                    cell.setdefault(key, []).extend(values)

    def share(values: list[float]) -> str:
        return f"{np.mean(values):5.2f}" if values else "   - "

    kinds = [f"{k} {r}{q}" for r in ("stored", "640") for k in ("genuine", "edited") for q in ("", " q")]
    print(f"{'source':22} | " + " | ".join(f"{k:>21}" for k in kinds))
    print(f"{'':22} | " + " | ".join(f"{'false alarms':>21}" if k.startswith("genuine") else
                                     f"{'photo  axes  right':>21}" for k in kinds))
    for folder, cells in table.items():
        parts = []
        for k in kinds:
            c = cells[k]
            if k.startswith("genuine"):
                parts.append(f"{share(c['photo_detected']):>21}")
            else:
                parts.append(f"{share(c['photo_detected'])} {share(c['axis_detected'])} {share(c['axis_right']):>9}")
        print(f"{folder[:22]:22} | " + " | ".join(parts))
    print("\nmean over sources:")
    for k in kinds:
        cells = [t[k] for t in table.values()]
        if k.startswith("genuine"):
            print(f"  {k:22} false alarms {np.mean([np.mean(c['photo_detected']) for c in cells]):.3f}")
        else:
            photo = np.mean([np.mean(c["photo_detected"]) for c in cells])
            axes = np.mean([np.mean(c["axis_detected"]) for c in cells if c["axis_detected"]])
            right = np.mean([np.mean(c["axis_right"]) for c in cells if c["axis_right"]])
            print(f"  {k:22} photos detected {photo:.3f}, enlarged axes detected {axes:.3f}, "
                  f"factor within 2 % {right:.3f}")
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
