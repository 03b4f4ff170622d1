"""``wildcam pose IMG1 IMG2``: relative camera pose of two photos from unknown cameras.

Each image is calibrated on its own (its own camera; 1-DoF by default) unless its K is given
or both come from one camera (``--same-camera``, EXIF naming one camera and focal length, or
two estimates of one size that agree within :data:`wildcam.apps.two_view.AGREEING_FOCALS`;
``--different-cameras`` turns the last off), SIFT features are matched, two cameras' estimated
focal lengths are refined with the matches (:func:`wildcam.apps.focal_refinement.refine_focals`:
the fundamental matrix constrains them, each calibration is the prior; ``--no-refine`` skips it;
one camera's combined K is kept, :data:`ONE_CAMERA_NOT_REFINED`), and the essential matrix on
K-normalised points gives ``R`` and a unit ``t`` with ``x_cam2 = R @ x_cam1 + t``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from .common import EXIT_OK, EXIT_SOME_FAILED, EXIT_USAGE, add_model_options, emit_json, fail, parse_K, warn

__all__ = ["add_parser"]

#: below this many inliers the pose is reported with a warning
FEW_INLIERS = 20
#: log-focal sigma of a given K in the refinement (held fixed)
GIVEN_SIGMA = 1e-3
#: log-focal sigma of an estimate whose calibration reported none (the FoV prior's)
UNKNOWN_SIGMA = 0.35
#: why one camera's combined K is not refined with the matches: the matches fix the ratio of two
#: focals well and their common scale poorly. Measured on the Strecha pairs of ``bench_pose.py``
#: (AUC@20): the combined K 92.1, refined with the focals tied 90.7
ONE_CAMERA_NOT_REFINED = (
    "one camera: its K is the two calibrations combined; the matches fix a ratio of focals, not their common scale"
)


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
        "full (4-DoF) or auto",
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
        "--different-cameras",
        action="store_true",
        help="never treat the two photos as one camera because their estimated focal lengths agree (by "
        "default two estimates of one size within 8 %% of each other, whose EXIF does not tell the cameras "
        "apart, are combined into one K)",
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
    from ..apps.two_view import (
        AGREEING_FOCALS,
        PoseError,
        estimates_agree,
        match_features,
        relative_pose,
        shared_intrinsics,
    )
    from ..camera import Intrinsics
    from ..exif import exif_tells_cameras_apart, same_camera_from_exif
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

    if args.same_camera and args.different_cameras:
        return fail("--same-camera and --different-cameras contradict each other", code=EXIT_USAGE)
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
    same_camera: str | None = "--same-camera" if args.same_camera else None
    if same_camera is None and (given[0] is None or given[1] is None):
        same_camera = same_camera_from_exif(images[0].exif, images[0].size, images[1].exif, images[1].size)
    if same_camera is not None and given[0] is None:
        given[0] = given[1]
    elif same_camera is not None:
        given[1] = given[0]

    cameras: list[dict[str, Any]] = []
    calibrator = None
    for path, image, values in zip(paths, images, given, strict=True):
        width, height = image.size
        if values is not None:
            cameras.append({"intrinsics": Intrinsics(*values, width, height), "source": "given", "camera": None,
                        "sigma": GIVEN_SIGMA})
            continue
        if calibrator is None:
            from ..calibrator import Calibrator

            try:
                calibrator = Calibrator(args.weights, device=args.device)
            except (WeightsError, RuntimeError, ValueError) as exc:
                hint = "" if args.weights else " (give --weights PATH, or the intrinsics with --K1/--K2)"
                return fail(f"{exc}{hint}")
        try:
            result = calibrator.calibrate(image, args.camera, seed=args.seed)
        except CalibrationError as exc:
            return fail(f"{path}: cannot calibrate ({exc})", code=EXIT_SOME_FAILED)
        sigma = result.focal_sigma if math.isfinite(result.focal_sigma) and result.focal_sigma > 0 else UNKNOWN_SIGMA
        cameras.append({"intrinsics": result.intrinsics, "source": "estimated", "camera": result.camera_model,
                        "sigma": sigma})

    estimated = all(camera["source"] == "estimated" for camera in cameras)
    apart = exif_tells_cameras_apart(images[0].exif, images[1].exif)
    if same_camera is None and estimated and not (args.different_cameras or apart):
        k1, k2 = cameras[0]["intrinsics"], cameras[1]["intrinsics"]
        if estimates_agree(k1, k2):
            same_camera = f"estimates agree (|log f1/f2| = {abs(math.log(k1.fx / k2.fx)):.3f} < {AGREEING_FOCALS})"
    if same_camera is not None and cameras[0]["source"] == "estimated":
        shared = shared_intrinsics(cameras[0]["intrinsics"], cameras[1]["intrinsics"])
        sigma = 1.0 / math.hypot(1.0 / cameras[0]["sigma"], 1.0 / cameras[1]["sigma"])
        for camera in cameras:
            camera.update(intrinsics=shared, source="estimated, shared", sigma=sigma)

    pts1, pts2 = match_features(images[0], images[1], max_side=args.max_side)
    refinement = None
    refinement_record: dict[str, Any] | None = None
    if not args.no_refine and same_camera is not None and cameras[0]["source"] != "given":
        refinement_record = {"skipped": ONE_CAMERA_NOT_REFINED}
    elif not args.no_refine and any(camera["source"] != "given" for camera in cameras):
        from ..apps.focal_refinement import refine_focals

        refinement = refine_focals(
            pts1, pts2, cameras[0]["intrinsics"], cameras[1]["intrinsics"],
            sigma1=cameras[0]["sigma"], sigma2=cameras[1]["sigma"], threshold_px=args.threshold, seed=args.seed,
        )
        if refinement is None:
            warn("no fundamental matrix fits the matches: the focal lengths are not refined")
        elif refinement.skipped:
            warn(f"focal lengths not refined: {refinement.skipped}")
        else:
            for camera, K in zip(cameras, (refinement.K1, refinement.K2), strict=True):
                if camera["source"] != "given":
                    camera.update(intrinsics=K, source=camera["source"] + ", refined with matches")
    K1, K2 = cameras[0]["intrinsics"], cameras[1]["intrinsics"]
    try:
        pose = relative_pose(pts1, pts2, K1, K2, threshold_px=args.threshold, seed=args.seed)
    except PoseError as exc:
        return fail(f"{paths[0]}, {paths[1]}: {exc}", code=EXIT_SOME_FAILED)
    if pose.n_inliers < FEW_INLIERS:
        warn(f"only {pose.n_inliers} inliers of {pose.n_matches} matches: the pose may be unreliable")

    record = {"image1": str(paths[0]), "image2": str(paths[1]), "matcher": args.matcher, **pose.to_dict()}
    for key, camera in (("K1", cameras[0]), ("K2", cameras[1])):
        record[key] = {**camera["intrinsics"].to_dict(), "source": camera["source"], "camera": camera["camera"]}
    record["same_camera"] = same_camera  # why one K serves both photos, or None
    record["focal_refinement"] = refinement.to_dict() if refinement is not None else refinement_record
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
