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
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .calibration import Calibration
from .camera import Intrinsics
from .camera_choice import quarter_turned_choice
from .content import MIN_IMAGE_SIDE, blank_reason, check_image_size
from .cues.resampling import ResamplingTrace
from .cues.vanishing import VanishingPointResult, estimate_from_vanishing_points
from .field_calibration import (
    CAMERA_MODELS,
    METHODS,
    CalibrationSettings,
    calibrate_from_field,
    field_answers_alone,
    field_piece,
    fuse_intrinsics,
    solve_field,
)
from .framing import file_calibration, framed_calibration, shared_bars, trimmed_photo
from .fusion import FocalEvidence, FusionSettings, fuse_focal
from .io import LoadedImage, load_image, rgb_pixels
from .model.field_offset import FieldOffset
from .model.inference import fold_batchnorm
from .model.network import IncidenceNet
from .model.preprocess import (
    ImageLayout,
    PreparedImage,
    normalised_batch,
    output_grid_transform,
    resize_for_network,
    stack_prepared,
    turned_for_network,
    valid_output_size,
)
from .model.weights import load_network
from .solvers import CalibrationError
from .staging import (
    PhotoWork,
    blank_calibration,
    copy_4dof,
    finish_photo,
    refocused_at_placed_centre,
    stage_photo,
    trace_for_calibration,
    wants_chromatic,
)

__all__ = [  # the names moved to field_calibration and staging stay importable from here
    "CAMERA_MODELS",
    "METHODS",
    "MIN_IMAGE_SIDE",
    "Calibration",
    "CalibrationSettings",
    "Calibrator",
    "PhotoWork",
    "blank_calibration",
    "calibrate_from_field",
    "check_image_size",
    "copy_4dof",
    "field_answers_alone",
    "field_piece",
    "finish_photo",
    "fuse_intrinsics",
    "refocused_at_placed_centre",
    "solve_field",
    "stage_photo",
    "trace_for_calibration",
    "wants_chromatic",
]

#: a shared calibration fuses at most this many frames' vanishing points (the most trusted)
MAX_SHARED_VP_EVIDENCE = 100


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
        return self.predict_resized([resize_for_network(image, self.long_side) for image in images])

    def predict_resized(self, resized: Sequence[tuple[ImageLayout, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_fields` of images already resized for the network
        (:func:`~wildcam.model.preprocess.resize_for_network`'s ``(layout, resized)`` at this
        calibrator's ``long_side``, e.g. in worker processes): their uint8 pixels go to the
        calibrator's device and are normalised there (:func:`~wildcam.model.preprocess.normalised_batch`)."""
        layouts = [layout for layout, _ in resized]
        return self._predict(layouts, lambda indices: normalised_batch([resized[i] for i in indices], self.device))

    def predict_prepared(self, prepared: Sequence[PreparedImage]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`predict_fields` of images already prepared (:func:`~wildcam.model.preprocess.prepare_image`
        at this calibrator's ``long_side``)."""

        def batch_of(indices: list[int]) -> torch.Tensor:
            batch = stack_prepared([prepared[i] for i in indices]).to(self.device)
            return batch.contiguous(memory_format=torch.channels_last)

        return self._predict([prep.layout for prep in prepared], batch_of)

    @torch.inference_mode()
    def _predict(
        self, layouts: Sequence[ImageLayout], batch_of: Callable[[list[int]], torch.Tensor]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The fields of images with these ``layouts``, one network pass per padded size;
        ``batch_of(indices)`` gives those images' ``(B, 3, Hp, Wp)`` input on the device."""
        out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(layouts)
        groups: dict[tuple[int, int], list[int]] = {}
        for index, layout in enumerate(layouts):
            groups.setdefault(layout.padded_size, []).append(index)
        was_training = self.network.training
        if was_training:  # eval() and train() walk every module: about 2 ms a photo together
            self.network.eval()
        try:
            for indices in groups.values():
                rays = self._network_rays(batch_of(indices), [layouts[i].resized_size for i in indices])
                for row, index in enumerate(indices):
                    out[index] = self._crop_valid(rays[row], layouts[index])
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
        return self.predict_resized([turned_for_network(*pair) for pair in resized])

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

    #: the solvers a camera choice needs (:func:`wildcam.field_calibration.solve_field`)
    solve_field = staticmethod(solve_field)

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
        """Calibrate one image: a path, a :class:`~wildcam.io.LoadedImage`, or a PIL image or uint8
        array (RGB, RGBA or grey; :func:`~wildcam.io.rgb_pixels`). ``trace``: its resampling trace
        when already detected (not detected again). See :meth:`calibrate_batch`."""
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
            images: paths, :class:`~wildcam.io.LoadedImage`, PIL images or uint8 arrays (RGB, RGBA
                or grey; :func:`~wildcam.io.rgb_pixels`: their pixels as given). A JPEG over the
                pixel limit (:data:`~wildcam.io.DEFAULT_MAX_PIXELS`, 80 MP) is decoded at 1/2,
                1/4 or 1/8 (``load_image(..., reduce_large_jpeg=True)``), calibrated so, and its
                K mapped to the file's pixels (``evidence["decoded"]``), as for any
                :class:`~wildcam.io.LoadedImage` with a ``decode_scale``.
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
        sizes = {item.file_size for item in loaded}
        if len(sizes) != 1:
            raise ValueError(f"shared-camera images must have one size, got {sorted(sizes)}")
        scales = {item.decode_scale for item in loaded}
        if len(scales) != 1:
            raise ValueError(f"shared-camera images must be decoded at one scale, got 1/{sorted(scales)}")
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
        if loaded[0].decode_scale > 1:
            result = file_calibration(result, loaded[0].decode_scale, loaded[0].file_size)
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
        K is for ``item.pixels`` (a JPEG decoded smaller than its file: for the decoded pixels,
        unlike :meth:`calibrate`). See :func:`calibrate_from_field`."""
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


def _as_loaded(image: Any) -> LoadedImage:
    if isinstance(image, LoadedImage):
        loaded = image
    elif isinstance(image, (str, Path)):
        loaded = load_image(image, reduce_large_jpeg=True)  # K is mapped back to the file (finish_photo)
    else:
        loaded = LoadedImage(pixels=_as_rgb(image), path=Path("<array>"))
    return check_image_size(loaded)


def _as_rgb(image: Any) -> np.ndarray:
    if isinstance(image, (str, Path)):
        return load_image(image).pixels
    if isinstance(image, LoadedImage):
        return image.pixels
    return rgb_pixels(image)
