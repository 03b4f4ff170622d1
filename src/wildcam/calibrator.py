"""The calibrator: photo -> network incidence field -> solvers -> intrinsics.

>>> cal = Calibrator()                                  # doctest: +SKIP
>>> res = cal.calibrate("photo.jpg")                    # doctest: +SKIP
>>> res.intrinsics.K                                    # doctest: +SKIP

No hidden state: options are arguments of :meth:`Calibrator.calibrate`, the network is in eval
mode and never changes, and every random draw comes from the ``seed`` argument.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .borders import Borders, find_uniform_borders, symmetric_trim
from .camera import Intrinsics
from .cues.chromatic import ChromaticCentre, chromatic_centre
from .cues.crop_position import (
    CropLines,
    LocatedPrincipalPoint,
    crop_lines,
    locate_principal_point,
    place_principal_point,
    with_field_centre,
)
from .cues.resampling import (
    EXIF_FRAME_MIN_STRENGTH,
    ResamplingTrace,
    detect_resampling,
    undo_enlargement,
    undoes_enlargement,
)
from .cues.vanishing import VanishingPointResult, estimate_from_vanishing_points
from .exif import exif_describes_frame, focal_from_exif
from .fusion import FocalEvidence, FusedFocal, FusionSettings, exif_evidence, fuse_focal
from .io import ImageLoadError, LoadedImage, load_image
from .model.field_offset import FieldOffset
from .model.inference import fold_batchnorm
from .model.network import IncidenceNet
from .model.preprocess import (
    ImageLayout,
    PreparedImage,
    normalise_resized,
    output_grid_transform,
    prepare_image,
    resize_for_network,
    stack_prepared,
    turned_for_network,
    valid_output_size,
)
from .model.weights import load_network
from .solvers import CalibrationError, SolverResult, solve_1dof, solve_4dof

__all__ = [
    "trace_for_calibration",
    "MIN_IMAGE_SIDE",
    "check_image_size",
    "Calibrator",
    "Calibration",
    "CAMERA_MODELS",
    "METHODS",
    "choose_camera_model",
    "crop_principal_point",
    "field_answers_alone",
    "field_piece",
    "fuse_intrinsics",
    "mapped_calibration",
    "placed_principal_point",
    "FUSED_CENTRE_SIGMA",
    "chromatic_merged",
    "wants_chromatic",
    "with_chromatic_centre",
    "quarter_turn_check",
    "judged_edited_by_aspect",
    "departures_from_simple",
    "turned_simple_solve",
    "quarter_turned_choice",
    "simple_camera_of",
    "undoes_enlargement",
    "undone_camera",
    "undone_copy",
    "undone_frame_size",
]

CAMERA_MODELS = ("auto", "simple", "full")
METHODS = ("fused", "field", "vp")
#: a shared calibration fuses at most this many frames' vanishing points (the most trusted)
MAX_SHARED_VP_EVIDENCE = 100
#: the smallest image side (pixels) calibrated: below it there is no geometry to read
MIN_IMAGE_SIDE = 16
#: the camera model fitted to a photo whose enlargement was undone along both axes (a crop of a
#: genuine photo: square pixels; its principal point is left at the centre, where a uniformly
#: placed crop puts it on average)
UNDONE_CAMERA = "simple"
#: :func:`choose_camera_model`'s thresholds when the weights' card gives none
DEFAULT_MAX_ASPECT_DEVIATION = 0.12
DEFAULT_MAX_CENTRE_DEVIATION = 0.2


@dataclass(frozen=True)
class Calibration:
    """The answer for one image.

    Attributes:
        intrinsics: K for the image as given (as displayed, for files: EXIF orientation applied).
        camera_model: ``"simple"`` (fx = fy, centred principal point) or ``"full"`` (4-DoF).
        requested: the ``camera`` argument (``"auto"``, ``"simple"`` or ``"full"``).
        inlier_ratio: the chosen solve's smaller per-axis inlier ratio (threshold 0.02).
        field: ``(h, w, 3)`` float32 predicted unit rays on the network's output grid.
        cell_to_pixel: 3x3 map from grid cell ``(col, row)`` to image pixel.
        full: the 4-DoF solve (None if it failed or the field was not used).
        simple: the 1-DoF solve (None if it failed or was not asked for).
        method: ``"fused"``, ``"field"`` or ``"vp"``.
        evidence: each focal estimate considered (focal, sigma, trust, weight, used), by name.
        focal_sigma: log-space standard deviation of the focal length (a confidence: 0.05 is
            about +-5 %); NaN when unknown.
        crop_lines: for a photo enlarged on both axes (undone by its resampling trace), the
            line segments and Manhattan frame its crop's principal point was placed by, for
            placing it again at another focal (``restore`` Case 1, :mod:`wildcam.apps.restore`);
            else None.
        log_evidence: the fusion's :attr:`~wildcam.fusion.FusedFocal.log_evidence` (NaN when the
            field answered alone).
        chromatic: the principal point the photo's lateral chromatic aberration shows
            (:func:`~wildcam.cues.chromatic.chromatic_centre`) where it entered the answer: with
            ``crop_lines`` a further measurement of the crop's place (None when it shows none),
            or merged into an unplaced 4-DoF principal point (:func:`with_chromatic_centre`);
            else None.
    """

    intrinsics: Intrinsics
    camera_model: str
    requested: str
    inlier_ratio: float
    field: np.ndarray | None
    cell_to_pixel: np.ndarray | None
    full: SolverResult | None
    simple: SolverResult | None
    method: str = "field"
    evidence: dict[str, dict[str, Any]] | None = None
    focal_sigma: float = math.nan
    crop_lines: CropLines | None = None
    log_evidence: float = math.nan
    chromatic: ChromaticCentre | None = None

    @property
    def field_principal_point(self) -> tuple[float, float] | None:
        """``(cx, cy)`` of the field's own 4-DoF solve (pixels of the image as given), the
        learned field's measurement of the principal point; None without that solve."""
        return None if self.full is None else (self.full.intrinsics.cx, self.full.intrinsics.cy)

    def to_dict(self) -> dict[str, Any]:
        """Flat JSON-ready summary (no field)."""
        k = self.intrinsics
        return {
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "camera": self.camera_model,
            "method": self.method,
            "inlier_ratio": self.inlier_ratio,
            "focal_sigma": self.focal_sigma,
            "fov_x": k.fov_x,
            "fov_y": k.fov_y,
            "evidence": self.evidence or {},
        }


def choose_camera_model(
    full: SolverResult | None,
    simple: SolverResult | None,
    *,
    max_aspect_deviation: float = DEFAULT_MAX_ASPECT_DEVIATION,
    max_centre_deviation: float = DEFAULT_MAX_CENTRE_DEVIATION,
) -> str:
    """Decide between the simple and the full camera from the two fits of one field.

    A genuine photo has square pixels and a (nearly) centred principal point; an edited one
    (non-uniform resize, off-centre crop) does not. The full fit is trusted only when it departs
    from the simple camera by more than the learned field's typical error on genuine photos:
    ``|log(fx / fy)| > max_aspect_deviation`` or a principal point more than
    ``max_centre_deviation`` (in e_b units, ``2 |c - centre| / size``) off centre. Otherwise the
    1-DoF answer, which is more accurate whenever its assumption holds, is chosen.
    """
    if simple is None:
        return "full"
    if full is None:
        return "simple"
    aspect, centre = departures_from_simple(full.intrinsics)
    return "full" if aspect > max_aspect_deviation or centre > max_centre_deviation else "simple"


def departures_from_simple(k: Intrinsics) -> tuple[float, float]:
    """``(|log(fx / fy)|, centre offset)`` of ``k``: how far it is from a simple camera; the
    offset is the principal point's in e_b units, ``max(2 |c - centre| / size)`` over the axes."""
    aspect = abs(math.log(k.fx / k.fy))
    centre = max(2 * abs(k.cx - (k.width - 1) / 2) / k.width, 2 * abs(k.cy - (k.height - 1) / 2) / k.height)
    return aspect, centre


def judged_edited_by_aspect(full: SolverResult, thresholds: dict[str, float]) -> bool:
    """Whether the 4-DoF solve departs from a simple camera by its aspect alone: ``|log(fx /
    fy)|`` over ``max_aspect_deviation``, the principal point within ``max_centre_deviation``
    (the keyword arguments of :func:`choose_camera_model`)."""
    aspect, centre = departures_from_simple(full.intrinsics)
    return (aspect > thresholds.get("max_aspect_deviation", DEFAULT_MAX_ASPECT_DEVIATION)
            and centre <= thresholds.get("max_centre_deviation", DEFAULT_MAX_CENTRE_DEVIATION))


def quarter_turn_check(
    aspect_threshold: float,
    full: SolverResult,
    turned: tuple[Any, np.ndarray],
    turned_size: tuple[int, int],
    *,
    seed: int = 0,
    threshold: float = 0.02,
) -> tuple[dict[str, Any], SolverResult | None]:
    """Whether a photo's stretched field (``full``, ``|log(fx / fy)|`` over ``aspect_threshold``)
    is still stretched when the photo is turned by 90 degrees.

    The network reads portrait-shaped photos with a stretch of their own: on the benchmark
    folders' photos turned by 90 degrees its 4-DoF ``log(fx / fy)`` is a mean -0.30 (upright
    +0.07), on 3:4 portrait crops of them -0.24, and on views rendered from held-out panoramas
    -0.12 at 3:4 and -0.14 at 9:16 against -0.05 at 4:3 and +0.01 at 16:9; so a photo turned
    without an EXIF orientation was judged edited on 25 of 79 photos (3 upright). A stretch that
    the pixels have (a non-uniform resize) stays one when the photo is turned; one that the
    network reads into the photo's shape need not.

    ``turned``: ``(field, cell_to_pixel)`` of the photo turned by 90 degrees
    (:meth:`Calibrator.turned_field`; the field may be a list of frames' fields, as in
    :func:`~wildcam.solvers.solve_4dof`), ``turned_size`` its ``(width, height)``.

    Returns ``(check, turned_full)``: ``check`` is ``{"aspect", "turned_aspect",
    "stretch_kept"}``, the two ``|log(fx / fy)|`` (the turned one None when its 4-DoF solve
    failed, which keeps the stretch) and whether the full camera stands; ``turned_full`` the
    turned photo's 4-DoF solve (None when it failed).
    """
    aspect = departures_from_simple(full.intrinsics)[0]
    try:
        turned_full = solve_4dof(turned[0], seed=seed, cell_to_pixel=turned[1], image_size=turned_size,
                                 threshold=threshold)
    except CalibrationError:
        return {"aspect": aspect, "turned_aspect": None, "stretch_kept": True}, None
    turned_aspect = departures_from_simple(turned_full.intrinsics)[0]
    check = {"aspect": aspect, "turned_aspect": turned_aspect, "stretch_kept": turned_aspect > aspect_threshold}
    return check, turned_full


def turned_simple_solve(turned: tuple[Any, np.ndarray], turned_full: SolverResult, size: tuple[int, int],
                        *, seed: int = 0, threshold: float = 0.02) -> SolverResult:
    """The simple camera of a photo of ``size = (width, height)`` from the field of the photo
    turned by 90 degrees (``turned``: its field and cell-to-pixel map; ``turned_full``: its
    4-DoF solve): its 1-DoF solve, or when no simple camera fits, the simple camera of
    ``turned_full`` (as :func:`simple_from_full`), with the same focal and centred in the photo
    (``extra["from_turned"]``)."""
    width, height = size
    try:
        solve = solve_1dof(turned[0], seed=seed, cell_to_pixel=turned[1], image_size=(height, width),
                           threshold=threshold)
    except CalibrationError as exc:
        solve = simple_from_full(turned_full, str(exc))
    f = solve.intrinsics.fx
    intrinsics = Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
    return dataclasses.replace(solve, intrinsics=intrinsics, extra={**solve.extra, "from_turned": True})


def quarter_turned_choice(
    chosen: str,
    full: SolverResult | None,
    simple: SolverResult | None,
    turned_field: Callable[[], tuple[Any, np.ndarray]],
    size: tuple[int, int],
    auto_thresholds: dict[str, float],
    *,
    seed: int = 0,
    threshold: float = 0.02,
) -> tuple[str, SolverResult | None, dict[str, Any] | None]:
    """The ``camera="auto"`` choice ``chosen`` of a photo of ``size = (width, height)`` after
    :func:`quarter_turn_check`: for a portrait-shaped photo (taller than wide, where the network
    reads a stretch of its own), a full camera chosen for the field's aspect alone
    (:func:`judged_edited_by_aspect`) becomes the simple one unless the field of the photo turned
    (``turned_field()``, called only then) is stretched too; a photo whose own field fits no
    simple camera then gets the turned photo's (:func:`turned_simple_solve`).

    Landscape photos are left alone: there the network's stretch is the one it was trained to
    read (the benchmark's edited photos, all landscape, keep their choices), and turned to
    portrait a real stretch of the pixels can fade under the network's own (a landscape photo
    enlarged 1.6-1.8x in height read ``|log(fx / fy)|`` 0.40-0.48 as it is, 0.12-0.27 turned).

    Returns ``(chosen, simple solve, check)``; ``check`` is None when no check was made.
    """
    width, height = size
    if not (height > width and chosen == "full" and full is not None
            and judged_edited_by_aspect(full, auto_thresholds)):
        return chosen, simple, None
    turned = turned_field()
    aspect_threshold = auto_thresholds.get("max_aspect_deviation", DEFAULT_MAX_ASPECT_DEVIATION)
    check, turned_full = quarter_turn_check(aspect_threshold, full, turned, (height, width), seed=seed,
                                            threshold=threshold)
    if check["stretch_kept"]:
        return chosen, simple, check
    assert turned_full is not None
    if simple is None:  # no simple camera fits the photo's own field
        simple = turned_simple_solve(turned, turned_full, size, seed=seed, threshold=threshold)
    return "simple", simple, check


def simple_camera_of(k: Intrinsics) -> Intrinsics:
    """The simple camera of ``k``: ``f = sqrt(fx fy)``, centred principal point, same size."""
    f = math.sqrt(k.fx * k.fy)
    return Intrinsics(f, f, (k.width - 1) / 2.0, (k.height - 1) / 2.0, k.width, k.height)


def simple_from_full(full: SolverResult, reason: str) -> SolverResult:
    """The simple camera (:func:`simple_camera_of`) of a 4-DoF solve, for a field that no 1-DoF
    camera fits; its inlier ratios and residuals are the 4-DoF fit's, and ``extra`` records
    ``from_full`` and why the 1-DoF solve failed."""
    return dataclasses.replace(
        full, intrinsics=simple_camera_of(full.intrinsics), camera_model="simple",
        extra={**full.extra, "from_full": True, "simple_error": reason},
    )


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
    that the FoV-60 prior refers to (default: ``size``; see :meth:`Calibrator.calibrate_batch`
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


class Calibrator:
    """Calibrate photos with the learned incidence field.

    Args:
        weights: a checkpoint path, or None for the shipped model (sha256-checked).
        device: ``"cpu"``, ``"cuda"`` or a ``torch.device``.
        long_side: network input long side in pixels; None uses the model's trained default.
        network: an already built :class:`IncidenceNet` (e.g. during training); overrides
            ``weights`` and is used as it is. Loaded weights get their batch norms folded into
            the convolutions (:func:`~wildcam.model.inference.fold_batchnorm`: the same field,
            about a quarter less network time).
    """

    def __init__(
        self,
        weights: str | Path | None = None,
        *,
        device: str | torch.device = "cpu",
        long_side: int | None = None,
        network: IncidenceNet | None = None,
    ) -> None:
        self.device = torch.device(device)
        meta: dict[str, Any] = {}
        if network is None:
            loaded, meta = load_network(weights, device=self.device)
            network = fold_batchnorm(loaded)
        self.network = network
        self.meta = meta
        fusion = dict(meta.get("fusion", {}))
        self.fusion = FusionSettings.from_card(fusion)
        # the evidence of a photo's shrunk-back copy (a crop of a genuine photo) is weighed apart
        self.fusion_undone = FusionSettings.from_card({**fusion, **meta.get("fusion_undone", {})})
        # "field": a photo judged edited gets the field's 4-DoF K as it is; "fused": its focal
        # (geometric mean of fx, fy) is fused with the other evidence, aspect and c kept
        self.full_focal = str(fusion.get("full_focal", "field"))
        self.solver_threshold = float(meta.get("solver_threshold", 0.02))
        self.auto_thresholds = {
            k: float(fusion[k]) for k in ("max_aspect_deviation", "max_centre_deviation") if k in fusion
        }
        default_long_side = int(meta.get("long_side", 320))
        self.long_side = int(long_side or default_long_side)
        self.stride = int(network.stride)
        # the network's own shift of its field's principal point, undone on its 4-DoF solves
        # (None: not measured; see wildcam.model.field_offset)
        self.field_offset = FieldOffset.from_card(meta)

    # -------------------------------------------------------------- the network
    def predict_fields(self, images: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Predicted fields of RGB uint8 images.

        Returns, per image, ``(field, cell_to_pixel)``: ``(h, w, 3)`` float32 unit rays on the
        valid part of the output grid, and the 3x3 map from grid cells to image pixels.
        Images sharing a padded input size run as one batch.
        """
        return self.predict_prepared([prepare_image(image, self.long_side) for image in images])

    @torch.inference_mode()
    def predict_prepared(self, prepared: Sequence[PreparedImage]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_fields` of images already prepared (:func:`~wildcam.model.preprocess.prepare_image`
        at this calibrator's ``long_side``, e.g. in worker processes)."""
        out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(prepared)
        groups: dict[tuple[int, int], list[int]] = {}
        for index, prep in enumerate(prepared):
            groups.setdefault(prep.padded_size, []).append(index)
        was_training = self.network.training
        if was_training:  # eval() and train() walk every module: about 2 ms a photo together
            self.network.eval()
        try:
            for indices in groups.values():
                batch = stack_prepared([prepared[i] for i in indices]).to(self.device)
                batch = batch.contiguous(memory_format=torch.channels_last)
                rays = self._network_rays(batch, [prepared[i].resized_size for i in indices])
                for row, index in enumerate(indices):
                    out[index] = self._crop_valid(rays[row], prepared[index].layout)
        finally:
            if was_training:
                self.network.train()
        return out  # type: ignore[return-value]

    def _network_rays(self, batch: torch.Tensor, valid_sizes: list[tuple[int, int]]) -> np.ndarray:
        """``(B, h, w, 3)`` rays of a ``(B, 3, Hp, Wp)`` batch whose images' unpadded parts are
        ``valid_sizes`` (``(w, h)`` each; given to networks whose output depends on them)."""
        if getattr(self.network, "uses_valid_size", False):
            valid = torch.tensor(valid_sizes, dtype=torch.float32, device=self.device)
            rays = self.network(batch, valid)
        else:
            rays = self.network(batch)
        return rays.permute(0, 2, 3, 1).float().cpu().numpy()

    def turned_field(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict_fields` of ``image`` (RGB uint8) turned by 90 degrees
        (counter-clockwise): a field and a cell-to-pixel map in the turned image's pixels (see
        :func:`quarter_turn_check`)."""
        return self.predict_turned([resize_for_network(image, self.long_side)])[0]

    def predict_turned(self, resized: Sequence[tuple[ImageLayout, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`turned_field` of images already resized for the network
        (:func:`~wildcam.model.preprocess.resize_for_network`'s ``(layout, resized)`` at this
        calibrator's ``long_side``), in one batch where sizes allow: each image's own network
        input turned (:func:`~wildcam.model.preprocess.turned_for_network`)."""
        return self.predict_prepared([normalise_resized(*turned_for_network(*pair)) for pair in resized])

    def _crop_valid(self, rays: np.ndarray, layout: ImageLayout) -> tuple[np.ndarray, np.ndarray]:
        wo, ho = valid_output_size(layout, self.stride)
        cell_to_pixel = np.linalg.inv(output_grid_transform(layout, self.stride))
        return np.ascontiguousarray(rays[:ho, :wo]), cell_to_pixel

    # -------------------------------------------------------------- the solvers
    def _solver_options(self) -> dict[str, Any]:
        return self.settings().solver_options()

    # -------------------------------------------------------------- fusion pieces
    def _vp_evidence(
        self, pixels: np.ndarray, seed: int, name: str = "vanishing_points"
    ) -> tuple[FocalEvidence | None, VanishingPointResult]:
        """``(evidence or None, the estimator's result)`` of the vanishing points of one image;
        None when it declines or its confidence is under the card's ``vp_min_confidence``."""
        vp = estimate_from_vanishing_points(pixels, seed=seed)
        if vp.intrinsics is None:
            return None, vp
        return self.fusion.vanishing_points(vp.focal, vp.confidence, name), vp

    @staticmethod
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
        principal point off centre).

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
        chosen = choose_camera_model(full, simple, **(auto_thresholds or {})) if camera == "auto" else camera
        return chosen, full, simple

    # -------------------------------------------------------------- public API
    def calibrate(
        self,
        image: Any,
        camera: str = "auto",
        *,
        method: str = "fused",
        use_exif: bool = True,
        seed: int = 0,
        undo_resampling: bool = True,
        trace: ResamplingTrace | None = None,
        trim_borders: bool = True,
    ) -> Calibration:
        """Calibrate one image: a path, a :class:`~wildcam.io.LoadedImage` or an ``(H, W, 3)``
        uint8 RGB array. ``trace``: its resampling trace when already detected (not detected
        again). See :meth:`calibrate_batch`."""
        return self.calibrate_batch(
            [image], camera, method=method, use_exif=use_exif, seed=seed, undo_resampling=undo_resampling,
            traces=None if trace is None else [trace], trim_borders=trim_borders,
        )[0]

    def calibrate_batch(
        self,
        images: Sequence[Any],
        camera: str = "auto",
        *,
        method: str = "fused",
        use_exif: bool = True,
        seed: int = 0,
        undo_resampling: bool = True,
        traces: Sequence[ResamplingTrace] | None = None,
        trim_borders: bool = True,
    ) -> list[Calibration]:
        """Calibrate several images (network batched where sizes allow).

        An enlarged photo (``method="fused"``): when
        :func:`wildcam.cues.resampling.detect_resampling` finds the periodic trace an
        enlargement by ``(sx, sy)`` leaves, the photo is shrunk back by it, calibrated as a crop
        of a genuine photo (:func:`undone_camera`), and its K mapped back
        (``fx = sx f``, ``fy = sy f``; ``camera_model`` ``"full"``); when both axes were undone,
        the crop's principal point is placed by the photo's vanishing points and the field's
        4-DoF principal point (:func:`placed_principal_point`). With ``camera="simple"``
        only a uniform enlargement (a digital zoom, which keeps square pixels) is undone, and
        the answer stays a simple camera. The FoV prior and an EXIF
        focal then refer to a genuine frame of the photo's own size (the paper's edit: resize,
        crop back to the original size). ``evidence["resampling"]`` reports the trace.

        Args:
            images: paths, :class:`~wildcam.io.LoadedImage` or RGB uint8 arrays.
            camera: ``"auto"`` (decided from the field), ``"simple"`` or ``"full"``.
            method: ``"field"`` (the learned field and the solvers), ``"vp"`` (vanishing points
                only, simple camera) or ``"fused"`` (default: field, vanishing points, EXIF if
                ``use_exif``, and a FoV-60 prior combined by :func:`wildcam.fusion.fuse_focal`;
                only for a simple camera — an edited photo chosen as ``full`` keeps the field's
                4-DoF answer).
            use_exif: add the EXIF focal of loaded images, when they have one, as evidence (fused;
                default). Arrays carry no EXIF.
            seed: seed of every random draw.
            undo_resampling: look for an enlargement's trace (as above; default).
            traces: the images' traces when the caller already detected them
                (:func:`~wildcam.cues.resampling.detect_resampling`; one per image), so they are
                not detected twice; used only where ``undo_resampling`` applies.
            trim_borders: calibrate a letterboxed or pillarboxed photo (uniform bars of one
                colour on two opposite edges, :mod:`wildcam.borders`) from its content, and move
                K by the bars' widths (default; ``evidence["borders"]`` reports them). Never for
                a photo whose EXIF describes its frame.

        Raises:
            CalibrationError: ``method="field"`` and the field gives no consistent camera.
            wildcam.io.ImageLoadError: for an unreadable path, or an image under
                ``MIN_IMAGE_SIDE`` pixels on a side.
        """
        if camera not in CAMERA_MODELS:
            raise ValueError(f"camera must be one of {CAMERA_MODELS}, got {camera!r}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        loaded = [_as_loaded(image) for image in images]
        if traces is not None and len(traces) != len(loaded):
            raise ValueError(f"got {len(traces)} traces for {len(loaded)} images")
        given = list(traces) if traces is not None else [None] * len(loaded)
        staged = [
            stage_photo(item, camera, method=method, undo_resampling=undo_resampling, trace=trace, use_exif=use_exif,
                        seed=seed, trim_borders=trim_borders)
            for item, trace in zip(loaded, given, strict=True)
        ]
        no_field: list[tuple[Any, Any]] = [(None, None)] * len(staged)
        fields = self.predict_fields([pixels for _, pixels in staged]) if method != "vp" else no_field
        settings = self.settings()
        return [
            finish_photo(
                settings, work, field, cell_to_pixel, camera, method=method, use_exif=use_exif, seed=seed,
                vanishing_points=functools.partial(estimate_from_vanishing_points, pixels, seed=seed),
                turned_field=functools.partial(self.turned_field, pixels),
            )
            for (work, pixels), (field, cell_to_pixel) in zip(staged, fields, strict=True)
        ]

    def calibrate_shared(
        self, images: Sequence[Any], camera: str = "auto", *, method: str = "fused", seed: int = 0,
        trim_borders: bool = True,
    ) -> Calibration:
        """One camera for all ``images`` (frames of a video, a photo series at one size).

        Their predicted fields are pooled into one robust solve. With ``method="fused"`` (the
        default) the pooled field's focal is then fused with every frame's vanishing-point
        estimate (each an independent measurement of the one focal length, so their noise
        averages out) and the FoV prior, as in :meth:`calibrate`; ``"field"`` returns the pooled
        solve alone, ``"vp"`` the vanishing points and the prior without the network. The frames
        must share one size. With ``trim_borders``, bars that every frame has (a letterboxed
        video) are trimmed from all of them, the narrowest frame's on each edge
        (:func:`shared_bars`), as in :meth:`calibrate_batch`.

        Raises:
            ValueError: the images differ in size, or an unknown method.
            CalibrationError: the pooled fields give no consistent camera (``method="field"``).
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        loaded = [_as_loaded(image) for image in images]
        if not loaded:
            raise ValueError("need at least one image")
        sizes = {item.size for item in loaded}
        if len(sizes) != 1:
            raise ValueError(f"shared-camera images must have one size, got {sorted(sizes)}")
        bars = shared_bars(loaded) if trim_borders else None
        if bars is None:
            return self._calibrate_shared_frames(loaded, camera, method, seed)
        result = self._calibrate_shared_frames([trimmed_photo(item, bars) for item in loaded], camera, method, seed)
        return framed_calibration(result, bars, loaded[0].size)

    def _calibrate_shared_frames(self, loaded: list[LoadedImage], camera: str, method: str, seed: int) -> Calibration:
        """:meth:`calibrate_shared` of loaded frames of one size, as they are."""
        size = loaded[0].size
        chosen, full, simple, field_error, turn_check = "simple", None, None, None, None
        fields: list[tuple[np.ndarray | None, np.ndarray | None]] = [(None, None)]
        if method != "vp":
            fields = self.predict_fields([item.pixels for item in loaded])
            try:
                chosen, full, simple = self.solve_field(
                    [f for f, _ in fields], fields[0][1], size, camera, seed=seed, **self._solver_options()
                )
            except CalibrationError as exc:
                if method == "field":
                    raise
                field_error = str(exc)
            if camera == "auto":  # the frames' pooled stretch must survive a quarter turn too

                def turned() -> tuple[list[np.ndarray], np.ndarray]:
                    turned_fields = self.predict_turned([resize_for_network(item.pixels, self.long_side)
                                                         for item in loaded])
                    return [f for f, _ in turned_fields], turned_fields[0][1]

                chosen, simple, turn_check = quarter_turned_choice(
                    chosen, full, simple, turned, size, self.auto_thresholds, seed=seed,
                    threshold=self.solver_threshold,
                )
        cell_to_pixel = fields[0][1]
        if method == "field" or (chosen == "full" and full is not None):
            solve = full if chosen == "full" else simple
            assert solve is not None
            evidence = {"field": {"focal": solve.intrinsics.fx, "frames": len(loaded), "used": True, "weight": 1.0}}
            if turn_check is not None:
                evidence["quarter_turn"] = turn_check
            return Calibration(
                solve.intrinsics, chosen, camera, solve.inlier_ratio, fields[0][0], cell_to_pixel, full, simple,
                method, evidence, math.nan,
            )

        width, height = size
        pieces: list[FocalEvidence] = [self.fusion.prior(width, height)]
        if simple is not None:
            pieces.append(field_piece(self.fusion, simple))
        per_frame = (self._vp_evidence(item.pixels, seed, f"vanishing_points[{i}]")[0] for i, item in enumerate(loaded))
        answered = sorted((e for e in per_frame if e is not None), key=lambda e: -e.trust)
        pieces.extend(answered[:MAX_SHARED_VP_EVIDENCE])
        fused = fuse_focal(pieces)
        evidence = dict(fused.evidence)
        if field_error is not None:
            evidence["field"] = {"used": False, "error": field_error}
        if turn_check is not None:
            evidence["quarter_turn"] = turn_check
        f = fused.focal
        intr = Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
        ratio = simple.inlier_ratio if simple is not None else math.nan
        return Calibration(
            intr, "simple", camera, ratio, fields[0][0], cell_to_pixel, full, simple, method, evidence, fused.sigma
        )

    def calibrate_with_field(
        self,
        item: LoadedImage,
        field: np.ndarray | None,
        cell_to_pixel: np.ndarray | None,
        camera: str = "auto",
        *,
        method: str = "fused",
        use_exif: bool = True,
        seed: int = 0,
        frame_size: tuple[int, int] | None = None,
        fusion: FusionSettings | None = None,
    ) -> Calibration:
        """Calibrate ``item`` from its already predicted field (see :meth:`predict_fields`; None
        with ``method="vp"``), so several methods can share one network pass. ``frame_size``:
        the genuine frame the FoV prior and the EXIF focal refer to (see :func:`fuse_intrinsics`;
        default: the image's size); ``fusion``: the evidence weights (default: the card's).
        See :func:`calibrate_from_field`."""
        return calibrate_from_field(
            self.settings(), item.size, item.exif, field, cell_to_pixel, camera, method=method, use_exif=use_exif,
            seed=seed, frame_size=frame_size, fusion=fusion,
            vanishing_points=lambda: estimate_from_vanishing_points(item.pixels, seed=seed),
            turned_field=lambda: self.turned_field(item.pixels),
        )

    def settings(self) -> CalibrationSettings:
        """This calibrator's settings besides the network (a picklable copy, for worker processes)."""
        return CalibrationSettings(
            self.fusion, self.fusion_undone, self.full_focal, self.solver_threshold, dict(self.auto_thresholds),
            self.field_offset, self.long_side,
        )


@dataclass(frozen=True)
class CalibrationSettings:
    """What turns a predicted field into a calibration, besides the network: the weights' card
    settings of :class:`Calibrator` (see its attributes). Plain data, so worker processes
    (:mod:`wildcam.pipeline`) get a copy instead of the network."""

    fusion: FusionSettings
    fusion_undone: FusionSettings
    full_focal: str
    solver_threshold: float
    auto_thresholds: dict[str, float]
    field_offset: FieldOffset | None = None
    long_side: int | None = None

    def solver_options(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`Calibrator.solve_field` besides the field."""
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
    and ``fusion`` as in :meth:`Calibrator.calibrate_with_field`. ``turned_field``: a function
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
            chosen, full, simple = Calibrator.solve_field(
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


@dataclass(frozen=True)
class PhotoWork:
    """One photo on its way through :meth:`Calibrator.calibrate_batch`, without its pixels.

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
        bars: the uniform bars trimmed off the photo as given (:func:`photo_bars`); then
            ``size`` and everything above are the trimmed photo's, and ``framed_size`` is the
            ``(width, height)`` of the photo as given. None when nothing was trimmed.
        chromatic: the photo's :func:`~wildcam.cues.chromatic.chromatic_centre`, measured with
            ``crop_lines`` and for every photo when :func:`wants_chromatic`; None when not measured
            or when it shows no lateral chromatic aberration.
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
    ``trim_borders``, uniform bars on two opposite edges (:func:`photo_bars`) are trimmed first
    and everything below is done on the content (``work.bars``). With the fused
    method (and ``undo_resampling``) its resampling trace is detected (unless given as
    ``trace``, and judged by :func:`trace_for_calibration`); an enlargement it shows is undone
    (:func:`undone_copy`); when both axes were and ``camera`` is not ``"simple"``, the photo's
    line segments on the copy and their Manhattan frame (found at ``seed``) are kept
    (``work.crop_lines``) to place the crop's principal point. ``pixels`` (``(H, W, 3)`` uint8)
    is what the network and the vanishing points then see."""
    bars = photo_bars(item, use_exif=use_exif) if trim_borders else None
    if bars is not None:
        framed_size = item.size
        work, pixels = stage_photo(trimmed_photo(item, bars), camera, method=method, undo_resampling=undo_resampling,
                                   trace=trace, use_exif=use_exif, seed=seed, trim_borders=False)
        return dataclasses.replace(work, bars=bars, framed_size=framed_size), pixels
    look = undo_resampling and method == "fused"
    found = (trace if trace is not None else detect_resampling(item.pixels)) if look else None
    if found is not None:
        found = trace_for_calibration(item, found, use_exif=use_exif)
    if found is not None and undoes_enlargement(found, camera):
        undone, to_photo = undone_copy(item, found)
        whole = found.beyond_2x  # an upscaled whole photo (see finish_photo): no crop to place
        lines = crop_lines(item.pixels, found, seed=seed) if camera != "simple" and not whole else None
        chromatic = chromatic_centre(item.pixels) if lines is not None or wants_chromatic(camera, method) else None
        return PhotoWork(item.size, item.exif, undone.size, to_photo, found, lines, chromatic=chromatic), undone.pixels
    chromatic = chromatic_centre(item.pixels) if wants_chromatic(camera, method) else None
    return PhotoWork(item.size, item.exif, item.size, None, found, chromatic=chromatic), item.pixels


def wants_chromatic(camera: str, method: str) -> bool:
    """Whether :func:`stage_photo` measures every photo's chromatic centre: with ``camera="full"``
    and the fused method, where a principal point is asked for (:func:`with_chromatic_centre`);
    otherwise only photos whose crop is placed pay for it."""
    return camera == "full" and method == "fused"


def photo_bars(item: LoadedImage, *, use_exif: bool = True) -> Borders | None:
    """The uniform bars to trim off a photo before calibrating it (a letterbox or pillarbox:
    :func:`~wildcam.borders.symmetric_trim`), or None when there are none. A photo whose EXIF
    (with ``use_exif``) describes its frame is the camera's frame as shot
    (:func:`~wildcam.exif.exif_describes_frame`) and is never trimmed."""
    width, height = item.size
    if use_exif and exif_describes_frame(item.exif, width, height):
        return None
    bars = symmetric_trim(find_uniform_borders(item.pixels), width, height)
    content = (width - bars.left - bars.right, height - bars.top - bars.bottom)
    return bars if bars.any and min(content) >= MIN_IMAGE_SIDE else None


def shared_bars(frames: Sequence[LoadedImage], *, use_exif: bool = True) -> Borders | None:
    """The bars to trim off every one of ``frames`` (one size): on each edge the narrowest of
    their :func:`photo_bars` (a dark frame's bars reach into its content; the video's do not), or
    None when a frame has none."""
    found = [photo_bars(item, use_exif=use_exif) for item in frames]
    if not found or any(b is None for b in found):
        return None
    sides = ("left", "top", "right", "bottom")
    bars = Borders(**{side: min(getattr(b, side) for b in found if b is not None) for side in sides})
    return bars if bars.any else None


def trimmed_photo(item: LoadedImage, bars: Borders) -> LoadedImage:
    """``item`` without its ``bars`` (pixels copied, so the content is contiguous)."""
    width, height = item.size
    pixels = item.pixels[bars.top : height - bars.bottom, bars.left : width - bars.right]
    return dataclasses.replace(item, pixels=np.ascontiguousarray(pixels))


def framed_calibration(result: Calibration, bars: Borders, size: tuple[int, int]) -> Calibration:
    """``result`` (of a photo's content, its ``bars`` trimmed) for the photo of ``size`` as given:
    K, the solves and the field's cell-to-pixel map move by the bars' widths (focal lengths and
    the camera model unchanged: the bars are symmetric). ``evidence["borders"]`` records them;
    ``crop_lines`` and ``chromatic`` (in the content's pixels) are dropped."""
    shift = np.array([[1.0, 0.0, bars.left], [0.0, 1.0, bars.top], [0.0, 0.0, 1.0]])
    moved = transformed_calibration(result, shift, size)
    evidence = {**(result.evidence or {}), "borders": {**bars.as_dict(), "trimmed": True}}
    return dataclasses.replace(moved, evidence=evidence, crop_lines=None, chromatic=None)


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
    those of the staged image."""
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
        result = mapped_calibration(undone(None if whole else frame), work.to_photo, work.size, camera)
        placed = not whole and work.crop_lines is not None and method != "field" and result.camera_model == "full"
        if placed:
            result = placed_principal_point(result, work.crop_lines, work.to_photo, chromatic=work.chromatic,
                                            threshold=settings.solver_threshold, seed=seed)
        if reading is not None:
            note = {"whole_photo": whole, "log_odds_whole_photo": reading[1]}
            result = dataclasses.replace(result, evidence={**(result.evidence or {}), "reading": note})
    if work.chromatic is not None and method == "fused" and result.camera_model == "full" and not placed:
        result = with_chromatic_centre(result, work.chromatic)
    if work.trace is not None:
        evidence = {**(result.evidence or {}), "resampling": work.trace.as_dict()}
        result = dataclasses.replace(result, evidence=evidence)
    if work.bars is not None:
        assert work.framed_size is not None
        result = framed_calibration(result, work.bars, work.framed_size)
    return result


#: the standard deviation, in half-sides, given to a fused 4-DoF answer's principal point (the
#: field's, drawn half-way to the centre) when the photo's chromatic centre is merged with it
#: (:func:`with_chromatic_centre`). That answer errs by about 0.33 half-sides on the paper's edits
#: without a trace and 0.10 on genuine photos (``bench_calibration.py``, ``f-full`` e_b); on the
#: measurement of MODEL.md (session 19) 0.2 / 0.3 / 0.4 / 0.6 gave edited e_b 0.248 / 0.245 /
#: 0.246 / 0.249 after a quality-90 JPEG re-save
FUSED_CENTRE_SIGMA = 0.3


def with_chromatic_centre(result: Calibration, chromatic: ChromaticCentre,
                          sigma: float = FUSED_CENTRE_SIGMA) -> Calibration:
    """``result`` (a fused 4-DoF calibration whose crop was not placed) with its principal point
    merged with the photo's :func:`~wildcam.cues.chromatic.chromatic_centre` by
    :func:`chromatic_merged`. ``evidence["principal_point"]`` says how."""
    k = result.intrinsics
    note = {"chromatic": chromatic.as_dict(), "used": True, "before": [k.cx, k.cy],
            "sigma_before": [sigma * k.width / 2.0, sigma * k.height / 2.0]}
    evidence = {**(result.evidence or {}), "principal_point": note}
    return dataclasses.replace(result, intrinsics=chromatic_merged(k, chromatic, sigma), evidence=evidence,
                               chromatic=chromatic)


def chromatic_merged(intrinsics: Intrinsics, chromatic: ChromaticCentre, sigma: float = FUSED_CENTRE_SIGMA
                     ) -> Intrinsics:
    """``intrinsics`` with its principal point and the chromatic centre (same pixels) merged, each
    axis the inverse-variance mean; the principal point has ``sigma`` half-sides.

    >>> from wildcam.cues.chromatic import ChromaticCentre
    >>> k = Intrinsics(500.0, 500.0, 100.0, 100.0, 200, 200)
    >>> c = ChromaticCentre(130.0, 70.0, 30.0, 30.0, -4e-4, -1e-4, (0.0, 0.0), (900, 900))
    >>> merged = chromatic_merged(k, c, sigma=0.3)   # both sigmas 30 px: half-way
    >>> round(merged.cx, 6), round(merged.cy, 6), merged.fx
    (115.0, 85.0, 500.0)
    """
    own = LocatedPrincipalPoint(intrinsics.cx, intrinsics.cy, sigma * intrinsics.width / 2.0,
                                sigma * intrinsics.height / 2.0)
    merged = with_field_centre(own, None, intrinsics.size, chromatic)
    assert merged is not None
    return dataclasses.replace(intrinsics, cx=merged.cx, cy=merged.cy)


def placed_principal_point(result: Calibration, lines: CropLines, to_photo: np.ndarray, *,
                           chromatic: ChromaticCentre | None = None, threshold: float = 0.02,
                           seed: int = 0) -> Calibration:
    """``result`` (a photo's calibration through its copy shrunk back on both axes, mapped back)
    with its principal point placed by :func:`crop_principal_point` from the photo's ``lines``
    (:func:`~wildcam.cues.crop_position.crop_lines`, kept as ``crop_lines``), the field's 4-DoF
    solve (run here at the solvers' ``threshold`` and ``seed`` when the calibration had none: the
    copy is calibrated as a simple camera; it is kept as ``full``) giving its second measurement.
    The calibration's focal is estimated, so the placement refits it within ``focal_sigma``.
    ``evidence["principal_point"]`` says how."""
    full = result.full
    if full is None and result.field is not None and result.cell_to_pixel is not None:
        try:  # the mapped cell-to-pixel map gives the solve in the photo's pixels directly
            full = solve_4dof(result.field, cell_to_pixel=result.cell_to_pixel, image_size=result.intrinsics.size,
                              threshold=threshold, seed=seed)
        except CalibrationError:
            full = None
    result = dataclasses.replace(result, full=full, crop_lines=lines, chromatic=chromatic)
    field_centre = result.field_principal_point
    intrinsics, note = crop_principal_point(result.intrinsics, lines, to_photo, field_centre=field_centre,
                                            focal_sigma=result.focal_sigma, chromatic=chromatic)
    evidence = {**(result.evidence or {}), "principal_point": note}
    return dataclasses.replace(result, intrinsics=intrinsics, evidence=evidence)


def crop_principal_point(
    intrinsics: Intrinsics, lines: CropLines, to_photo: np.ndarray, *,
    field_centre: tuple[float, float] | None = None, focal_sigma: float | None = None,
    chromatic: ChromaticCentre | None = None,
) -> tuple[Intrinsics, dict[str, Any]]:
    """``(K, note)``: ``intrinsics`` of a photo enlarged on both axes (``to_photo``: its
    shrunk-back copy's pixels to its own) with the principal point placed by the photo's
    vanishing points at the copy's focal, inside the interval the crop allows
    (:mod:`wildcam.cues.crop_position`; the genuine frame is taken to have the photo's size,
    centred, as for the FoV prior). With neither a Manhattan frame nor ``field_centre`` it is
    the interval's middle, the photo's centre. ``field_centre``: the learned field's principal
    point (its 4-DoF solve, the photo's pixels), a second measurement
    (:func:`~wildcam.cues.crop_position.with_field_centre`), and ``chromatic`` the photo's
    :func:`~wildcam.cues.chromatic.chromatic_centre` a third. ``lines``:
    :func:`~wildcam.cues.crop_position.crop_lines` of the photo. ``focal_sigma``: None (or not
    a finite positive number, as a calibration without one reports) when ``intrinsics``' focal
    is known (restore Case 1, the original's); else its log-space sigma,
    and the vanishing points fit the focal too, with that prior, instead of bending the
    principal point to a wrong focal (:func:`~wildcam.cues.vanishing.principal_point_given_focal`).
    Measured with the calibration's own ``focal_sigma`` against a fixed focal, on the placed
    photos of the paper's edits (worse-axis error in half the side, mean over folders): 12 per
    folder seed 0 0.289 -> 0.274, seed 1 0.315 -> 0.309; 20 per folder seed 2 0.282 -> 0.270.

    Measured on the paper's edits (30 photos per benchmark folder, the 122 traced on both axes),
    worse-axis error in half the side, mean over folders: 0.361 centred, 0.319 placed by the
    vanishing points, 0.301 with the field's principal point as well (0.305 through
    :meth:`Calibrator.calibrate`). It costs about 120 ms on the 2-core CPU (the photo's line
    segments 25 ms, their Manhattan frame 24 ms, the fit 69 ms).
    """
    k = intrinsics
    if focal_sigma is not None and not (math.isfinite(focal_sigma) and focal_sigma > 0):
        focal_sigma = None
    sx, sy = float(to_photo[0, 0]), float(to_photo[1, 1])
    focal = math.sqrt(k.fx / sx * k.fy / sy)  # the copy's: square pixels
    located = locate_principal_point(lines, focal, focal_sigma)
    measured = with_field_centre(located, field_centre, k.size, chromatic)
    centre = ((k.width - 1) / 2.0, (k.height - 1) / 2.0)
    (cx, cy), (interval_x, interval_y) = place_principal_point(measured, (sx, sy), k.size, k.size, centre)
    note: dict[str, Any] = {"vanishing_points": located is not None, "field": field_centre is not None,
                            "chromatic": None if chromatic is None else chromatic.as_dict(),
                            "interval_x": list(interval_x), "interval_y": list(interval_y)}
    if measured is None:
        note.update(used=False,
                    reason="no Manhattan frame, field or chromatic aberration: the crop is taken as centred")
    else:
        note.update(used=True, measured=[measured.cx, measured.cy], sigma=[measured.sigma_x, measured.sigma_y])
    return Intrinsics(k.fx, k.fy, cx, cy, k.width, k.height), note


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
    :data:`~wildcam.cues.resampling.ALIAS_READINGS`) cropped back would show 1/19-1/81 of that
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
    are crops (see MODEL.md, session 16).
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


def _as_loaded(image: Any) -> LoadedImage:
    if isinstance(image, LoadedImage):
        loaded = image
    elif isinstance(image, (str, Path)):
        loaded = load_image(image)
    else:
        loaded = LoadedImage(pixels=_as_rgb(image), path=Path("<array>"))
    return check_image_size(loaded)


def check_image_size(loaded: LoadedImage) -> LoadedImage:
    """``loaded`` itself when both its sides have at least :data:`MIN_IMAGE_SIDE` pixels.

    Raises:
        wildcam.io.ImageLoadError: a smaller image (there is no geometry to read in it).
    """
    height, width = loaded.pixels.shape[:2]
    if min(width, height) < MIN_IMAGE_SIDE:
        raise ImageLoadError(f"{loaded.path}: the image is {width}x{height} px; calibration needs at least "
                             f"{MIN_IMAGE_SIDE} px on each side")
    return loaded


def _as_rgb(image: Any) -> np.ndarray:
    if isinstance(image, (str, Path)):
        return load_image(image).pixels
    if isinstance(image, LoadedImage):
        return image.pixels
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3 or array.dtype != np.uint8:
        raise ValueError(f"image must be a path or an (H, W, 3) uint8 RGB array, got {array.dtype} {array.shape}")
    return array
