"""From a predicted incidence field to intrinsics: the solvers, the camera choice and the fusion.

:func:`solve_field` runs the 1-DoF and 4-DoF solvers a camera choice needs;
:func:`calibrate_from_field` turns their answers, the vanishing points, the EXIF focal and the
field-of-view prior into a :class:`~wildcam.calibration.Calibration` (:func:`fuse_intrinsics`).
Everything here is plain data and functions, so worker processes (:mod:`wildcam.pipeline`) run it
with a :class:`CalibrationSettings` instead of the network.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .calibration import Calibration
from .camera import Intrinsics
from .camera_choice import choose_camera_model, departs_from_simple, quarter_turned_choice, simple_from_full
from .cues.vanishing import VanishingPointResult
from .exif import exif_describes_frame, focal_from_exif
from .fusion import FocalEvidence, FusedFocal, FusionSettings, exif_evidence, fuse_focal
from .model.field_offset import FieldOffset
from .solvers import CalibrationError, SolverResult, solve_1dof, solve_4dof

__all__ = [
    "CAMERA_MODELS",
    "METHODS",
    "CalibrationSettings",
    "calibrate_from_field",
    "field_answers_alone",
    "field_piece",
    "fuse_intrinsics",
    "solve_field",
]

CAMERA_MODELS = ("auto", "simple", "full")
METHODS = ("fused", "field", "vp")


def field_answers_alone(method: str, chosen: str, full: SolverResult | None, full_focal: str) -> bool:
    """Whether the field's own solve is the answer: when asked for (``method="field"``), and for
    a photo judged edited (``chosen == "full"``) unless its focal is to be fused
    (``full_focal == "fused"``, from the weights' card)."""
    return method == "field" or (chosen == "full" and full is not None and full_focal != "fused")


def field_piece(settings: FusionSettings, solve: SolverResult) -> FocalEvidence:
    """The field's focal evidence: the geometric mean of a solve's fx, fy (the focal itself for a
    simple solve) with its inlier ratio."""
    k = solve.intrinsics
    return settings.field(math.sqrt(k.fx * k.fy), solve.inlier_ratio)


def fuse_intrinsics(
    size: tuple[int, int],
    chosen: str,
    full: SolverResult | None,
    simple: SolverResult | None,
    settings: FusionSettings,
    *,
    vanishing_points: tuple[float, float] | None = None,
    exif: tuple[float, str] | None = None,
    exif_full_frame: bool = False,
    use_field: bool = True,
    frame_size: tuple[int, int] | None = None,
) -> tuple[Intrinsics, str, FusedFocal]:
    """K from the fused focal: the FoV-60 prior, the field's focal (its 4-DoF solve for a photo
    judged edited, else its 1-DoF one; unless ``use_field`` is False), the vanishing points'
    ``(focal, confidence)`` and the EXIF ``(focal, method)`` when given (``exif_full_frame``:
    the photo's frame is the one EXIF recorded, :func:`wildcam.exif.exif_describes_frame`).

    Returns ``(K, camera model, fusion)``: an edited photo (``chosen == "full"`` with a full
    solve) gets the field's aspect ``fy / fx`` and principal point, weighted towards the genuine
    camera by ``settings.full_aspect_weight`` / ``full_centre_weight``, around the fused focal
    (their geometric mean); otherwise K is the simple camera (square pixels, centred).

    ``frame_size``: the ``(width, height)``, in this image's pixels, of the genuine photo's frame
    that the FoV-60 prior refers to (default: ``size``; see :meth:`~wildcam.calibrator.Calibrator.calibrate_batch`
    for an enlarged photo).
    """
    width, height = size
    edited = chosen == "full" and full is not None
    pieces: list[FocalEvidence] = [settings.prior(*(frame_size or size))]
    field_solve = full if edited else simple
    if use_field and field_solve is not None:
        pieces.append(field_piece(settings, field_solve))
    if vanishing_points is not None and (vp := settings.vanishing_points(*vanishing_points)) is not None:
        pieces.append(vp)
    if exif is not None:
        pieces.append(exif_evidence(*exif, full_frame=exif_full_frame))
    fused = fuse_focal(pieces)
    f = fused.focal
    if edited:
        assert full is not None
        k = full.intrinsics
        aspect = math.sqrt(k.fy / k.fx) ** settings.full_aspect_weight
        cx = (width - 1) / 2.0 + settings.full_centre_weight * (k.cx - (width - 1) / 2.0)
        cy = (height - 1) / 2.0 + settings.full_centre_weight * (k.cy - (height - 1) / 2.0)
        return Intrinsics(f / aspect, f * aspect, cx, cy, width, height), "full", fused
    return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height), "simple", fused


def solve_field(
    field: np.ndarray,
    cell_to_pixel: np.ndarray,
    image_size: tuple[int, int],
    camera: str = "auto",
    *,
    seed: int = 0,
    threshold: float = 0.02,
    auto_thresholds: dict[str, float] | None = None,
    field_offset: FieldOffset | None = None,
    long_side: int | None = None,
) -> tuple[str, SolverResult | None, SolverResult | None]:
    """Run the solvers a ``camera`` choice needs; returns ``(chosen model, full, simple)``.

    ``threshold`` is the solvers' inlier threshold on tangents; ``auto_thresholds`` are the
    keyword arguments of :func:`choose_camera_model`. ``field_offset`` (with the network's
    input ``long_side``) moves the 4-DoF solve's principal point by minus the network's own
    shift (:meth:`FieldOffset.shifted`); the 1-DoF solve is left as it is. With ``camera="simple"``, a field that
    no 1-DoF camera fits gets the simple camera of its 4-DoF fit (:func:`simple_from_full`;
    measured on the held-out folders this answers the wide KITTI frames whose field has its
    principal point off centre); with ``camera="auto"`` too when that 4-DoF fit does not
    depart from a simple camera (:func:`~wildcam.camera_choice.departs_from_simple`), which
    would otherwise have been read as an edit for want of a 1-DoF solve.

    Raises:
        CalibrationError: no solver found a consistent camera.
    """
    if camera not in CAMERA_MODELS:
        raise ValueError(f"camera must be one of {CAMERA_MODELS}, got {camera!r}")
    kwargs = dict(seed=seed, cell_to_pixel=cell_to_pixel, image_size=image_size, threshold=threshold)
    full = simple = None
    errors = []
    if camera in ("auto", "full"):
        try:
            full = solve_4dof(field, **kwargs)
        except CalibrationError as exc:
            errors.append(f"4-DoF: {exc}")
    if camera in ("auto", "simple"):
        try:
            simple = solve_1dof(field, **kwargs)
        except CalibrationError as exc:
            errors.append(f"1-DoF: {exc}")
    if camera == "simple" and simple is None:
        # the field fits no centred square-pixel camera (typically its principal point is off,
        # e.g. on very wide images): the simple camera of its 4-DoF fit is still an answer
        try:
            full = solve_4dof(field, **kwargs)
            simple = simple_from_full(full, errors[-1])
        except CalibrationError as exc:
            errors.append(f"4-DoF: {exc}")
    if full is None and simple is None:
        raise CalibrationError("; ".join(errors))
    if full is not None and field_offset is not None and long_side is not None:
        full = field_offset.shifted(full, long_side)  # a translation: aspect and focal are kept
    if camera == "auto" and simple is None and full is not None and not departs_from_simple(
            full, auto_thresholds or {}):
        # no 1-DoF camera fits, but the 4-DoF fit is a simple camera within the field's typical
        # error: no sign of an edit, so the simple camera of that fit is the answer
        simple = simple_from_full(full, errors[-1])
    chosen = choose_camera_model(full, simple, **(auto_thresholds or {})) if camera == "auto" else camera
    return chosen, full, simple


@dataclass(frozen=True)
class CalibrationSettings:
    """What turns a predicted field into a calibration, besides the network: the weights' card
    settings of :class:`~wildcam.calibrator.Calibrator` (see its attributes). Plain data, so worker processes
    (:mod:`wildcam.pipeline`) get a copy instead of the network."""

    fusion: FusionSettings
    fusion_undone: FusionSettings
    full_focal: str
    solver_threshold: float
    auto_thresholds: dict[str, float]
    field_offset: FieldOffset | None = None
    long_side: int | None = None

    def solver_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`solve_field` besides the field."""
        return {"threshold": self.solver_threshold, "auto_thresholds": self.auto_thresholds,
                "field_offset": self.field_offset, "long_side": self.long_side}


def calibrate_from_field(
    settings: CalibrationSettings,
    size: tuple[int, int],
    exif: dict[str, Any],
    field: np.ndarray | None,
    cell_to_pixel: np.ndarray | None,
    camera: str = "auto",
    *,
    method: str = "fused",
    use_exif: bool = True,
    seed: int = 0,
    frame_size: tuple[int, int] | None = None,
    fusion: FusionSettings | None = None,
    vanishing_points: VanishingPointResult | Callable[[], VanishingPointResult],
    turned_field: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
) -> Calibration:
    """Calibrate an image of ``size = (width, height)`` with EXIF ``exif`` from its predicted
    field (None with ``method="vp"``): the solvers, then, unless the field answers alone, the
    fusion with the vanishing points, the EXIF focal and the FoV prior.

    ``vanishing_points``: the image's :func:`~wildcam.cues.vanishing.estimate_from_vanishing_points`
    result, or a function computing it (called only when the fusion needs it). ``frame_size``
    and ``fusion`` as in :meth:`~wildcam.calibrator.Calibrator.calibrate_with_field`. ``turned_field``: a function
    giving the field of the image turned by 90 degrees; with ``camera="auto"``, the field of a
    portrait-shaped image judged stretched by its aspect alone keeps the full camera only when
    the turned image's field is stretched too (:func:`quarter_turned_choice`, reported as
    ``evidence["quarter_turn"]``). None skips that check.
    """
    fusion = fusion or settings.fusion
    width, height = size
    chosen, full, simple, field_error = "simple", None, None, None
    turn_check: dict[str, Any] | None = None
    if field is not None:
        try:
            chosen, full, simple = solve_field(
                field, cell_to_pixel, (width, height), camera, seed=seed, **settings.solver_options()
            )
        except CalibrationError as exc:
            if method == "field":
                raise
            field_error = str(exc)
    if camera == "auto" and turned_field is not None:
        chosen, simple, turn_check = quarter_turned_choice(
            chosen, full, simple, turned_field, (width, height), settings.auto_thresholds, seed=seed,
            threshold=settings.solver_threshold,
        )
    if field_answers_alone(method, chosen, full, settings.full_focal):
        solve = full if chosen == "full" else simple
        assert solve is not None
        sigma = fusion.field_sigma if chosen == "simple" else math.nan
        evidence = {"field": {"focal": solve.intrinsics.fx, "sigma": sigma, "used": True, "weight": 1.0}}
        if turn_check is not None:
            evidence["quarter_turn"] = turn_check
        return Calibration(
            solve.intrinsics, chosen, camera, solve.inlier_ratio, field, cell_to_pixel, full, simple, method,
            evidence, sigma,
        )
    vp = vanishing_points() if callable(vanishing_points) else vanishing_points
    vp_answer = (vp.focal, vp.confidence) if vp.intrinsics is not None else None
    frame = frame_size or (width, height)
    exif_focal = focal_from_exif(exif, *frame) if use_exif and method != "vp" else None
    intr, model, fused = fuse_intrinsics(
        (width, height), chosen, full, simple, fusion,
        vanishing_points=vp_answer, exif=exif_focal, exif_full_frame=exif_describes_frame(exif, *frame),
        use_field=method != "vp", frame_size=frame_size,
    )
    evidence = dict(fused.evidence)
    if field_error is not None:
        evidence["field"] = {"used": False, "error": field_error}
    if "vanishing_points" not in evidence:
        evidence["vanishing_points"] = {"used": False, "reason": vp.reason or "confidence too low"}
    if turn_check is not None:
        evidence["quarter_turn"] = turn_check
    solve = full if model == "full" else simple
    ratio = solve.inlier_ratio if solve is not None else math.nan
    return Calibration(intr, model, camera, ratio, field, cell_to_pixel, full, simple, method, evidence, fused.sigma,
                       log_evidence=fused.log_evidence)
