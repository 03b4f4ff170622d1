"""One photo's way through a calibration, around the network: staged before it, finished after it.

:func:`stage_photo` trims letterbox bars, reads the resampling trace (:func:`trace_for_calibration`)
and, when the photo was enlarged, gives the network its shrunk-back copy; :func:`finish_photo`
calibrates the staged image from its field (:func:`~wildcam.field_calibration.calibrate_from_field`)
and maps the answer back to the photo, placing an enlarged crop's principal point on the way.
:class:`PhotoWork` carries what the two need, without the pixels, so the network can run in
between on a batch (:meth:`wildcam.calibrator.Calibrator.calibrate_batch`, :mod:`wildcam.pipeline`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .borders import Borders
from .calibration import Calibration
from .content import blank_reason
from .crop_placement import placed_principal_point, with_chromatic_centre
from .cues.chromatic import ChromaticCentre, chromatic_centre
from .cues.crop_position import CropLines, crop_lines
from .cues.resampling import (
    EXIF_FRAME_MIN_STRENGTH,
    ResamplingTrace,
    detect_resampling,
    undoes_enlargement,
)
from .cues.vanishing import VanishingPointResult, estimate_from_segments
from .enlargement import (
    mapped_calibration,
    undone_camera,
    undone_copy,
    undone_frame_size,
    whole_photo_reading,
)
from .exif import exif_describes_frame, focal_from_exif
from .field_calibration import CalibrationSettings, calibrate_from_field, fuse_intrinsics, solve_field
from .framing import file_calibration, framed_calibration, photo_bars, trimmed_photo
from .io import LoadedImage
from .solvers import CalibrationError, SolverResult

__all__ = [
    "PhotoWork",
    "blank_calibration",
    "copy_4dof",
    "finish_photo",
    "refocused_at_placed_centre",
    "stage_photo",
    "trace_for_calibration",
    "wants_chromatic",
]


@dataclass(frozen=True)
class PhotoWork:
    """One photo on its way through :meth:`wildcam.calibrator.Calibrator.calibrate_batch`, without its pixels.

    Attributes:
        size: ``(width, height)`` of the photo as given (as displayed).
        exif: its EXIF metadata (:class:`~wildcam.io.LoadedImage`).
        work_size: ``(width, height)`` of the image the network and the cues see: the photo, or
            its shrunk-back copy when its resampling trace showed an enlargement.
        to_photo: 3x3 map from the shrunk-back copy's pixels to the photo's; None when the photo
            itself is calibrated.
        trace: the photo's resampling trace (None when it was not looked for).
        crop_lines: the photo's line segments on its shrunk-back copy and their Manhattan frame
            (:func:`~wildcam.cues.crop_position.crop_lines`), to place the crop's principal
            point (:func:`placed_principal_point`); None unless both axes were undone and the
            answer may have a free principal point.
        bars: the uniform bars trimmed off the photo as given (:func:`~wildcam.framing.photo_bars`); then
            ``size`` and everything above are the trimmed photo's, and ``framed_size`` is the
            ``(width, height)`` of the photo as given. None when nothing was trimmed.
        chromatic: the photo's :func:`~wildcam.cues.chromatic.chromatic_centre`, measured with
            ``crop_lines`` and for every photo when :func:`wants_chromatic`; None when not measured
            or when it shows no lateral chromatic aberration.
        blank: why the photo shows nothing to calibrate from (:func:`~wildcam.content.blank_reason`:
            one colour, give or take the noise); None for a photo with content.
        jpeg_quality: the photo file's JPEG quality (:attr:`~wildcam.io.LoadedImage.jpeg_quality`),
            which says how far the trace's silence can be trusted (:func:`~wildcam.cues.resampling.jpeg_caveat`).
        decode_scale: the reduction a JPEG over the pixel limit was decoded at
            (:attr:`~wildcam.io.LoadedImage.decode_scale`; 1: none). Then everything above is the
            decoded photo's, ``file_size`` is the file's ``(width, height)`` as displayed, and
            :func:`finish_photo` maps the answer to the file (:func:`~wildcam.framing.file_calibration`).
    """

    size: tuple[int, int]
    exif: dict[str, Any]
    work_size: tuple[int, int]
    to_photo: np.ndarray | None
    trace: ResamplingTrace | None
    crop_lines: CropLines | None = None
    bars: Borders | None = None
    framed_size: tuple[int, int] | None = None
    chromatic: ChromaticCentre | None = None
    blank: str | None = None
    jpeg_quality: int | None = None
    decode_scale: int = 1
    file_size: tuple[int, int] | None = None


def stage_photo(
    item: LoadedImage,
    camera: str = "auto",
    *,
    method: str = "fused",
    undo_resampling: bool = True,
    trace: ResamplingTrace | None = None,
    use_exif: bool = True,
    seed: int = 0,
    trim_borders: bool = True,
) -> tuple[PhotoWork, np.ndarray]:
    """``(work, pixels)``: the first, network-free step of calibrating one photo. With
    ``trim_borders``, uniform bars on two opposite edges (:func:`~wildcam.framing.photo_bars`) are trimmed first
    and everything below is done on the content (``work.bars``). With the fused
    method (and ``undo_resampling``) its resampling trace is detected (unless given as
    ``trace``, and judged by :func:`trace_for_calibration`); an enlargement it shows is undone
    (:func:`undone_copy`); when both axes were and ``camera`` is not ``"simple"``, the photo's
    line segments on the copy and their Manhattan frame (found at ``seed``) are kept
    (``work.crop_lines``) to place the crop's principal point. ``pixels`` (``(H, W, 3)`` uint8)
    is what the network and the vanishing points then see. A blank photo
    (:func:`~wildcam.content.blank_reason`) is staged as it is, with ``work.blank`` set. A JPEG
    decoded smaller than its file (``item.decode_scale`` > 1) is staged at its decoded size,
    without its resampling trace: the DCT scaling has low-passed the pixels the trace is read
    from, and a photo that large is a camera's own."""
    if item.decode_scale > 1:  # its pixels as they are, then the file's frame
        work, pixels = stage_photo(dataclasses.replace(item, decode_scale=1), camera, method=method,
                                   undo_resampling=False, use_exif=use_exif, seed=seed, trim_borders=trim_borders)
        return dataclasses.replace(work, decode_scale=item.decode_scale, file_size=item.file_size), pixels
    blank = blank_reason(item.pixels)
    if blank is not None:
        return PhotoWork(item.size, item.exif, item.size, None, None, blank=blank,
                         jpeg_quality=item.jpeg_quality), item.pixels
    bars = photo_bars(item, use_exif=use_exif) if trim_borders else None
    if bars is not None:
        framed_size = item.size
        work, pixels = stage_photo(trimmed_photo(item, bars), camera, method=method, undo_resampling=undo_resampling,
                                   trace=trace, use_exif=use_exif, seed=seed, trim_borders=False)
        return dataclasses.replace(work, bars=bars, framed_size=framed_size), pixels
    look = undo_resampling and method == "fused"
    phase = camera != "simple"  # a simple camera's crop is never placed (no crop lines): no phase
    found = (trace if trace is not None else detect_resampling(item.pixels, crop_phase=phase)) if look else None
    if found is not None:
        found = trace_for_calibration(item, found, use_exif=use_exif)
    if found is not None and undoes_enlargement(found, camera):
        undone, to_photo = undone_copy(item, found)
        whole = found.beyond_2x  # an upscaled whole photo (see finish_photo): no crop to place
        lines = crop_lines(item.pixels, found, seed=seed) if camera != "simple" and not whole else None
        chromatic = chromatic_centre(item.pixels) if lines is not None or wants_chromatic(camera, method) else None
        return PhotoWork(item.size, item.exif, undone.size, to_photo, found, lines, chromatic=chromatic,
                         jpeg_quality=item.jpeg_quality), undone.pixels
    chromatic = chromatic_centre(item.pixels) if wants_chromatic(camera, method) else None
    return PhotoWork(item.size, item.exif, item.size, None, found, chromatic=chromatic,
                     jpeg_quality=item.jpeg_quality), item.pixels


def wants_chromatic(camera: str, method: str) -> bool:
    """Whether :func:`stage_photo` measures every photo's chromatic centre: with ``camera="full"``
    and the fused method, where a principal point is asked for (:func:`with_chromatic_centre`);
    otherwise only photos whose crop is placed pay for it."""
    return camera == "full" and method == "fused"


def trace_for_calibration(item: LoadedImage, trace: ResamplingTrace, *, use_exif: bool = True) -> ResamplingTrace:
    """``trace``, or ``trace`` set aside when it is weaker than
    :data:`~wildcam.cues.resampling.EXIF_FRAME_MIN_STRENGTH` and the photo (with ``use_exif``)
    has an EXIF focal for its own frame (:func:`~wildcam.exif.exif_describes_frame`): a camera's
    metadata for the frame it wrote outweighs a faint periodic pattern. Measured with
    ``bench_exif.py``: the one genuine photo the lower trace threshold flagged (a Canon SD300
    frame, 1.72 x 1.41) keeps its EXIF focal again, and all 14 edited copies still show their
    trace."""
    if not (use_exif and trace.detected and trace.peak_strength < EXIF_FRAME_MIN_STRENGTH):
        return trace
    width, height = item.size
    if exif_describes_frame(item.exif, width, height) and focal_from_exif(item.exif, width, height) is not None:
        return trace.set_aside("weaker than the EXIF focal of the photo's own frame")
    return trace


def finish_photo(
    settings: CalibrationSettings,
    work: PhotoWork,
    field: np.ndarray | None,
    cell_to_pixel: np.ndarray | None,
    camera: str = "auto",
    *,
    method: str = "fused",
    use_exif: bool = True,
    seed: int = 0,
    vanishing_points: VanishingPointResult | Callable[[], VanishingPointResult],
    turned_field: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
) -> Calibration:
    """The last step: :func:`calibrate_from_field` of the staged image (``work``, see
    :func:`stage_photo`), mapped back to the photo when it was a shrunk-back copy (as a crop of
    a genuine photo of the photo's own size: :func:`undone_camera`, ``fusion_undone``), with the
    trace in ``evidence["resampling"]``. ``field``, ``vanishing_points`` and ``turned_field`` are
    those of the staged image. A blank photo (``work.blank``) gets :func:`blank_calibration`. A
    photo decoded smaller than its file (``work.decode_scale``) gets K for the file's pixels."""
    if work.decode_scale > 1:  # the decoded pixels' answer, then the file's frame
        assert work.file_size is not None
        result = finish_photo(settings, dataclasses.replace(work, decode_scale=1, file_size=None), field, cell_to_pixel,
                              camera, method=method, use_exif=use_exif, seed=seed, vanishing_points=vanishing_points,
                              turned_field=turned_field)
        return file_calibration(result, work.decode_scale, work.file_size)
    if work.blank is not None:
        return blank_calibration(settings, work, camera, method=method, use_exif=use_exif)
    placed = False  # whether the crop's principal point was placed (then the chromatic centre is in it)
    if work.to_photo is None:
        result = calibrate_from_field(
            settings, work.size, work.exif, field, cell_to_pixel, camera, method=method, use_exif=use_exif,
            seed=seed, vanishing_points=vanishing_points, turned_field=turned_field,
        )
    else:
        assert work.trace is not None
        if callable(vanishing_points):  # both readings below may ask for them: detect them once
            vanishing_points = functools.cache(vanishing_points)

        def undone(frame_size: tuple[int, int] | None) -> Calibration:
            return calibrate_from_field(
                settings, work.work_size, work.exif, field, cell_to_pixel, undone_camera(work.trace, camera),
                method=method, use_exif=use_exif, seed=seed, frame_size=frame_size, fusion=settings.fusion_undone,
                vanishing_points=vanishing_points, turned_field=turned_field,
            )

        def scene_evidence(frame_size: tuple[int, int] | None) -> float:  # the prior and the vanishing points
            return calibrate_from_field(
                settings, work.work_size, work.exif, None, None, "simple", method="vp", seed=seed,
                frame_size=frame_size, fusion=settings.fusion_undone, vanishing_points=vanishing_points,
            ).log_evidence

        frame = undone_frame_size(work.trace, work.size)
        reading = whole_photo_reading(work.trace, frame, scene_evidence) if method == "fused" else None
        whole = reading is not None and reading[0]
        copy = undone(None if whole else frame)
        placed = not whole and work.crop_lines is not None and method != "field" and camera != "simple"
        if placed and copy.full is None and field is not None:
            # the field's principal point for the placement: the copy's 4-DoF solve with the
            # network's own shift undone (solve_field), as every 4-DoF solve of the product
            copy = dataclasses.replace(copy, full=copy_4dof(settings, field, cell_to_pixel, work.work_size, seed))
        result = mapped_calibration(copy, work.to_photo, work.size, camera)  # "full" unless camera is "simple"
        if placed:
            result = placed_principal_point(result, work.crop_lines, work.to_photo, chromatic=work.chromatic,
                                            offsets=work.trace.offsets)
            if method == "fused":
                copy_vps = vanishing_points() if callable(vanishing_points) else vanishing_points
                result = refocused_at_placed_centre(
                    settings, work, field, cell_to_pixel, result, copy_vps, frame, use_exif=use_exif, seed=seed
                )
        if reading is not None:
            note = {"whole_photo": whole, "log_odds_whole_photo": reading[1]}
            result = dataclasses.replace(result, evidence={**(result.evidence or {}), "reading": note})
    if work.chromatic is not None and method == "fused" and result.camera_model == "full" and not placed:
        result = with_chromatic_centre(result, work.chromatic)
    if work.trace is not None:
        evidence = {**(result.evidence or {}), "resampling": work.trace.as_dict(work.jpeg_quality)}
        result = dataclasses.replace(result, evidence=evidence)
    if work.bars is not None:
        assert work.framed_size is not None
        result = framed_calibration(result, work.bars, work.framed_size)
    return result


def refocused_at_placed_centre(
    settings: CalibrationSettings,
    work: PhotoWork,
    field: np.ndarray | None,
    cell_to_pixel: np.ndarray | None,
    result: Calibration,
    vanishing_points: VanishingPointResult,
    frame_size: tuple[int, int] | None,
    *,
    use_exif: bool = True,
    seed: int = 0,
) -> Calibration:
    """``result`` (a photo enlarged on both axes, its crop's principal point placed by
    :func:`placed_principal_point`) with its focal fused again, the shrunk-back copy's
    ``vanishing_points`` fitted at the placed principal point instead of the copy's centre.

    Two vanishing points fix the focal only with the principal point, and a crop's lies off its
    centre. Measured on the paper's edits (12 photos per benchmark folder, the 87 copies
    whose vanishing points answered, seed 0): median ``|log(f_vp / f)|`` 0.333 with the copy's
    centre, 0.254 at the placed point, 0.218 at the true one (confidence >= 0.3: 0.117 / 0.050 /
    0.033). The copy is fused as before (:func:`calibrate_from_field`, ``fusion_undone``, the prior
    of ``frame_size``); only the vanishing points differ. ``evidence`` then holds that fusion, the
    first one's vanishing points as ``vanishing_points_at_centre`` and the focal before as
    ``principal_point.focal_before``. Unchanged when the placement measured nothing (the point is
    the centre) or the vanishing points declined."""
    note = (result.evidence or {}).get("principal_point", {})
    if not note.get("used") or vanishing_points.intrinsics is None or work.to_photo is None:
        return result
    width, height = work.work_size
    at_copy = result.intrinsics.transformed(np.linalg.inv(work.to_photo), width, height)
    at_placed = estimate_from_segments(vanishing_points.segments, width, height, seed=seed,
                                       principal_point=(at_copy.cx, at_copy.cy))
    again = calibrate_from_field(
        settings, work.work_size, work.exif, field, cell_to_pixel, "simple", method="fused", use_exif=use_exif,
        seed=seed, frame_size=frame_size, fusion=settings.fusion_undone, vanishing_points=at_placed,
    )
    focal = again.intrinsics.fx
    k = result.intrinsics
    sx, sy = float(work.to_photo[0, 0]), float(work.to_photo[1, 1])
    evidence = {**(result.evidence or {}), **(again.evidence or {}),
                "vanishing_points_at_centre": (result.evidence or {}).get("vanishing_points", {}),
                "principal_point": {**note, "focal_before": [k.fx, k.fy]}}
    return dataclasses.replace(result, intrinsics=dataclasses.replace(k, fx=focal * sx, fy=focal * sy),
                               evidence=evidence, focal_sigma=again.focal_sigma, log_evidence=again.log_evidence)


def copy_4dof(settings: CalibrationSettings, field: np.ndarray, cell_to_pixel: np.ndarray | None,
              size: tuple[int, int], seed: int = 0) -> SolverResult | None:
    """The 4-DoF solve of a shrunk-back copy's field (``size``: the copy's ``(width, height)``),
    with the card's field offset undone (:func:`~wildcam.field_calibration.solve_field`); None when it fails."""
    try:
        return solve_field(field, cell_to_pixel, size, "full", seed=seed, **settings.solver_options())[1]
    except CalibrationError:
        return None


def blank_calibration(settings: CalibrationSettings, work: PhotoWork, camera: str = "auto", *,
                      method: str = "fused", use_exif: bool = True) -> Calibration:
    """The answer for a photo that shows nothing (``work.blank``): what needs no pixels, the
    FoV-60 prior fused with the photo's EXIF focal when it has one (and ``use_exif``), as a simple
    camera; ``evidence`` says why the field and the vanishing points were not used.

    Raises:
        CalibrationError: ``method="field"``, which answers from the pixels alone.
    """
    assert work.blank is not None
    if method == "field":
        raise CalibrationError(f"{work.blank}: there is nothing to read the camera from")
    width, height = work.size
    exif_focal = focal_from_exif(work.exif, width, height) if use_exif and method != "vp" else None
    intr, model, fused = fuse_intrinsics(
        work.size, "simple", None, None, settings.fusion, exif=exif_focal,
        exif_full_frame=exif_describes_frame(work.exif, width, height), use_field=False,
    )
    skipped = {"used": False, "reason": work.blank}
    evidence = {**fused.evidence, "field": skipped, "vanishing_points": skipped}
    return Calibration(intr, model, camera, math.nan, None, None, None, None, method, evidence, fused.sigma,
                       log_evidence=fused.log_evidence)
