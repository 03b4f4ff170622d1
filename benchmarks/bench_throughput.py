"""Throughput of calibrating many photos: one at a time against :func:`wildcam.pipeline.calibrate_many`.

Run: ``python benchmarks/bench_throughput.py [--photos 48] [--workers 2] [--batch-size 8] [--repeat 1] [--device cpu]``.

The photos are real ones from ``../shared/data/calibrated`` (a few per folder), brought to
640x480 (scaled to cover, centre-cropped) and saved as JPEG (quality 95) in a temporary folder,
so that decoding is part of the time, as in ``wildcam calibrate``. For the fused method (the
default) and the field alone it times, in one run on one machine:

* ``one by one``: :meth:`Calibrator.calibrate` per file, in this process (``wildcam calibrate``'s
  default, ``--workers 0 --batch-size 1``);
* ``pipeline``: ``calibrate_many`` with ``--workers`` worker processes and network batches of
  ``--batch-size`` (``wildcam calibrate --workers W --batch-size B``) over the photos
  ``--repeat`` times in turn, worker start-up included; the start-up alone (one photo through a
  fresh pool) is printed too, and ``steady`` is the pipeline's rate with it taken off, since a
  long job pays it once. A few dozen photos are too few for a GPU host: 74 photos at 200 per
  second take 0.4 s, against seconds of start-up, so the device script repeats them.

and prints photos per second, their ratio, and the largest relative difference of fx between
the two (network batches change float rounding, so K may differ in the last digits). With
``--device cuda`` the network runs on the GPU (the issue's batched-throughput figure is for an
H100); ``torch`` and OpenCV use ``--threads`` threads in this process.

With ``--stages`` it prints instead where one photo's CPU time goes, photo by photo, torch and OpenCV on one thread
(:func:`stage_times`): decoding, the network, the resampling trace, the vanishing points, the
field's solve, the chromatic centre, and for photos with a trace the crop's lines and placement
and the check for a whole photo enlarged; then the rest. The profiler slows Python code more than
the network, so the CPU left outside the network is measured without it, by replaying the
network's recorded answers (:func:`stage_times`). Some of these 640x480 copies are
enlarged from their folder's photos (a KITTI frame is scaled by 1.28 to cover 480 rows), so they
carry a trace, as edited photos do; the CPU outside the network is printed for those and for the
others apart, and ``--no-enlarge`` leaves them out (every photo is then a genuine one shrunk).
What is not the network stays on the CPU when the network runs on a GPU, so it bounds what a
host of ``C`` cores can feed the GPU: about ``C / (CPU seconds per photo outside the network)``
photos per second.

No timing assertions anywhere: the table is the measurement.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.calibrator import Calibrator
from wildcam.data.datasets import load_shared_sources
from wildcam.io import load_image
from wildcam.pipeline import calibrate_many

REPO = Path(__file__).resolve().parents[1]
SIZE = (640, 480)


def make_photos(root: Path, count: int, folder: Path, *, enlarge: bool = True) -> list[Path]:
    """``count`` real photos at 640x480 as JPEG files in ``folder``, taken round-robin from the
    undistorted calibrated folders (cube faces left out: they are renders); fewer when the folders
    hold fewer. ``enlarge=False`` leaves out the photos that would have to be enlarged to cover
    640x480 (a KITTI frame's 376 rows), whose copies carry an enlargement's trace as edited
    photos do: the rest are genuine photos shrunk."""
    sources = {name: recs for name, recs in sorted(load_shared_sources(root).items()) if "cubefaces" not in name}
    queues = [[r for r in recs if enlarge or (r.intr.width >= SIZE[0] and r.intr.height >= SIZE[1])]
              for recs in sources.values()]
    queues = [records for records in queues if records]
    rounds = max((len(records) for records in queues), default=0)
    paths: list[Path] = []
    round_index = 0
    while len(paths) < count and round_index < rounds:
        for records in queues:
            if round_index < len(records) and len(paths) < count:
                pixels = load_image(records[round_index].path).pixels
                paths.append(_save_640x480(pixels, folder / f"photo_{len(paths):04d}.jpg"))
        round_index += 1
    return paths


def _save_640x480(pixels: np.ndarray, path: Path) -> Path:
    h, w = pixels.shape[:2]
    scale = max(SIZE[0] / w, SIZE[1] / h)
    resized = cv2.resize(pixels, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    y0, x0 = (resized.shape[0] - SIZE[1]) // 2, (resized.shape[1] - SIZE[0]) // 2
    crop = resized[y0 : y0 + SIZE[1], x0 : x0 + SIZE[0]]
    cv2.imwrite(str(path), cv2.cvtColor(crop, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    return path


def one_by_one(calibrator: Calibrator, paths: list[Path], method: str) -> tuple[float, list[float]]:
    start = time.perf_counter()
    fx = [calibrator.calibrate(path, method=method).intrinsics.fx for path in paths]
    return time.perf_counter() - start, fx


def pipelined(
    calibrator: Calibrator, paths: list[Path], method: str, workers: int, batch_size: int
) -> tuple[float, list[float]]:
    """``(seconds, fx per photo)`` of one ``calibrate_many`` run, worker start-up included."""
    start = time.perf_counter()
    fx: list[float] = []
    for outcome in calibrate_many(paths, calibrator, method=method, workers=workers, batch_size=batch_size):
        if outcome.result is None:
            raise RuntimeError(outcome.error)
        fx.append(outcome.result.intrinsics.fx)
    return time.perf_counter() - start, fx


def start_up(calibrator: Calibrator, path: Path, workers: int) -> float:
    """Seconds ``calibrate_many`` takes for one photo with ``workers`` workers: mostly spawning
    them and importing wildcam there, which a long job pays once."""
    start = time.perf_counter()
    for _ in calibrate_many([path], calibrator, method="field", workers=workers, batch_size=1):
        pass
    return time.perf_counter() - start


#: the stages :func:`stage_times` reports: ``(label, module file, function name)``; none calls another
STAGES = (
    ("decode", "wildcam/io.py", "load_image"),
    ("network", "wildcam/calibrator.py", "_network_rays"),
    ("resampling trace", "wildcam/cues/resampling.py", "detect_resampling"),
    ("vanishing points", "wildcam/cues/vanishing.py", "estimate_from_vanishing_points"),
    ("field solve", "wildcam/field_calibration.py", "solve_field"),
    ("chromatic centre", "wildcam/cues/chromatic.py", "chromatic_centre"),
    ("crop lines", "wildcam/cues/crop_position.py", "crop_lines"),
    ("crop placement", "wildcam/crop_placement.py", "crop_principal_point"),
    ("whole-photo check", "wildcam/enlargement.py", "whole_photo_reading"),
)


def stage_times(
    calibrator: Calibrator, paths: list[Path], method: str
) -> tuple[dict[str, float], float, float, dict[bool, list[float]]]:
    """``({stage: CPU ms per photo}, CPU ms per photo, CPU ms per photo outside the network,
    {traced: [CPU ms outside the network of each such photo]})`` of :meth:`Calibrator.calibrate`
    on each of ``paths``; ``traced``: whether the photo's resampling trace showed an enlargement.

    The stages are the profiler's cumulative times of the functions in :data:`STAGES` (``"rest"``:
    the remainder of the profiled total). The profiler slows Python code more than the network, so
    the totals are measured without it: one pass records what the network returns, and a
    second pass replays those answers in the same order instead of running it, so that everything
    else runs as before and costs what it costs."""
    calibrator.calibrate(paths[0], method=method)  # warm-up
    answers: list[np.ndarray] = []
    network_rays = calibrator._network_rays

    def recorded(batch: torch.Tensor, valid_sizes: list[tuple[int, int]]) -> np.ndarray:
        answers.append(network_rays(batch, valid_sizes))
        return answers[-1]

    try:
        calibrator._network_rays = recorded  # type: ignore[method-assign]
        start = time.process_time()
        for path in paths:
            calibrator.calibrate(path, method=method)
        plain = (time.process_time() - start) / len(paths) * 1e3
        replay = iter(answers)
        calibrator._network_rays = lambda batch, valid_sizes: next(replay)  # type: ignore[method-assign]
        by_trace: dict[bool, list[float]] = {False: [], True: []}
        for path in paths:
            start = time.process_time()
            result = calibrator.calibrate(path, method=method)
            traced = bool((result.evidence or {}).get("resampling", {}).get("detected"))
            by_trace[traced].append((time.process_time() - start) * 1e3)
        outside = sum(map(sum, by_trace.values())) / len(paths)
    finally:
        del calibrator._network_rays  # the class's own again
    profile = cProfile.Profile(timer=time.process_time)
    profile.enable()
    for path in paths:
        calibrator.calibrate(path, method=method)
    profile.disable()
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    cumulative: dict[str, float] = {}
    total = 0.0
    for (filename, _, name), (_, _, _, cum, _) in stats.items():
        if filename.endswith("wildcam/calibrator.py") and name == "calibrate":
            total = cum
        for label, file, function in STAGES:
            if filename.endswith(file) and name == function:
                cumulative[label] = cumulative.get(label, 0.0) + cum
    per_photo = {label: cumulative.get(label, 0.0) / len(paths) * 1e3 for label, _, _ in STAGES}
    per_photo["rest"] = total / len(paths) * 1e3 - sum(per_photo.values())
    return per_photo, plain, outside, by_trace


def print_stages(calibrator: Calibrator, paths: list[Path], methods: list[str]) -> None:
    cores = os.cpu_count() or 1
    for method in methods:
        per_photo, plain, outside, by_trace = stage_times(calibrator, paths, method)
        profiled = sum(per_photo.values())
        print(f"{method}: {plain:.1f} ms CPU per photo ({profiled:.1f} ms profiled), torch and OpenCV on one thread")
        for label, ms in per_photo.items():
            print(f"  {label:18s} {ms:7.1f} ms  {ms / profiled:6.1%}")
        print(f"  outside the network (its answers replayed): {outside:.1f} ms, at most {1e3 / outside:.1f} "
              f"photos/s per core, {cores * 1e3 / outside:.0f} on this machine's {cores} cores, "
              f"{16e3 / outside:.0f} on 16")
        for traced, times in sorted(by_trace.items()):
            if times:
                kind = "with an enlargement's trace" if traced else "without a trace"
                mean, median = np.mean(times), np.median(times)
                print(f"    {len(times):3d} photos {kind}: {mean:.1f} ms each (median {median:.1f})")
        print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "calibrated")
    parser.add_argument("--photos", type=int, default=48)
    parser.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2) - 1))
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=2, help="torch and OpenCV threads in this process")
    parser.add_argument("--methods", default="fused,field")
    parser.add_argument("--stages", action="store_true",
                        help="print where one photo's CPU time goes (one thread) instead")
    parser.add_argument("--repeat", type=int, default=1,
                        help="the pipeline calibrates the photos this many times in turn (one by one: once)")
    parser.add_argument("--no-enlarge", action="store_true",
                        help="leave out the photos that would be enlarged to 640x480 (their copies read as edited)")
    args = parser.parse_args()
    threads = 1 if args.stages else args.threads
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)

    calibrator = Calibrator(device=args.device)
    device = torch.cuda.get_device_name(0) if args.device.startswith("cuda") else f"CPU ({os.cpu_count()} cores)"
    kind = ", none enlarged to it" if args.no_enlarge else ""
    with tempfile.TemporaryDirectory() as tmp:
        paths = make_photos(args.root, args.photos, Path(tmp), enlarge=not args.no_enlarge)
        header = f"{len(paths)} photos at 640x480{kind} (JPEG q95); network on {args.device}: {device}"
        if args.stages:
            print(f"{header}\n")
            print_stages(calibrator, paths, args.methods.split(","))
            return
        repeat = max(1, args.repeat)
        print(f"{header}; {args.threads} threads here; pipeline: {args.workers} workers, "
              f"batches of {args.batch_size}, the photos {repeat} times ({repeat * len(paths)} calibrations)\n")
        overhead = start_up(calibrator, paths[0], args.workers)
        print(f"pipeline start-up (one photo, fresh workers): {overhead:.1f} s\n")
        columns = ("one by one", "pipeline", "steady")
        print(f"{'method':8s} " + " ".join(f"{c:>12s}" for c in columns) + f" {'ratio':>7s} {'max |dfx|/fx':>13s}")
        for method in args.methods.split(","):
            calibrator.calibrate(paths[0], method=method)  # warm-up: first-call allocations
            seconds_one, fx_one = one_by_one(calibrator, paths, method)
            seconds_pipe, fx_pipe = pipelined(calibrator, paths * repeat, method, args.workers, args.batch_size)
            rate_one, rate_pipe = len(paths) / seconds_one, repeat * len(paths) / seconds_pipe
            steady = repeat * len(paths) / max(seconds_pipe - overhead, 1e-9)
            diff = max(abs(a - b) / a for a, b in zip(fx_one * repeat, fx_pipe, strict=True))
            rates = " ".join(f"{rate:8.1f} p/s" for rate in (rate_one, rate_pipe, steady))
            print(f"{method:8s} {rates} {rate_pipe / rate_one:6.2f}x {diff:13.2e}")


if __name__ == "__main__":
    main()
