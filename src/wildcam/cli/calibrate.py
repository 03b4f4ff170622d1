"""``wildcam calibrate IMAGE...``: intrinsics of each photo, one line (or JSON object) each."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any

from .common import (
    EXIT_OK,
    EXIT_SOME_FAILED,
    add_model_options,
    check_image_output,
    check_text_output,
    emit_json,
    fail,
    warn,
)

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="estimate fx, fy, cx, cy of photos",
        description="Estimate the intrinsics of each photo from its content. K is reported for the image as "
        "displayed (EXIF orientation applied).",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE",
                   help="photo files (JPEG, PNG, HEIC, ...), or folders: the photos directly inside one, by name "
                   "(with --shared, its videos too)")
    p.add_argument(
        "--camera",
        choices=("auto", "simple", "full"),
        default="auto",
        help="simple: fx = fy and centred principal point (1-DoF); full: 4-DoF; auto (default): decided from the field",
    )
    p.add_argument(
        "--method",
        choices=("fused", "field", "vp"),
        default="fused",
        help="fused (default): learned field + vanishing points + EXIF focal (when present) + a FoV prior; "
        "field: the learned field alone; vp: vanishing points alone",
    )
    p.add_argument(
        "--exif",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="use the EXIF focal length, when the photo has one, as evidence and report whether the "
        "content agrees with it (default; --no-exif ignores EXIF)",
    )
    p.add_argument(
        "--resampling",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="look for the periodic trace an enlargement (resize up) leaves and, when found, calibrate the "
        "shrunk-back photo and map K back (fused method, camera auto/full; default; --no-resampling ignores it)",
    )
    p.add_argument(
        "--trim-borders",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="calibrate a letterboxed or pillarboxed photo (uniform bars of one colour on two opposite edges) "
        "from its content and shift K by the bars (default; never for a photo whose EXIF describes its frame; "
        "--no-trim-borders calibrates the whole image)",
    )
    p.add_argument(
        "--shared",
        action="store_true",
        help="the images are frames of one camera: calibrate them jointly (pooled field); a video file "
        "(MP4, MOV, AVI, MKV, WebM) gives --frames frames spread over it",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        metavar="N",
        help="with --shared: frames decoded from each video, evenly spread (default 16)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object per image")
    p.add_argument(
        "--save-field",
        metavar="PNG",
        type=Path,
        help="draw the predicted incidence field over the image (several images: the image name is "
        "appended to the file name)",
    )
    p.add_argument(
        "--colmap",
        metavar="TXT",
        type=Path,
        help="also write the cameras as a COLMAP cameras.txt (one camera per photo, in the order given, "
        "its file name in a comment; with --shared one camera; principal points in COLMAP's convention, "
        "+0.5); written once all photos are done, and only if one was calibrated",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        help="worker processes for decoding, the cues and the solvers (0, default: none); the network runs "
        "in this process, on --device",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=1,
        help="photos per network pass (default 1; larger batches are faster on a GPU and change K only "
        "in the last digits)",
    )
    add_model_options(p)
    p.set_defaults(run=run)


def field_path(template: Path, image: Path, many: bool) -> Path:
    """Where ``--save-field`` writes the drawing of ``image``."""
    if not many:
        return template
    suffix = template.suffix or ".png"
    return template.with_name(f"{template.stem}_{image.stem}{suffix}")


def _describe(record: dict[str, Any]) -> str:
    bars = record.get("evidence", {}).get("borders")
    trimmed = f", bars of {bars['left']}/{bars['top']} px trimmed" if bars else ""
    return (
        f"{record['image']}: fx={record['fx']:.2f} fy={record['fy']:.2f} cx={record['cx']:.2f} cy={record['cy']:.2f} "
        f"({record['width']}x{record['height']}, {record['camera']} camera, FoV {record['fov_x']:.1f}x"
        f"{record['fov_y']:.1f} deg, {_confidence(record)}{trimmed})"
    )


#: the share of held-out photos whose focal error ``|log(f_hat / f)|`` is under their
#: ``focal_sigma`` (``benchmarks/bench_uncertainty.py``: 87 genuine photos of 7 folders, simple
#: camera, and the same with ``auto``; per folder 0.58-1.00, the least on KITTI's 82-degree
#: camera). ``focal_sigma`` ranks the errors (Spearman +0.53) but is wider than a normal one-sigma
#: (0.68): the errors are heavy-tailed, 68 % of them under 0.32 of it and 95 % under 1.43 of it.
HELD_OUT_WITHIN_SIGMA = 0.90


def _confidence(record: dict[str, Any]) -> str:
    """The answer's confidence for the text line: the focal's spread ``focal_sigma`` in per cent,
    with the share of held-out photos whose error it holds (:data:`HELD_OUT_WITHIN_SIGMA`), or the
    field's inlier ratio when there is no sigma (``--method field``)."""
    sigma = record.get("focal_sigma")
    if isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0:
        return f"focal +-{100.0 * math.expm1(sigma):.0f} % ({HELD_OUT_WITHIN_SIGMA:.0%} of held-out errors are smaller)"
    return f"field inliers {record['inlier_ratio']:.2f}"


#: what a folder given as IMAGE contributes, by suffix (other files in it are left alone)
PHOTO_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp", ".bmp", ".heic", ".heif", ".avif"})
VIDEO_SUFFIXES = frozenset({".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm"})


def expand_folders(names: list[str], *, videos: bool = False) -> tuple[list[str], list[str]]:
    """``(files, errors)``: ``names`` with each folder replaced by the photos directly inside it
    (by suffix, :data:`PHOTO_SUFFIXES`, and :data:`VIDEO_SUFFIXES` with ``videos``; sorted by
    name; hidden files left out). A folder with none gives an error line instead."""
    files, errors = [], []
    wanted = PHOTO_SUFFIXES | (VIDEO_SUFFIXES if videos else frozenset())
    for name in names:
        folder = Path(name)
        if not folder.is_dir():
            files.append(name)
            continue
        found = sorted(str(f) for f in folder.iterdir()
                       if f.is_file() and not f.name.startswith(".") and f.suffix.lower() in wanted)
        if found:
            files.extend(found)
        else:
            errors.append(f"{folder}: the folder holds no photo ({', '.join(sorted(wanted))})")
    return files, errors


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..calibrator import Calibrator
    from ..io import load_image
    from ..model.weights import WeightsError
    from ..pipeline import calibrate_many
    from ..visualize import draw_field, save_image_atomic

    if args.long_side is not None and not 32 <= args.long_side <= 4096:
        return fail(f"--long-side must be within 32-4096, got {args.long_side}")
    if args.frames is not None and (not args.shared or args.frames < 1):
        return fail(f"--frames needs --shared and at least 1 frame, got {args.frames}"
                    + ("" if args.shared else " without --shared"))
    try:  # before any work: an output that cannot be written fails now, not after the network ran
        check_image_output(args.save_field, "--save-field")
        check_text_output(args.colmap, "--colmap")
    except ValueError as exc:
        return fail(str(exc))
    args.images, folder_errors = expand_folders(args.images, videos=args.shared)
    for message in folder_errors:
        fail(message, code=EXIT_SOME_FAILED)
    if not args.images:  # before the model loads: nothing to calibrate
        return EXIT_SOME_FAILED
    try:
        calibrator = Calibrator(args.weights, device=args.device, long_side=args.long_side, prior_fov=args.prior_fov)
    except (WeightsError, RuntimeError, ValueError) as exc:
        return fail(str(exc))

    if args.shared:
        code = _run_shared(args, calibrator)
        return EXIT_SOME_FAILED if folder_errors else code
    if args.workers < 0 or args.batch_size < 1:
        return fail(f"--workers must be >= 0 and --batch-size >= 1, got {args.workers} and {args.batch_size}")
    cpus = os.cpu_count() or 1
    if args.workers > cpus:
        warn(f"--workers {args.workers} is more than this machine's {cpus} CPUs: using {cpus}")
        args.workers = cpus
    failed = len(folder_errors)
    many = len(args.images) > 1
    cameras: list[tuple[Any, str]] = []  # for --colmap: (intrinsics, image name) of each photo done
    outcomes = calibrate_many(
        args.images, calibrator, args.camera, method=args.method, use_exif=args.exif, seed=args.seed,
        undo_resampling=args.resampling, trim_borders=args.trim_borders, batch_size=args.batch_size,
        workers=args.workers,
    )
    for outcome in outcomes:
        path = Path(args.images[outcome.index])
        result = outcome.result
        if result is None:
            failed += 1
            fail(str(outcome.error), code=EXIT_SOME_FAILED)
            continue
        record = {
            "image": str(path),
            **result.to_dict(),
            "k_for": "displayed image (EXIF orientation applied)",
            "exif_orientation": outcome.orientation,
        }
        if args.exif and args.method != "field":
            record["exif_check"] = exif_agreement(result)
        if args.colmap is not None:
            cameras.append((result.intrinsics, str(path)))
            record["colmap_camera_id"] = len(cameras)
        if args.save_field is not None and result.field is None:
            why = (result.evidence or {}).get("field", {}).get("reason") or f"--method {args.method} predicts none"
            warn(f"{path}: no field to draw for --save-field ({why})")
        elif args.save_field is not None:
            target = field_path(args.save_field, path, many)
            try:
                item = load_image(path, reduce_large_jpeg=True)  # the workers keep no pixels; decoding again is cheap
                to_pixels = np.linalg.inv(item.to_file())  # K and the field's cells are the file's
                drawing = draw_field(item.pixels, result.field, to_pixels @ result.cell_to_pixel,
                                     estimate=result.intrinsics.transformed(to_pixels, *item.size))
                save_image_atomic(target, drawing)
                record["field_image"] = str(target)
            except (OSError, ValueError) as exc:
                failed += 1
                fail(f"{target}: cannot write the field drawing ({exc})", code=EXIT_SOME_FAILED)
        if args.json:
            emit_json(record)
        else:
            print(_describe(record), flush=True)
    if not write_colmap(args.colmap, cameras):
        failed += 1
    return EXIT_SOME_FAILED if failed else EXIT_OK


def write_colmap(path: Path | None, cameras: list[tuple[Any, str]]) -> bool:
    """Write ``--colmap``'s cameras.txt (:func:`~wildcam.camera.colmap_cameras_text`) in one
    piece; nothing when ``path`` is None or no photo was calibrated (an existing file is kept).
    False, after an error line, when it cannot be written."""
    from ..camera import colmap_cameras_text
    from ..io import write_bytes_atomic

    if path is None:
        return True
    if not cameras:
        warn(f"--colmap {path}: no photo was calibrated, nothing written")
        return True
    try:
        write_bytes_atomic(path, colmap_cameras_text(cameras).encode())
    except OSError as exc:
        fail(f"--colmap {path}: cannot write the cameras ({exc})", code=EXIT_SOME_FAILED)
        return False
    return True


def exif_agreement(result: Any) -> dict[str, Any]:
    """Does the image content agree with its EXIF focal? The fusion rejects the EXIF focal when
    the other evidence makes it more likely wrong than right (:mod:`wildcam.fusion`); a rejected
    one suggests an edit (crop or resize) or wrong metadata: the paper's "broader impact" use.
    Measured (``benchmarks/bench_exif.py``), the focal check alone is weak: the learned field
    cannot tell a zoomed-in photo from a genuine narrow one. A photo whose resampling trace shows
    an enlargement (``resampled``) does not agree either: its pixels are not the camera's any
    more (the EXIF focal was then used for the shrunk-back photo, and the log ratio compares it
    with that photo's focal)."""
    evidence = result.evidence or {}
    exif = evidence.get("exif")
    if not exif:
        return {"available": False}
    trace = evidence.get("resampling") or {}
    resampled = bool(trace.get("detected"))
    k = result.intrinsics
    focal = math.sqrt(k.fx * k.fy / (trace["scale"][0] * trace["scale"][1])) if resampled else k.fx
    return {
        "available": True,
        "agrees": bool(exif.get("used")) and not resampled,
        "resampled": resampled,
        "log_ratio_to_estimate": math.log(exif["focal"] / focal),
    }


def _run_shared(args: argparse.Namespace, calibrator: Any) -> int:
    from ..content import check_image_size
    from ..io import ImageLoadError, is_video, load_image
    from ..solvers import CalibrationError
    from ..video import DEFAULT_FRAMES, video_frames

    frames = DEFAULT_FRAMES if args.frames is None else args.frames
    loaded, failed = [], 0
    for name in args.images:
        try:
            if Path(name).is_file() and is_video(name):
                loaded.extend(check_image_size(frame) for frame in video_frames(name, frames))
            else:
                loaded.append(check_image_size(load_image(name, reduce_large_jpeg=True)))
        except (ImageLoadError, OSError) as exc:
            failed += 1
            fail(str(exc) if isinstance(exc, ImageLoadError) else f"{name}: cannot read the file ({exc})",
                 code=EXIT_SOME_FAILED)
    if not loaded:
        return fail("no readable image to calibrate", code=EXIT_SOME_FAILED)
    try:
        result = calibrator.calibrate_shared(loaded, args.camera, method=args.method, seed=args.seed,
                                             trim_borders=args.trim_borders)
    except (ValueError, CalibrationError) as exc:
        return fail(f"shared calibration failed: {exc}", code=EXIT_SOME_FAILED)
    record = {
        "images": [str(item.path) for item in loaded],
        "frames": len(loaded),
        **result.to_dict(),
        "k_for": "displayed images (EXIF orientation applied)",
    }
    if args.colmap is not None:
        record["colmap_camera_id"] = 1
    if args.json:
        emit_json(record)
    else:
        print(_describe({**record, "image": f"{len(loaded)} frames"}), flush=True)
    if args.colmap is not None:
        names = ", ".join(str(item.path) for item in loaded)
        if not write_colmap(args.colmap, [(result.intrinsics, f"shared by {len(loaded)} frames: {names}")]):
            failed += 1
    return EXIT_SOME_FAILED if failed else EXIT_OK
