"""``wildcam pointcloud IMAGE --depth D -o cloud.ply``: back-project a depth map with the photo's K.

K is estimated from the photo (simple camera by default) unless ``--K`` gives it. A depth map of
another resolution is taken as a resize of the photo's frame and gets the exact K of that
resize. Arguments and inputs are checked before the network is loaded; the PLY is written
through a temporary file, so a failed run leaves no partial file.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from .common import EXIT_OK, EXIT_SOME_FAILED, EXIT_USAGE, add_model_options, emit_json, fail, parse_K, warn
from .restore import calibrate_or_fail

__all__ = ["add_parser"]

#: a depth map whose aspect ratio differs from the photo's by more than this (relative) is
#: reported as a non-uniform resize
ASPECT_WARNING = 0.01


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "pointcloud",
        help="back-project a depth map into a coloured point cloud (PLY)",
        description="Turn a depth map of the photo into a coloured point cloud in the camera frame (x right, "
        "y down, z forward, metres) with the photo's K, estimated from the photo unless --K gives it.",
    )
    p.add_argument("image", metavar="IMAGE", help="the photo (as displayed: EXIF orientation applied)")
    p.add_argument(
        "--depth",
        required=True,
        type=Path,
        metavar="D",
        help="depth map: 16-bit PNG (millimetres, see --depth-scale), .npy/.npz (metres; key 'depth' "
        "or the first array) or .exr (metres, if OpenCV can read it); 0/NaN/inf are skipped",
    )
    p.add_argument("-o", "--output", required=True, type=Path, metavar="PLY", help="binary little-endian PLY to write")
    p.add_argument(
        "--K", dest="K", metavar="FX,FY,CX,CY", help="known intrinsics of IMAGE in pixels (skips the calibration)"
    )
    p.add_argument(
        "--camera",
        choices=("auto", "simple", "full"),
        default="simple",
        help="camera model of the estimate: simple (default; fx = fy, centred principal point), full or auto",
    )
    p.add_argument(
        "--depth-scale",
        type=float,
        default=1000.0,
        help="PNG depth units per metre (default 1000: millimetres; TUM RGB-D: 5000)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_model_options(p, long_side=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..apps.pointcloud import DepthReadError, depth_camera, depth_to_points, read_depth, write_ply
    from ..camera import Intrinsics
    from ..io import ImageLoadError, load_image

    try:
        given_K = parse_K(args.K, "--K") if args.K else None
        if not (math.isfinite(args.depth_scale) and args.depth_scale > 0):
            raise ValueError(f"--depth-scale must be a positive number, got {args.depth_scale}")
        folder = args.output.parent if str(args.output.parent) else Path(".")
        if not folder.is_dir():
            raise ValueError(f"-o {args.output}: the folder {folder} does not exist")
        if args.output.is_dir():
            raise ValueError(f"-o {args.output}: is a directory")
    except ValueError as exc:
        return fail(str(exc), code=EXIT_USAGE)

    try:
        loaded = load_image(args.image)
        depth = read_depth(args.depth, png_scale=args.depth_scale)
    except (ImageLoadError, DepthReadError) as exc:
        return fail(str(exc), code=EXIT_SOME_FAILED)
    width, height = loaded.size
    hd, wd = depth.shape
    with np.errstate(invalid="ignore"):
        n_valid = int(np.count_nonzero(np.isfinite(depth) & (depth > 0)))
    if n_valid == 0:
        return fail(f"{args.depth}: the depth map has no valid (finite, positive) values", code=EXIT_SOME_FAILED)
    resized = (wd, hd) != (width, height)
    if resized and abs(math.log((wd / hd) / (width / height))) > ASPECT_WARNING:
        warn(
            f"{args.depth}: depth {wd}x{hd} and image {width}x{height} differ in aspect ratio; taking the depth as "
            "a non-uniform resize of the image"
        )

    if given_K is not None:
        try:
            intr = Intrinsics(*given_K, width, height)
        except ValueError as exc:
            return fail(f"--K: {exc}", code=EXIT_USAGE)
        source = "given"
    else:
        # "full" asks for the field's 4-DoF answer (the fused focal is simple-camera only)
        calibration = calibrate_or_fail(args, loaded, method="field" if args.camera == "full" else None)
        if isinstance(calibration, int):
            return calibration
        intr, source = calibration.intrinsics, f"estimated ({calibration.camera_model} camera)"

    scale_to = "image" if resized else None
    points, colours = depth_to_points(depth, intr, loaded.pixels, depth_scale_to=scale_to)
    try:
        write_ply(args.output, points, colours)
    except OSError as exc:
        return fail(f"{args.output}: cannot write the point cloud ({exc})", code=EXIT_SOME_FAILED)
    record = {
        "image": str(args.image),
        "depth": str(args.depth),
        "output": str(args.output),
        "points": len(points),
        "K": intr.to_dict(),
        "K_source": source,
        "depth_size": [wd, hd],
        "depth_K": depth_camera(intr, depth.shape, scale_to).to_dict(),
        "depth_resized": resized,
    }
    if args.json:
        emit_json(record)
    else:
        print(
            f"{args.image}: {len(points)} points -> {args.output} (K {source}: fx={intr.fx:.2f} fy={intr.fy:.2f} "
            f"cx={intr.cx:.2f} cy={intr.cy:.2f}; depth {wd}x{hd}{', resized from the image' if resized else ''})",
            flush=True,
        )
    return EXIT_OK
