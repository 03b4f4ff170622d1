"""Benchmark the vanishing-point focal estimator on the calibrated folders.

For each source folder of ``shared/data/calibrated`` beside the repository
(``chessboard_opencv`` is skipped: strongly distorted calibration targets) it prints, over
the images where the estimator's confidence is at least ``--min-confidence``:

* ``answered``: that fraction of the folder's images;
* ``e_f``: mean and median of ``max(|f - fx| / fx, |f - fy| / fy)``;
* ``f/fx``: the median of the signed ratio ``f_hat / fx``;
* ``fov60``: the mean e_f of the FoV-60-degree baseline (``f = 0.5 max(w, h) / tan 30``,
  centred) on the SAME answered images; then ``all`` and ``fov60`` again: the VP mean e_f
  (declined images left out) and the baseline's over every image;
* ``ms`` / ``cpu``: mean wall / process CPU time per image of
  :func:`estimate_from_vanishing_points` (loading not included) at the folder's resolution;
  a last line times 640x480 inputs. The machine may be shared: CPU time is the steadier figure.

After the table, a coverage table over all clean images: the share answered and the error at
several confidence thresholds.

Images whose manifest ``dist`` is non-zero are left out when the distortion moves a border
pixel by more than ``--max-dist`` of the long side, and reported on a separate row
``<folder> (dist)`` when it is smaller.

Run: ``python benchmarks/bench_vanishing.py [--root DIR] [--max-images N] [--min-confidence C]
[--only FOLDER ...] [--set OPTION=VALUE ...] [--verbose] [--dump per_image.csv]``
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps

from wildcam.cues.vanishing import estimate_from_vanishing_points
from wildcam.cues.vp_trust import confidence_for_trust, trust

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "calibrated"
SKIP = {"chessboard_opencv"}


@dataclass
class Row:
    name: str
    e_vp: list[float] = field(default_factory=list)
    e_fov: list[float] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)
    answered: list[bool] = field(default_factory=list)
    conf: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)


def load_rgb(path: Path) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB, EXIF orientation applied."""
    with Image.open(path) as im:
        return np.asarray(ImageOps.exif_transpose(im).convert("RGB"))


def distortion_shift(entry: dict) -> float:
    """Largest displacement (fraction of the long side) the manifest's ``dist`` causes on the
    image border; 0 without distortion."""
    dist = entry.get("dist")
    if not dist or not any(dist):
        return 0.0
    k = list(dist) + [0.0] * (5 - len(dist))
    k1, k2, p1, p2, k3 = k[:5]
    w, h = entry["width"], entry["height"]
    t = np.linspace(0.0, 1.0, 64)
    border = np.concatenate([
        np.stack([t * (w - 1), np.zeros_like(t)], 1), np.stack([t * (w - 1), np.full_like(t, h - 1)], 1),
        np.stack([np.zeros_like(t), t * (h - 1)], 1), np.stack([np.full_like(t, w - 1), t * (h - 1)], 1),
    ])
    x = (border[:, 0] - entry["cx"]) / entry["fx"]
    y = (border[:, 1] - entry["cy"]) / entry["fy"]
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2**2 + k3 * r2**3
    dx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    dy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return float(np.max(np.hypot(dx * entry["fx"], dy * entry["fy"])) / max(w, h))


def e_f(f: float, entry: dict) -> float:
    return max(abs(f - entry["fx"]) / entry["fx"], abs(f - entry["fy"]) / entry["fy"])


def run_folder(folder: Path, args: argparse.Namespace) -> list[Row]:
    images = json.loads((folder / "manifest.json").read_text()).get("images", {})
    names = sorted(images)
    if args.max_images and len(names) > args.max_images:
        names = [names[i] for i in np.linspace(0, len(names) - 1, args.max_images).round().astype(int)]
    rows = {"clean": Row(folder.name), "dist": Row(folder.name + " (dist)")}
    for name in names:
        entry = images[name]
        shift = distortion_shift(entry)
        if shift > args.max_dist:
            continue
        image = load_rgb(folder / name)
        if image.shape[:2] != (entry["height"], entry["width"]):
            print(f"  skip {name}: size {image.shape[1]}x{image.shape[0]} != manifest")
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        res = estimate_from_vanishing_points(image, seed=0, **args.options)
        ms, cpu_ms = 1000.0 * (time.perf_counter() - t0), 1000.0 * (time.process_time() - c0)
        w, h = entry["width"], entry["height"]
        f_fov = 0.5 * max(w, h) / math.tan(math.radians(30.0))
        row = rows["dist" if shift > 0 else "clean"]
        row.ms.append(ms)
        row.cpu_ms.append(cpu_ms)
        row.conf.append(res.confidence)
        row.answered.append(bool(res.intrinsics is not None and res.confidence >= args.min_confidence))
        row.e_vp.append(e_f(res.focal, entry) if res.intrinsics is not None else math.nan)
        row.e_fov.append(e_f(f_fov, entry))
        row.ratio.append(res.focal / entry["fx"] if res.intrinsics is not None else math.nan)
        if args.dump is not None:
            args.dump.write(f"{folder.name},{name},{res.confidence:.4f},{row.e_vp[-1]:.5f},{row.e_fov[-1]:.5f}\n")
        if args.verbose:
            print(f"  {name[-40:]:40s} f={res.focal:8.1f} fx={entry['fx']:8.1f} e={row.e_vp[-1]:.3f} "
                  f"conf={res.confidence:.2f} {_pp_note(res, entry)}{res.reason}")
            if res.confidence_terms:
                print("      " + " ".join(f"{k}={v:.3g}" for k, v in res.confidence_terms.items()))
    return [r for r in rows.values() if r.ms]


def _pp_note(res, entry: dict) -> str:
    cam, centred = res.intrinsics, res.intrinsics_centred
    if cam is None or centred is None or (cam.cx, cam.cy) == (centred.cx, centred.cy):
        return ""
    return (f"[free pp ({cam.cx:.0f}, {cam.cy:.0f}) vs true ({entry['cx']:.0f}, {entry['cy']:.0f}); "
            f"centred f={centred.fx:.1f}] ")


def fmt_row(r: Row) -> str:
    ans = np.array(r.answered)
    e_vp, e_fov, ratio = np.array(r.e_vp), np.array(r.e_fov), np.array(r.ratio)
    n, k = len(ans), int(ans.sum())
    if k:
        cells = (f"{np.mean(e_vp[ans]):6.3f} {np.median(e_vp[ans]):6.3f} {np.median(ratio[ans]):6.3f} "
                 f"{np.mean(e_fov[ans]):6.3f}")
    else:
        cells = f"{'-':>6s} {'-':>6s} {'-':>6s} {'-':>6s}"
    all_vp = np.nanmean(e_vp) if np.isfinite(e_vp).any() else math.nan
    return (f"{r.name:28s} {n:4d} {k / n:6.2f}  {cells} {all_vp:6.3f} {np.mean(e_fov):6.3f} "
            f"{np.mean(r.ms):6.1f} {np.mean(r.cpu_ms):6.1f}")


def coverage(r: Row) -> str:
    """Mean and median e_f of the VP estimate against the share answered, per threshold."""
    conf, e_vp, e_fov = np.array(r.conf), np.array(r.e_vp), np.array(r.e_fov)
    lines = ["confidence >=  (trust)   answered   mean e_f  median e_f  (fov60 mean e_f on them)"]
    for c in (0.05, 0.1, 0.3, 0.5, 0.7, 0.9):
        ans = (conf >= c) & np.isfinite(e_vp)
        if ans.any():
            lines.append(f"{c:12.2f}  ({trust(c):.2f})  {ans.mean():9.2f}  {np.mean(e_vp[ans]):9.3f}"
                         f"  {np.median(e_vp[ans]):10.3f}  ({np.mean(e_fov[ans]):.3f})")
    return "\n".join(lines)


def time_640(args: argparse.Namespace, folders: list[Path]) -> str:
    """Mean ms of the estimator on 640x480 resizes of a few images (warm)."""
    imgs = []
    for folder in folders:
        for name in sorted(json.loads((folder / "manifest.json").read_text()).get("images", {}))[:2]:
            with Image.open(folder / name) as im:
                imgs.append(np.asarray(ImageOps.exif_transpose(im).convert("RGB").resize((640, 480))))
    estimate_from_vanishing_points(imgs[0])  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    for im in imgs:
        estimate_from_vanishing_points(im)
    wall, cpu = (1000.0 * (clock() - start) / len(imgs) for clock, start in ((time.perf_counter, t0),
                                                                          (time.process_time, c0)))
    return f"640x480: {wall:.1f} ms wall, {cpu:.1f} ms CPU per image over {len(imgs)} images"


def _literal(text: str) -> object:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    ap.add_argument("--max-images", type=int, default=0, help="per folder, evenly spaced (0: all)")
    ap.add_argument("--min-confidence", type=float, default=0.5)
    ap.add_argument("--min-trust", type=float, default=None,
                    help="instead of --min-confidence: the confidence whose fitted trust (probability of "
                         "being right, wildcam.cues.vp_trust) is this")
    ap.add_argument("--max-dist", type=float, default=0.01, help="largest distortion shift kept (of long side)")
    ap.add_argument("--only", nargs="*", default=None, help="folder names to run")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--dump", type=argparse.FileType("w"), default=None,
                    help="write folder,image,confidence,e_f,e_f_fov60 per image to this CSV")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="override VanishingPointOptions fields, e.g. --set focal_sweep=0")
    args = ap.parse_args()
    args.options = {k: _literal(v) for k, v in (item.split("=", 1) for item in args.set)}
    if args.min_trust is not None:
        args.min_confidence = confidence_for_trust(args.min_trust)

    folders = [p for p in sorted(args.root.iterdir()) if (p / "manifest.json").exists() and p.name not in SKIP]
    if args.only:
        folders = [p for p in folders if p.name in args.only]
    header = (f"{'source':28s} {'n':>4s} {'answ':>6s}  {'e_f':>6s} {'med':>6s} {'f/fx':>6s} {'fov60':>6s} "
              f"{'all':>6s} {'fov60':>6s} {'ms':>6s} {'cpu':>6s}")
    print(f"confidence >= {args.min_confidence:.3f} (trust {trust(args.min_confidence):.2f}); "
          "columns 4-7 over answered images, 8-9 over all")
    print(header)
    print("-" * len(header))
    estimate_from_vanishing_points(np.zeros((480, 640), np.uint8))  # warm-up
    total = Row("ALL (no dist)")
    for folder in folders:
        for row in run_folder(folder, args):
            print(fmt_row(row), flush=True)
            if not row.name.endswith("(dist)"):
                for name in ("e_vp", "e_fov", "ratio", "answered", "conf", "ms", "cpu_ms"):
                    getattr(total, name).extend(getattr(row, name))
    if total.ms:
        print("-" * len(header))
        print(fmt_row(total))
        print(coverage(total))
    print(time_640(args, folders))


if __name__ == "__main__":
    main()
