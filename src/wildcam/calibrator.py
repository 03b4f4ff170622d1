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

from .borders import Borders
from .calibration import Calibration
from .camera import Intrinsics
from .camera_choice import choose_camera_model, departs_from_simple, quarter_turned_choice, simple_from_full
from .content import MIN_IMAGE_SIDE, blank_reason, check_image_size
from .crop_placement import placed_principal_point, with_chromatic_centre
from .cues.chromatic import ChromaticCentre, chromatic_centre
from .cues.crop_position import CropLines, crop_lines
from .cues.resampling import (
    EXIF_FRAME_MIN_STRENGTH,
    ResamplingTrace,
    detect_resampling,
    jpeg_caveat,
    undoes_enlargement,
)
from .cues.vanishing import VanishingPointResult, estimate_from_segments, estimate_from_vanishing_points
from .enlargement import (
    mapped_calibration,
    undone_camera,
    undone_copy,
    undone_frame_size,
    whole_photo_reading,
)
from .exif import exif_describes_frame, focal_from_exif
from .framing import framed_calibration, photo_bars, shared_bars, trimmed_photo
from .fusion import FocalEvidence, FusedFocal, FusionSettings, exif_evidence, fuse_focal
from .io import LoadedImage, load_image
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
    "CAMERA_MODELS",
    "METHODS",
    "MIN_IMAGE_SIDE",
    "Calibration",
    "CalibrationSettings",
    "Calibrator",
    "blank_calibration",
    "check_image_size",
    "field_answers_alone",
    "field_piece",
    "fuse_intrinsics",
    "trace_for_calibration",
    "wants_chromatic",
]

CAMERA_MODELS = ("auto", "simple", "full")
METHODS = ("fused", "field", "vp")
#: a shared calibration fuses at most this many frames' vanishing points (the most trusted)
MAX_SHARED_VP_EVIDENCE = 100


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
        prior_fov: the centre of the fusion's field-of-view prior across the long side, in
            degrees, when the camera class is known (e.g. 90-100 for a wide driving or action
            camera); None keeps 60, the ordinary camera. Measured on views rendered from the
            held-out panoramas (``benchmarks/bench_fov.py``): at 90 / 105 / 120 degrees the
            default's e_f is 0.46 / 0.59 / 1.28, with ``prior_fov=95`` 0.08 / 0.18 / 0.31.

    Raises:
        ValueError: ``prior_fov`` outside 1-170 degrees.
    """

    def __init__(
        self,
        weights: str | Path | None = None,
        *,
        device: str | torch.device = "cpu",
        long_side: int | None = None,
        network: IncidenceNet | None = None,
        prior_fov: float | None = None,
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
        if prior_fov is not None:  # the user's knowledge of the camera class (both kinds of evidence)
            self.fusion = dataclasses.replace(self.fusion, prior_fov=float(prior_fov))
            self.fusion_undone = dataclasses.replace(self.fusion_undone, prior_fov=float(prior_fov))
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
        (:func:`~wildcam.framing.shared_bars`), as in :meth:`calibrate_batch`. Blank frames (one colour:
        :func:`~wildcam.content.blank_reason`, a fade to black) are left out of everything and
        counted in ``evidence["blank_frames"]``; when every frame is blank the answer is
        :func:`blank_calibration`'s.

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
        reasons = [blank_reason(item.pixels) for item in loaded]
        frames = [item for item, reason in zip(loaded, reasons, strict=True) if reason is None]
        if not frames:
            size = loaded[0].size
            work = PhotoWork(size, {}, size, None, None, blank=f"every frame: {reasons[0]}")
            result = blank_calibration(self.settings(), work, camera, method=method)
        else:
            bars = shared_bars(frames) if trim_borders else None
            if bars is None:
                result = self._calibrate_shared_frames(frames, camera, method, seed)
            else:
                trimmed = [trimmed_photo(item, bars) for item in frames]
                result = framed_calibration(self._calibrate_shared_frames(trimmed, camera, method, seed), bars,
                                            loaded[0].size)
        if len(frames) == len(loaded):
            return result
        evidence = {**(result.evidence or {}), "blank_frames": len(loaded) - len(frames)}
        return dataclasses.replace(result, evidence=evidence)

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
        bars: the uniform bars trimmed off the photo as given (:func:`~wildcam.framing.photo_bars`); then
            ``size`` and everything above are the trimmed photo's, and ``framed_size`` is the
            ``(width, height)`` of the photo as given. None when nothing was trimmed.
        chromatic: the photo's :func:`~wildcam.cues.chromatic.chromatic_centre`, measured with
            ``crop_lines`` and for every photo when :func:`wants_chromatic`; None when not measured
            or when it shows no lateral chromatic aberration.
        blank: why the photo shows nothing to calibrate from (:func:`~wildcam.content.blank_reason`:
            one colour, give or take the noise); None for a photo with content.
        jpeg_quality: the photo file's JPEG quality (:attr:`~wildcam.io.LoadedImage.jpeg_quality`),
            which says how far the trace's silence can be trusted (:func:`jpeg_caveat`).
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
    (:func:`~wildcam.content.blank_reason`) is staged as it is, with ``work.blank`` set."""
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
    found = (trace if trace is not None else detect_resampling(item.pixels)) if look else None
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
    those of the staged image. A blank photo (``work.blank``) gets :func:`blank_calibration`."""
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
            result = placed_principal_point(result, work.crop_lines, work.to_photo, chromatic=work.chromatic)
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
        evidence = {**(result.evidence or {}),
                    "resampling": {**work.trace.as_dict(), **jpeg_caveat(work.trace, work.jpeg_quality)}}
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
    with the card's field offset undone (:meth:`Calibrator.solve_field`); None when it fails."""
    try:
        return Calibrator.solve_field(field, cell_to_pixel, size, "full", seed=seed, **settings.solver_options())[1]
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


def _as_loaded(image: Any) -> LoadedImage:
    if isinstance(image, LoadedImage):
        loaded = image
    elif isinstance(image, (str, Path)):
        loaded = load_image(image)
    else:
        loaded = LoadedImage(pixels=_as_rgb(image), path=Path("<array>"))
    return check_image_size(loaded)


def _as_rgb(image: Any) -> np.ndarray:
    if isinstance(image, (str, Path)):
        return load_image(image).pixels
    if isinstance(image, LoadedImage):
        return image.pixels
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3 or array.dtype != np.uint8:
        raise ValueError(f"image must be a path or an (H, W, 3) uint8 RGB array, got {array.dtype} {array.shape}")
    return array
