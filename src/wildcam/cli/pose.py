"""``wildcam pose IMG1 IMG2``: relative camera pose of two photos from unknown cameras.

Each image is calibrated on its own (its own camera; 1-DoF by default) unless its K is given
or both come from one camera (``--same-camera``, or EXIF naming one camera and focal length),
SIFT features are matched, two cameras' estimated
focal lengths are refined with the matches (:func:`wildcam.apps.focal_refinement.refine_focals`:
the fundamental matrix constrains them, each calibration is the prior; ``--no-refine`` skips it;
one camera's combined K is kept), and the essential matrix on K-normalised points gives ``R``
and a unit ``t`` with ``x_cam2 = R @ x_cam1 + t``. The steps are
:func:`wildcam.apps.uncalibrated_pose.uncalibrated_pose`; this module parses and prints.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from .common import EXIT_OK, EXIT_SOME_FAILED, EXIT_USAGE, add_model_options, emit_json, fail, parse_K, warn

__all__ = ["add_parser"]


class _NoCalibrator(Exception):
    """The network could not be loaded (the message says why and what to do)."""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "pose",
        help="relative pose (R, t) of two photos, calibrating each one",
        description="Estimate the rotation R and unit translation t of the second photo's camera with respect to "
        "the first (x_cam2 = R x_cam1 + t). Each photo is calibrated on its own unless its K is given; K is for "
        "the image as displayed (EXIF orientation applied).",
    )
    p.add_argument("image1", metavar="IMG1", help="first photo")
    p.add_argument("image2", metavar="IMG2", help="second photo")
    p.add_argument("--K1", metavar="FX,FY,CX,CY", help="known intrinsics of IMG1 in pixels (skips its calibration)")
    p.add_argument("--K2", metavar="FX,FY,CX,CY", help="known intrinsics of IMG2 in pixels (skips its calibration)")
    p.add_argument(
        "--camera",
        choices=("simple", "full", "auto"),
        default="simple",
        help="camera model for the calibration: simple (default; fx = fy, centred principal point), "
        "full (4-DoF; for photos cropped off-centre) or auto",
    )
    p.add_argument(
        "--same-camera",
        action="store_true",
        help="both photos come from one camera at one size: use one K for both (the given one, or the "
        "two estimates combined); far more robust when true, since a focal mismatch between the views "
        "biases t. Without it, two photos of one size whose EXIF names one camera, focal length and "
        "digital zoom are treated so too",
    )
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="keep the per-image focal lengths instead of refining them with the matches (the fundamental "
        "matrix constrains both focals; each calibration's confidence weighs its estimate)",
    )
    p.add_argument("--matcher", choices=("sift",), default="sift", help="feature matcher (default: sift)")
    p.add_argument(
        "--max-side",
        type=int,
        default=1024,
        help="match on copies downscaled to this long side in pixels (default: 1024)",
    )
    p.add_argument("--threshold", type=float, default=1.0, help="RANSAC inlier threshold in pixels (default: 1.0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_model_options(p, long_side=False)
    p.set_defaults(run=run)


def _matrix(rows: Any) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{v:+.6f}" for v in row) + "]" for row in rows) + "]"


def _k_line(label: str, k: dict[str, Any]) -> str:
    how = "given" if k["source"] == "given" else f"{k['source']}, {k['camera']} camera"
    return (
        f"  {label} ({how}): fx={k['fx']:.2f} fy={k['fy']:.2f} cx={k['cx']:.2f} cy={k['cy']:.2f} "
        f"({k['width']}x{k['height']})"
    )


def run(args: argparse.Namespace) -> int:
    from ..apps.two_view import PoseError
    from ..apps.uncalibrated_pose import uncalibrated_pose
    from ..camera import Intrinsics
    from ..io import ImageLoadError, load_image
    from ..model.weights import WeightsError
    from ..solvers import CalibrationError

    try:
        given = [
            parse_K(text, option) if text is not None else None
            for text, option in ((args.K1, "--K1"), (args.K2, "--K2"))
        ]
    except ValueError as exc:
        return fail(str(exc), code=EXIT_USAGE)
    if not 16 <= args.max_side <= 16384:
        return fail(f"--max-side must be within 16-16384, got {args.max_side}")
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        return fail(f"--threshold must be a positive number of pixels, got {args.threshold}")

    if args.same_camera and given[0] is not None and given[1] is not None:
        return fail("--same-camera takes at most one of --K1 and --K2")

    paths = [Path(args.image1), Path(args.image2)]
    images = []
    for path in paths:
        try:
            images.append(load_image(path))
        except ImageLoadError as exc:
            return fail(str(exc), code=EXIT_SOME_FAILED)
    if args.same_camera and images[0].size != images[1].size:
        return fail(
            f"--same-camera needs two images of one size, got {images[0].size} and {images[1].size} "
            "(width, height as displayed)"
        )
    try:
        known = [
            Intrinsics(*values, *image.size) if values is not None else None
            for values, image in zip(given, images, strict=True)
        ]
    except ValueError as exc:
        return fail(f"--K1/--K2: {exc}", code=EXIT_USAGE)

    calibrators: list[Any] = []

    def calibrate(image: Any) -> Any:
        if not calibrators:
            from ..calibrator import Calibrator

            try:
                calibrators.append(Calibrator(args.weights, device=args.device, prior_fov=args.prior_fov))
            except (WeightsError, RuntimeError, ValueError) as exc:
                hint = "" if args.weights else " (give --weights PATH, or the intrinsics with --K1/--K2)"
                raise _NoCalibrator(f"{exc}{hint}") from exc
        return calibrators[0].calibrate(image, args.camera, seed=args.seed)

    try:
        found = uncalibrated_pose(
            images[0], images[1], calibrate=calibrate, K1=known[0], K2=known[1], same_camera=args.same_camera,
            refine=not args.no_refine, max_side=args.max_side, threshold_px=args.threshold, seed=args.seed,
        )
    except _NoCalibrator as exc:
        return fail(str(exc))
    except CalibrationError as exc:
        return fail(str(exc), code=EXIT_SOME_FAILED)
    except PoseError as exc:
        return fail(f"{paths[0]}, {paths[1]}: {exc}", code=EXIT_SOME_FAILED)
    for note in found.notes:
        warn(note)
    pose, cameras, same_camera = found.pose, found.cameras, found.same_camera

    record = {"image1": str(paths[0]), "image2": str(paths[1]), "matcher": args.matcher, **pose.to_dict()}
    for key, camera in (("K1", cameras[0]), ("K2", cameras[1])):
        record[key] = camera.to_dict()
    record["same_camera"] = same_camera  # why one K serves both photos, or None
    record["focal_refinement"] = found.refinement
    record["k_for"] = "displayed images (EXIF orientation applied)"
    if args.json:
        emit_json(record)
        return EXIT_OK
    t = record["t"]
    print(
        f"{paths[0]} -> {paths[1]}: rotation {record['rotation_deg']:.2f} deg, "
        f"t = [{t[0]:+.4f}, {t[1]:+.4f}, {t[2]:+.4f}] (unit), {record['inliers']} inliers of "
        f"{record['matches']} {args.matcher} matches",
        flush=True,
    )
    print(f"  R = {_matrix(record['R'])}  (x_cam2 = R x_cam1 + t)")
    print(_k_line("K1", record["K1"]))
    print(_k_line("K2", record["K2"]), flush=True)
    if same_camera is not None:
        print(f"  one camera for both photos ({same_camera})", flush=True)
    return EXIT_OK
