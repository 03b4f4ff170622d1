"""``wildcam restore IMAGE``: detect a crop/resize from the photo's intrinsics and undo it.

With ``--original-K`` (or ``--exif``) the original camera is known (paper Case 1): the box where
the photo lies in the original frame is reported and ``-o`` writes the photo back onto the
original frame. Without it (Case 2) a genuine photo is assumed to have square pixels and a
centred principal point, and ``-o`` writes it onto the canvas that restores both.
Arguments and inputs are checked before the network is loaded.
"""

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path
from typing import Any

from ..apps.restore import ASPECT_TOL, CENTRE_TOL, SCALE_TOL, SHIFT_TOL
from .common import (
    EXIT_OK,
    EXIT_SOME_FAILED,
    EXIT_USAGE,
    add_model_options,
    check_image_output,
    emit_json,
    fail,
    parse_K,
)

__all__ = ["add_parser", "calibrate_or_fail", "parse_size"]


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "restore",
        help="detect and undo crops and resizes of a photo",
        description="Estimate the photo's intrinsics K' and compare them with the original camera's K "
        "(--original-K or --exif; Case 1: delta_K = K' K^-1) or, without one, with a simple camera (fx = fy, "
        "centred principal point; Case 2). Pixel coordinates follow OpenCV (pixel (0, 0) is the centre of the "
        "top-left pixel; a whole w x h frame is the box -0.5,-0.5,w-0.5,h-0.5).",
    )
    p.add_argument("image", metavar="IMAGE", help="the photo (as displayed: EXIF orientation applied)")
    known = p.add_mutually_exclusive_group()
    known.add_argument(
        "--original-K",
        metavar="FX,FY,CX,CY",
        help="intrinsics of the original, unedited photo in pixels (Case 1; write --original-K=... "
        "when a value is negative)",
    )
    known.add_argument(
        "--exif",
        action="store_true",
        help="take the original K from the photo's EXIF focal length (Case 1; the frame size is "
        "EXIF's PixelX/YDimension when present)",
    )
    p.add_argument(
        "--original-size",
        metavar="WxH",
        help="size of the original photo for --original-K (default: the photo's own size)",
    )
    p.add_argument(
        "--camera",
        choices=("auto", "simple", "full"),
        default="full",
        help="camera model of the estimate: full (default; 4-DoF, needed to see non-uniform resizes and "
        "off-centre crops), simple or auto",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-o", "--output", metavar="OUT", type=Path, help="write the restored image (PNG, JPEG, ...)")
    p.add_argument(
        "--save-vis",
        metavar="PNG",
        type=Path,
        help="write the restored image with the photo's outline drawn (Case 1: the box)",
    )
    p.add_argument(
        "--scale-tol", type=float, help=f"Case 1: largest |log scale| of a genuine photo (default {SCALE_TOL})"
    )
    p.add_argument(
        "--shift-tol",
        type=float,
        help=f"Case 1: largest crop offset of a genuine photo, fraction of the side (default {SHIFT_TOL})",
    )
    p.add_argument(
        "--aspect-tol", type=float, help=f"Case 2: largest |log(fx/fy)| of a genuine photo (default {ASPECT_TOL})"
    )
    p.add_argument(
        "--centre-tol",
        type=float,
        help=f"Case 2: largest principal-point offset of a genuine photo, e_b units (default {CENTRE_TOL})",
    )
    add_model_options(p)
    p.set_defaults(run=run)


# ---------------------------------------------------------------------------------------- parsing
def parse_size(text: str, option: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; ValueError says what is wrong."""
    parts = text.lower().replace(",", "x").split("x")
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise ValueError(f"{option} expects WIDTHxHEIGHT in pixels, e.g. 640x480, got {text!r}")
    width, height = int(parts[0]), int(parts[1])
    if width <= 0 or height <= 0:
        raise ValueError(f"{option}: the size must be positive, got {text!r}")
    return width, height


def _tolerances(args: argparse.Namespace, case: int) -> dict[str, float]:
    names = ("scale_tol", "shift_tol") if case == 1 else ("aspect_tol", "centre_tol")
    other = ("aspect_tol", "centre_tol") if case == 1 else ("scale_tol", "shift_tol")
    for name in other:
        if getattr(args, name) is not None:
            needs = "without" if case == 1 else "with"
            raise ValueError(f"--{name.replace('_', '-')} applies only {needs} --original-K/--exif")
    out = {}
    for name in names:
        value = getattr(args, name)
        if value is not None:
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"--{name.replace('_', '-')} must be a non-negative number, got {value}")
            out[name] = value
    return out


def _describe(image: str, record: dict[str, Any]) -> str:
    verdict = "edited" if record["edited"] else "no edit detected"
    why = f" ({'; '.join(record['reasons'])})" if record["reasons"] else ""
    text = f"{image}: {verdict}{why}; case {record['case']}"
    if not record["edited"] and record["resampling"].get("may_hide_trace"):
        text += (f" (a JPEG of quality {record['resampling']['jpeg_quality']}: a resize may have left no trace"
                 " at that compression)")
    if record["box"] is not None:
        x0, y0, x1, y1 = record["box"]
        o = record["original_K"]
        text += f"; box {x0:.1f},{y0:.1f},{x1:.1f},{y1:.1f} in the original {o['width']}x{o['height']}"
    w, h = record["restored_size"]
    text += f"; restored size {w}x{h}"
    if "restored_image" in record:
        text += f" -> {record['restored_image']}"
    return text


# ---------------------------------------------------------------------------------------- run
def run(args: argparse.Namespace) -> int:
    from ..apps.restore import draw_restoration, original_from_exif, restore_image, restore_photo
    from ..camera import Intrinsics
    from ..io import ImageLoadError, load_image
    from ..solvers import CalibrationError
    from ..visualize import save_image_atomic

    # arguments first, then the inputs, then the network
    try:
        original_K = parse_K(args.original_K, "--original-K") if args.original_K else None
        if args.original_size and original_K is None:
            raise ValueError("--original-size needs --original-K")
        original_size = parse_size(args.original_size, "--original-size") if args.original_size else None
        case = 1 if (original_K is not None or args.exif) else 2
        tolerances = _tolerances(args, case)
        check_image_output(args.output, "-o")
        check_image_output(args.save_vis, "--save-vis")
        if args.output is not None and args.save_vis is not None and args.output.resolve() == args.save_vis.resolve():
            raise ValueError("-o and --save-vis name the same file")
        if args.long_side is not None and not 32 <= args.long_side <= 4096:
            raise ValueError(f"--long-side must be within 32-4096, got {args.long_side}")
    except ValueError as exc:
        return fail(str(exc), code=EXIT_USAGE)

    path = Path(args.image)
    try:
        loaded = load_image(path)
    except ImageLoadError as exc:
        return fail(str(exc), code=EXIT_SOME_FAILED)
    original, source = None, None
    if original_K is not None:
        width, height = original_size or loaded.size
        try:
            original = Intrinsics(*original_K, width, height)
        except ValueError as exc:
            return fail(f"--original-K: {exc}", code=EXIT_USAGE)
        source = "given"
    elif args.exif:
        found = original_from_exif(loaded)
        if found is None:
            return fail(
                f"{path}: no usable focal length in EXIF (needs FocalLengthIn35mmFilm, or FocalLength with "
                "FocalPlaneXResolution); pass --original-K instead",
                code=EXIT_SOME_FAILED,
            )
        original, source = found.intrinsics, f"exif ({found.method})"

    calibrator = calibrator_or_fail(args)
    if isinstance(calibrator, int):
        return calibrator
    try:
        # the whole photo: bars around it are part of the edit that restore measures
        calibrate = functools.partial(calibrator.calibrate, trim_borders=False)
        restored = restore_photo(loaded, calibrate, original, camera=args.camera, seed=args.seed, **tolerances)
    except CalibrationError as exc:
        return fail(f"{loaded.path}: {exc}", code=EXIT_SOME_FAILED)
    result, calibration, trace = restored.result, restored.calibration, restored.trace
    record = {
        "image": str(path), **result.to_dict(), "original_K_source": source, "calibration": calibration.to_dict(),
        "resampling": trace.as_dict(loaded.jpeg_quality),
    }

    failed = False
    for target, key, make in (
        (args.output, "restored_image", restore_image),
        (args.save_vis, "vis_image", draw_restoration),
    ):
        if target is None:
            continue
        try:
            save_image_atomic(target, make(loaded.pixels, result))
            record[key] = str(target)
        except (OSError, ValueError) as exc:
            failed = True
            fail(f"{target}: cannot write the image ({exc})", code=EXIT_SOME_FAILED)
    if args.json:
        emit_json(record)
    else:
        print(_describe(str(path), record), flush=True)
    return EXIT_SOME_FAILED if failed else EXIT_OK


def calibrator_or_fail(args: argparse.Namespace) -> Any:
    """A :class:`~wildcam.calibrator.Calibrator` with ``args.weights``, ``.device``,
    ``.prior_fov`` (and ``.long_side`` if present), or an exit code after :func:`~wildcam.cli.common.fail`."""
    from ..calibrator import Calibrator
    from ..model.weights import WeightsError

    try:
        return Calibrator(args.weights, device=args.device, long_side=getattr(args, "long_side", None),
                          prior_fov=args.prior_fov)
    except (WeightsError, RuntimeError, ValueError) as exc:
        return fail(str(exc), code=EXIT_USAGE)


def calibrate_or_fail(args: argparse.Namespace, loaded: Any, *, method: str | None = None) -> Any:
    """The :class:`~wildcam.calibrator.Calibration` of a loaded photo with ``args.weights``,
    ``.device``, ``.camera``, ``.seed`` (and ``.long_side`` if present), or an exit code after
    :func:`~wildcam.cli.common.fail`. ``method`` is passed on to
    :meth:`~wildcam.calibrator.Calibrator.calibrate` when given."""
    from ..solvers import CalibrationError

    calibrator = calibrator_or_fail(args)
    if isinstance(calibrator, int):
        return calibrator
    try:
        extra: dict[str, Any] = {} if method is None else {"method": method}
        return calibrator.calibrate(loaded, args.camera, seed=args.seed, **extra)
    except CalibrationError as exc:
        return fail(f"{loaded.path}: {exc}", code=EXIT_SOME_FAILED)
