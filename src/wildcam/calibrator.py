"""The calibrator: photo -> network incidence field -> solvers -> intrinsics.

>>> cal = Calibrator()                                  # doctest: +SKIP
>>> res = cal.calibrate("photo.jpg")                    # doctest: +SKIP
>>> res.intrinsics.K                                    # doctest: +SKIP

No hidden state: options are arguments of :meth:`Calibrator.calibrate`, the network is in eval
mode and never changes, and every random draw comes from the ``seed`` argument.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .camera import Intrinsics
from .io import LoadedImage, load_image
from .model.network import IncidenceNet
from .model.preprocess import ImageLayout, output_grid_transform, prepare_image, stack_prepared, valid_output_size
from .model.weights import load_network
from .solvers import CalibrationError, SolverResult, solve_1dof, solve_4dof

__all__ = ["Calibrator", "Calibration", "CAMERA_MODELS", "choose_camera_model"]

CAMERA_MODELS = ("auto", "simple", "full")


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
        full: the 4-DoF solve (None if it failed).
        simple: the 1-DoF solve (None if it failed or was not asked for).
    """

    intrinsics: Intrinsics
    camera_model: str
    requested: str
    inlier_ratio: float
    field: np.ndarray
    cell_to_pixel: np.ndarray
    full: SolverResult | None
    simple: SolverResult | None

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
            "inlier_ratio": self.inlier_ratio,
            "fov_x": k.fov_x,
            "fov_y": k.fov_y,
        }


def choose_camera_model(
    full: SolverResult | None,
    simple: SolverResult | None,
    *,
    max_aspect_deviation: float = 0.12,
    max_centre_deviation: float = 0.2,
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
    k = full.intrinsics
    aspect = abs(math.log(k.fx / k.fy))
    centre = max(2 * abs(k.cx - (k.width - 1) / 2) / k.width, 2 * abs(k.cy - (k.height - 1) / 2) / k.height)
    return "full" if aspect > max_aspect_deviation or centre > max_centre_deviation else "simple"


class Calibrator:
    """Calibrate photos with the learned incidence field.

    Args:
        weights: a checkpoint path, or None for the shipped model (sha256-checked).
        device: ``"cpu"``, ``"cuda"`` or a ``torch.device``.
        long_side: network input long side in pixels; None uses the model's trained default.
        network: an already built :class:`IncidenceNet` (e.g. during training); overrides
            ``weights``.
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
        if network is None:
            network, meta = load_network(weights, device=self.device)
            default_long_side = int(meta.get("long_side", 320))
        else:
            default_long_side = 320
        self.network = network
        self.long_side = int(long_side or default_long_side)
        self.stride = int(network.stride)

    # -------------------------------------------------------------- the network
    @torch.inference_mode()
    def predict_fields(self, images: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Predicted fields of RGB uint8 images.

        Returns, per image, ``(field, cell_to_pixel)``: ``(h, w, 3)`` float32 unit rays on the
        valid part of the output grid, and the 3x3 map from grid cells to image pixels.
        Images sharing a padded input size run as one batch.
        """
        prepared = [prepare_image(image, self.long_side) for image in images]
        out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(prepared)
        groups: dict[tuple[int, int], list[int]] = {}
        for index, prep in enumerate(prepared):
            groups.setdefault(prep.padded_size, []).append(index)
        was_training = self.network.training
        self.network.eval()
        try:
            for indices in groups.values():
                batch = stack_prepared([prepared[i] for i in indices]).to(self.device)
                batch = batch.contiguous(memory_format=torch.channels_last)
                rays = self.network(batch).permute(0, 2, 3, 1).float().cpu().numpy()
                for row, index in enumerate(indices):
                    out[index] = self._crop_valid(rays[row], prepared[index].layout)
        finally:
            self.network.train(was_training)
        return out  # type: ignore[return-value]

    def _crop_valid(self, rays: np.ndarray, layout: ImageLayout) -> tuple[np.ndarray, np.ndarray]:
        wo, ho = valid_output_size(layout, self.stride)
        cell_to_pixel = np.linalg.inv(output_grid_transform(layout, self.stride))
        return np.ascontiguousarray(rays[:ho, :wo]), cell_to_pixel

    # -------------------------------------------------------------- the solvers
    @staticmethod
    def solve_field(
        field: np.ndarray,
        cell_to_pixel: np.ndarray,
        image_size: tuple[int, int],
        camera: str = "auto",
        *,
        seed: int = 0,
    ) -> tuple[str, SolverResult | None, SolverResult | None]:
        """Run the solvers a ``camera`` choice needs; returns ``(chosen model, full, simple)``.

        Raises:
            CalibrationError: no solver found a consistent camera.
        """
        if camera not in CAMERA_MODELS:
            raise ValueError(f"camera must be one of {CAMERA_MODELS}, got {camera!r}")
        kwargs = dict(seed=seed, cell_to_pixel=cell_to_pixel, image_size=image_size)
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
        if full is None and simple is None:
            raise CalibrationError("; ".join(errors))
        chosen = choose_camera_model(full, simple) if camera == "auto" else camera
        return chosen, full, simple

    # -------------------------------------------------------------- public API
    def calibrate(self, image: Any, camera: str = "auto", *, seed: int = 0) -> Calibration:
        """Calibrate one image: a path, a :class:`~wildcam.io.LoadedImage` or an ``(H, W, 3)``
        uint8 RGB array. See :meth:`calibrate_batch`."""
        return self.calibrate_batch([image], camera, seed=seed)[0]

    def calibrate_batch(self, images: Sequence[Any], camera: str = "auto", *, seed: int = 0) -> list[Calibration]:
        """Calibrate several images (network batched where sizes allow).

        Raises:
            CalibrationError: for the first image whose field gives no consistent camera.
            wildcam.io.ImageLoadError: for an unreadable path.
        """
        if camera not in CAMERA_MODELS:
            raise ValueError(f"camera must be one of {CAMERA_MODELS}, got {camera!r}")
        arrays = [_as_rgb(image) for image in images]
        results = []
        for array, (field, cell_to_pixel) in zip(arrays, self.predict_fields(arrays), strict=True):
            size = (array.shape[1], array.shape[0])
            chosen, full, simple = self.solve_field(field, cell_to_pixel, size, camera, seed=seed)
            solve = full if chosen == "full" else simple
            assert solve is not None
            results.append(
                Calibration(solve.intrinsics, chosen, camera, solve.inlier_ratio, field, cell_to_pixel, full, simple)
            )
        return results


def _as_rgb(image: Any) -> np.ndarray:
    if isinstance(image, (str, Path)):
        return load_image(image).pixels
    if isinstance(image, LoadedImage):
        return image.pixels
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3 or array.dtype != np.uint8:
        raise ValueError(f"image must be a path or an (H, W, 3) uint8 RGB array, got {array.dtype} {array.shape}")
    return array
