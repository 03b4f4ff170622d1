"""Relative pose of two photos from unknown cameras: what ``wildcam pose`` does, as one function.

:func:`uncalibrated_pose` takes two loaded photos and, for each, a known K or a way to calibrate
it, then:

1. decides whether one camera took both (``same_camera=True``; else EXIF naming one camera and
   setting, :func:`wildcam.exif.same_camera_from_exif`): a known K then serves both photos;
   otherwise each photo is its own camera;
2. calibrates the photos without a K (``calibrate``, e.g. a :class:`~wildcam.calibrator.Calibrator`'s
   ``calibrate``);
3. one camera's estimates are combined (:func:`~wildcam.apps.two_view.shared_intrinsics`); two
   cameras' estimated focals are refined with the matches
   (:func:`~wildcam.apps.focal_refinement.refine_focals`), one camera's K is kept
   (:data:`ONE_CAMERA_NOT_REFINED`);
4. the essential matrix on the SIFT matches gives ``R`` and a unit ``t``
   (:func:`~wildcam.apps.two_view.relative_pose`).

It loads no network itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..camera import Intrinsics
from ..exif import same_camera_from_exif
from ..io import LoadedImage
from ..solvers import CalibrationError
from .focal_refinement import refine_focals
from .two_view import PoseResult, match_features, relative_pose, shared_intrinsics

__all__ = [
    "FEW_INLIERS",
    "GIVEN_SIGMA",
    "ONE_CAMERA_HINT",
    "ONE_CAMERA_NOT_REFINED",
    "UNKNOWN_SIGMA",
    "UncalibratedPose",
    "ViewCamera",
    "uncalibrated_pose",
]

#: below this many inliers the pose comes with a note
FEW_INLIERS = 20
#: log-focal sigma of a given K in the refinement (held fixed)
GIVEN_SIGMA = 1e-3
#: log-focal sigma of an estimate whose calibration reported none (the FoV prior's)
UNKNOWN_SIGMA = 0.35
#: why one camera's combined K is not refined with the matches: the matches fix the ratio of two
#: focals well and their common scale poorly. Measured on the Strecha pairs of ``bench_pose.py``
#: (AUC@20): the combined K 92.1, refined with the focals tied 90.5 (90.7 in session 9)
ONE_CAMERA_NOT_REFINED = (
    "one camera: its K is the two calibrations combined; the matches fix a ratio of focals, not their common scale"
)
#: the note for two photos of one size that nothing ties to one camera: the default treats them as two cameras, whose
#: independent focal errors look like a zoom to the essential matrix. Measured on the Strecha pairs of
#: ``bench_pose.py`` (AUC@20): each its own camera, refined with the matches 83.6 (81.4 before session 30's profile
#: likelihood); one camera 92.1 (a known K serving both: true K 95.5). Deciding "one camera" from the photos
#: themselves was measured and not adopted (session 20): the calibrations' focal sigmas (0.18-0.37) are too wide for
#: a test of the two estimates to reject even a 0.55x zoom, and a test on the matches (pool when the focal ratio 1
#: costs under 0.5 of the refinement's tempered log-likelihood) gave 86.0 on those pairs but 81.8 instead of 83.9 on
#: pairs whose second photo was zoomed 0.88-0.97x (0.7-0.95x: 75.6 vs 76.0), where pooling one focal is wrong.
#: Session 30 repeated that test with the profile likelihood (pool when one focal costs the untempered profile under
#: 6.63, chi-square 99 %): one camera 83.6 -> 85.8, zoomed 0.88-0.97x 86.3 -> 84.3, 0.55-0.85x 81.4 -> 74.7. Not
#: adopted either.
ONE_CAMERA_HINT = (
    "the photos have one size but nothing says one camera took both, so each has its own K; if one camera at one "
    "zoom did, say so (--same-camera; same_camera=True in Python): its pose is more accurate"
)


@dataclass(frozen=True)
class ViewCamera:
    """The K one photo's pose uses, and where it came from.

    Attributes:
        intrinsics: K for the photo as displayed.
        source: ``"given"`` or ``"estimated"``, with ``", shared"`` when one camera's estimates
            were combined and ``", refined with matches"`` when the matches refined it.
        camera: the calibration's camera model (``"simple"``, ``"full"``), None for a given K.
        sigma: log-space standard deviation of its focal (the refinement's prior).
    """

    intrinsics: Intrinsics
    source: str
    camera: str | None
    sigma: float

    def to_dict(self) -> dict[str, Any]:
        return {**self.intrinsics.to_dict(), "source": self.source, "camera": self.camera}


@dataclass(frozen=True)
class UncalibratedPose:
    """Outcome of :func:`uncalibrated_pose`.

    Attributes:
        pose: ``R``, unit ``t`` (``x_cam2 = R x_cam1 + t``), inliers.
        cameras: the two photos' K and their sources.
        same_camera: why one K serves both photos, or None.
        refinement: the focal refinement's summary (``FocalRefinement.to_dict()``), or
            ``{"skipped": reason}``, or None when it was not asked for or not needed.
        notes: warnings for the user (two photos of one size taken as two cameras, focals not
            refined, few inliers).
    """

    pose: PoseResult
    cameras: tuple[ViewCamera, ViewCamera]
    same_camera: str | None
    refinement: dict[str, Any] | None
    notes: tuple[str, ...] = ()


def uncalibrated_pose(
    image1: LoadedImage,
    image2: LoadedImage,
    *,
    calibrate: Callable[[LoadedImage], Any] | None = None,
    K1: Intrinsics | None = None,
    K2: Intrinsics | None = None,
    same_camera: bool = False,
    refine: bool = True,
    max_side: int = 1024,
    threshold_px: float = 1.0,
    seed: int = 0,
) -> UncalibratedPose:
    """Relative pose of two photos, each with a known K or calibrated (see the module).

    Args:
        image1, image2: the photos (:func:`wildcam.io.load_image`; EXIF is read from them).
        calibrate: ``image -> Calibration`` (anything with ``intrinsics``, ``camera_model`` and
            ``focal_sigma``), e.g. ``lambda im: Calibrator().calibrate(im, "simple")``; called
            only for photos without a K. Needed unless both K are known.
        K1, K2: known intrinsics of a photo, for its size as displayed.
        same_camera: one camera at one size took both (a known K then serves both).
        refine: refine two cameras' estimated focals with the matches.
        max_side, threshold_px, seed: matching resolution, RANSAC threshold (pixels), seed.

    Raises:
        ValueError: ``same_camera`` with two known K or with photos of two sizes, a photo
            to calibrate without ``calibrate``, or a photo decoded smaller than its file.
        wildcam.solvers.CalibrationError: a photo cannot be calibrated (its path in the message).
        wildcam.apps.two_view.PoseError: no pose from the matches.
    """
    images = (image1, image2)
    for image in images:
        image.require_full_size("pose")  # the matches would be in its decoded pixels, K in the file's
    if same_camera and K1 is not None and K2 is not None:
        raise ValueError("same_camera takes at most one known K")
    if same_camera and image1.size != image2.size:
        raise ValueError(
            f"one camera needs two images of one size, got {image1.size} and {image2.size} (width, height as displayed)"
        )
    given = [K1, K2]
    reason: str | None = "--same-camera" if same_camera else None
    if reason is None and (K1 is None or K2 is None):
        reason = same_camera_from_exif(image1.exif, image1.size, image2.exif, image2.size)
    if reason is not None:
        known = K1 if K1 is not None else K2
        if known is not None:
            given = [_for_size(known, im.size) for im in images]

    cameras = [
        ViewCamera(K, "given", None, GIVEN_SIGMA) if K is not None else _estimated(image, calibrate, i)
        for i, (image, K) in enumerate(zip(images, given, strict=True))
    ]
    estimated = all(c.source == "estimated" for c in cameras)
    if reason is not None and estimated:
        shared = shared_intrinsics(cameras[0].intrinsics, cameras[1].intrinsics)
        sigma = 1.0 / math.hypot(1.0 / cameras[0].sigma, 1.0 / cameras[1].sigma)
        cameras = [dataclasses.replace(c, intrinsics=shared, source="estimated, shared", sigma=sigma) for c in cameras]

    pts1, pts2 = match_features(image1, image2, max_side=max_side)
    notes: list[str] = []
    if reason is None and image1.size == image2.size and any(c.source != "given" for c in cameras):
        notes.append(ONE_CAMERA_HINT)
    refinement: dict[str, Any] | None = None
    if refine and reason is not None and estimated:
        refinement = {"skipped": ONE_CAMERA_NOT_REFINED}
    elif refine and any(c.source != "given" for c in cameras):
        found = refine_focals(
            pts1, pts2, cameras[0].intrinsics, cameras[1].intrinsics,
            sigma1=cameras[0].sigma, sigma2=cameras[1].sigma, threshold_px=threshold_px, seed=seed,
        )
        if found is None:
            notes.append("no fundamental matrix fits the matches: the focal lengths are not refined")
        elif found.skipped:
            notes.append(f"focal lengths not refined: {found.skipped}")
        else:
            refined = ", refined with matches"
            cameras = [
                c if c.source == "given" else dataclasses.replace(c, intrinsics=K, source=c.source + refined)
                for c, K in zip(cameras, (found.K1, found.K2), strict=True)
            ]
        refinement = found.to_dict() if found is not None else None
    pose = relative_pose(pts1, pts2, cameras[0].intrinsics, cameras[1].intrinsics, threshold_px=threshold_px, seed=seed)
    if pose.n_inliers < FEW_INLIERS:
        notes.append(f"only {pose.n_inliers} inliers of {pose.n_matches} matches: the pose may be unreliable")
    return UncalibratedPose(pose, (cameras[0], cameras[1]), reason, refinement, tuple(notes))


def _for_size(K: Intrinsics, size: tuple[int, int]) -> Intrinsics:
    """``K``'s values for an image of ``size`` (one camera at one size: the values carry over)."""
    return Intrinsics(K.fx, K.fy, K.cx, K.cy, *size)


def _estimated(image: LoadedImage, calibrate: Callable[[LoadedImage], Any] | None, index: int) -> ViewCamera:
    """The calibration of one photo as a :class:`ViewCamera`."""
    if calibrate is None:
        raise ValueError(f"photo {index + 1} has no known K and no calibrate function was given")
    try:
        result = calibrate(image)
    except CalibrationError as exc:
        name = image.path if image.path is not None else f"photo {index + 1}"
        raise CalibrationError(f"{name}: cannot calibrate ({exc})") from exc
    sigma = result.focal_sigma if math.isfinite(result.focal_sigma) and result.focal_sigma > 0 else UNKNOWN_SIGMA
    return ViewCamera(result.intrinsics, "estimated", result.camera_model, sigma)
