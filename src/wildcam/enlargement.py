"""Calibrating an enlarged photo through its copy shrunk back by the resampling trace.

The trace (:mod:`wildcam.cues.resampling`) gives each axis's enlargement; the photo is shrunk back
(:func:`undone_copy`), the copy calibrated, and the answer mapped to the photo's pixels
(:func:`mapped_calibration`). :func:`whole_photo_reading` decides whether a uniform enlargement is
a crop of an enlargement (the paper's edit) or a whole photo upscaled.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .calibration import Calibration
from .camera_choice import simple_camera_of
from .cues.resampling import ResamplingTrace, undo_enlargement
from .io import LoadedImage
from .solvers import SolverResult

__all__ = [
    "UNDONE_CAMERA",
    "WHOLE_PHOTO_LOG_ODDS",
    "mapped_calibration",
    "transformed_calibration",
    "undone_camera",
    "undone_copy",
    "undone_frame_size",
    "whole_photo_reading",
]


#: the camera model fitted to a photo whose enlargement was undone along both axes (a crop of a
#: genuine photo: square pixels; its principal point is left at the centre, where a uniformly
#: placed crop puts it on average)
UNDONE_CAMERA = "simple"


def undone_copy(item: LoadedImage, trace: ResamplingTrace) -> tuple[LoadedImage, np.ndarray]:
    """``(undone, to_photo)``: the photo shrunk back by its trace's factors
    (:func:`~wildcam.cues.resampling.undo_enlargement`; its EXIF and path kept) and the 3x3 map
    from the copy's pixels to the photo's (``K_photo = to_photo @ K_copy``)."""
    pixels, to_undone = undo_enlargement(item.pixels, trace.scale)
    return dataclasses.replace(item, pixels=pixels), np.linalg.inv(to_undone)


def undone_frame_size(trace: ResamplingTrace, photo_size: tuple[int, int]) -> tuple[int, int] | None:
    """The genuine frame (``(width, height)`` in the copy's pixels) that the FoV prior and the
    EXIF focal of a photo shrunk back by ``trace`` refer to; None: the copy's own.

    The paper's edit enlarges by up to 2 and crops back to the photo's size, so the copy is a
    crop of a genuine frame of ``photo_size``. An enlargement by more than 2 (4.3-9, see
    :data:`~wildcam.cues.resampling_checks.ALIAS_READINGS`) cropped back would show 1/19-1/81 of that
    frame; an upscaled whole photo is the likelier origin, so the copy is its own frame."""
    return None if trace.beyond_2x else photo_size


#: log odds (vanishing points and FoV priors) that a uniformly enlarged photo must reach to be read
#: as a whole photo enlarged rather than a crop of an enlargement (the paper's edit, a digital zoom)
WHOLE_PHOTO_LOG_ODDS = 0.5


def whole_photo_reading(
    trace: ResamplingTrace,
    frame: tuple[int, int] | None,
    log_evidence: Callable[[tuple[int, int] | None], float],
    min_log_odds: float = WHOLE_PHOTO_LOG_ODDS,
) -> tuple[bool, float] | None:
    """Is a photo with a uniform enlargement's trace a crop of an enlargement, or the whole
    photo enlarged? ``(whole, log odds)``, or None when the question does not arise (a stretch,
    or a reading already taken as a whole photo, ``frame`` None).

    The paper's edit (and a digital zoom) crops an enlargement back to the photo's size, so the
    shrunk-back copy is a crop of a genuine frame of the photo's size (the FoV prior of
    ``frame``); an upscaled whole photo (a video frame scaled to a larger format, a photo resized
    for display) makes the copy that genuine frame (the prior of the copy's own size). The two
    readings differ only in that prior, so the ratio of the evidence of the copy's vanishing
    points under each (``log_evidence(frame)``: the log evidence of the prior of that frame and
    the vanishing points, EXIF and the field left out) says which the scene supports. The field
    is left out because it reads any view as a typical one, a crop included, so it would always
    vote for the whole photo. The whole photo needs ``min_log_odds``: the two priors are only
    ``log s`` apart, the vanishing points of a crop are weak, and most such photos measured here
    are crops (see docs/model_history.md, session 16).
    """
    if frame is None or not trace.uniform:
        return None
    log_odds = log_evidence(None) - log_evidence(frame)
    if not math.isfinite(log_odds):
        return None
    return log_odds > min_log_odds, float(log_odds)


def undone_camera(trace: ResamplingTrace, requested: str) -> str:
    """The camera model for a photo shrunk back by its resampling trace: :data:`UNDONE_CAMERA`
    when both axes showed their enlargement, else ``requested`` (``"auto"`` / ``"full"``: the
    axis without a trace may still be stretched, which the field then has to judge)."""
    return UNDONE_CAMERA if trace.x.detected and trace.y.detected else requested


def mapped_calibration(result: Calibration, to_photo: np.ndarray, size: tuple[int, int], requested: str) -> Calibration:
    """``result`` (a calibration of a resized copy) for the photo: K, the solves and the field's
    cell-to-pixel map go through ``to_photo`` (3x3, copy pixels -> photo pixels); the photo is
    ``size = (width, height)``. The camera model is ``"full"`` (the resize makes fx != fy),
    except for ``requested="simple"``: then K is the simple camera of the mapped one
    (``f = sqrt(fx fy)``, centred)."""
    mapped = transformed_calibration(result, to_photo, size)
    intrinsics, model = mapped.intrinsics, "full"
    if requested == "simple":
        intrinsics, model = simple_camera_of(intrinsics), "simple"
    return dataclasses.replace(mapped, intrinsics=intrinsics, camera_model=model, requested=requested)


def transformed_calibration(result: Calibration, to_photo: np.ndarray, size: tuple[int, int]) -> Calibration:
    """``result`` with K, the solves and the field's cell-to-pixel map taken through the affine
    pixel map ``to_photo`` (3x3) to an image of ``size = (width, height)``; all else as it was."""
    width, height = size

    def solve(s: SolverResult | None) -> SolverResult | None:
        if s is None:
            return None
        return dataclasses.replace(s, intrinsics=s.intrinsics.transformed(to_photo, width, height))

    return dataclasses.replace(
        result,
        intrinsics=result.intrinsics.transformed(to_photo, width, height),
        cell_to_pixel=None if result.cell_to_pixel is None else to_photo @ result.cell_to_pixel,
        full=solve(result.full),
        simple=solve(result.simple),
    )
