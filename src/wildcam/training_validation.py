"""Validation during training: fixed held-out images (real photos of cameras not trained on,
rendered views of held-out panoramas) and their per-source e_f / e_b through the one field -> K
path of inference (:func:`evaluate`), and how far the field follows a crop (``crop_exponent``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .camera import Intrinsics
from .data.augment import PhotometricConfig, centred_crop
from .data.datasets import load_image, load_shared_sources
from .metrics import e_b, e_f
from .model.network import IncidenceNet
from .solvers import CalibrationError
from .training_data import TrainingStream

if TYPE_CHECKING:
    from .training_config import TrainConfig

__all__ = ["CROP_CHECK_FRACTION", "ValidationSet", "evaluate", "real_validation_set", "view_validation_set"]

#: the centred crop (fraction of each side) on which :func:`evaluate` checks the field's invariance
CROP_CHECK_FRACTION = 0.7


@dataclass
class ValidationSet:
    """Fixed images with true K: ``items`` is a list of ``(source, image, K)``."""

    items: list[tuple[str, np.ndarray, Intrinsics]]


def real_validation_set(cfg: TrainConfig) -> ValidationSet:
    """Up to ``val_images_per_source`` evenly spaced photos of every undistorted calibrated
    source that is not a training source."""
    sources = load_shared_sources(cfg.calibrated_root)
    items = []
    for name, records in sorted(sources.items()):
        if cfg.trains_on(name):
            continue
        picks = np.linspace(0, len(records) - 1, min(cfg.val_images_per_source, len(records))).round().astype(int)
        for k in sorted(set(picks.tolist())):
            items.append((name, load_image(records[k].path), records[k].intr))
    return ValidationSet(items)


def view_validation_set(cfg: TrainConfig, panoramas: list[Path]) -> ValidationSet:
    stream = TrainingStream(replace(cfg, soften_wide_views=0.0), panoramas, [])
    stream.photometric = PhotometricConfig(p_gray=0.0, p_blur=0.0, p_noise=0.0, p_jpeg=0.0)
    rng = np.random.default_rng([cfg.seed, 999_999])
    items = []
    for _ in range(cfg.val_views):
        image, intr = stream._view(rng, 320, stream._aspect(rng))
        items.append(("views", image, intr))
    return ValidationSet(items)


def evaluate(network: IncidenceNet, data: ValidationSet, long_side: int = 320) -> dict[str, Any]:
    """Per-source mean e_f (1-DoF and 4-DoF) and e_b (4-DoF), their mean over sources, the
    median signed focal ratio, and ``crop_exponent``: the mean of
    ``log(f_crop / f_whole) / log(CROP_CHECK_FRACTION)`` of the field's 1-DoF focals on each image
    and on its centred crop (:data:`CROP_CHECK_FRACTION`). A crop keeps the focal, so an
    invariant field scores 0; 1 is a field that reads any view as one of the same field of view.
    The shipped model scores 0.38 on six photos of each benchmark folder (0.17-0.69 per folder;
    docs/model_history.md, "Session 45")."""
    from .calibrator import Calibrator  # the one field -> K path, shared with inference

    calibrator = Calibrator(network=network, long_side=long_side, device=next(network.parameters()).device)
    per_source: dict[str, dict[str, list[float]]] = {}
    fields = calibrator.predict_fields([image for _, image, _ in data.items])
    crops = [centred_crop(image, truth, CROP_CHECK_FRACTION)[0] for _, image, truth in data.items]
    crop_fields = calibrator.predict_fields(crops)
    for (source, image, truth), (field_, cell_to_pixel), crop, (crop_field, crop_to_pixel) in zip(
        data.items, fields, crops, crop_fields, strict=True
    ):
        stats = per_source.setdefault(
            source, {"e_f_simple": [], "e_f_full": [], "e_b_full": [], "ratio": [], "failed": [], "crop_exponent": []}
        )
        size = (image.shape[1], image.shape[0])
        whole_focal = None  # the 1-DoF focal that the crop's is compared with
        for camera, key in (("simple", "e_f_simple"), ("full", "e_f_full")):
            try:
                _, full, simple = Calibrator.solve_field(field_, cell_to_pixel, size, camera)
                est = (simple if camera == "simple" else full).intrinsics
                stats["failed"].append(0.0)
                if camera == "simple":
                    whole_focal = est.fx
            except CalibrationError:  # counted, and scored as the FoV-60 guess
                est = Intrinsics.from_fov(60.0, *size)
                stats["failed"].append(1.0)
            stats[key].append(e_f(est, truth))
            if camera == "full":
                stats["e_b_full"].append(e_b(est, truth))
            else:
                stats["ratio"].append(est.fx / truth.fx)
        crop_focal = _simple_focal(crop_field, crop_to_pixel, (crop.shape[1], crop.shape[0]))
        if whole_focal is not None and crop_focal is not None:
            stats["crop_exponent"].append(math.log(crop_focal / whole_focal) / math.log(CROP_CHECK_FRACTION))
    table = {
        s: {k: (float(np.mean(v)) if k != "ratio" else float(np.median(v))) if v else math.nan for k, v in d.items()}
        for s, d in per_source.items()
    }
    keys = ("e_f_simple", "e_f_full", "e_b_full", "failed", "crop_exponent")
    summary = {k: _mean_of_finite([t[k] for t in table.values()]) for k in keys}
    return {"per_source": table, **summary}


def _mean_of_finite(values: list[float]) -> float:
    """The mean of the finite ``values`` (a source without any measurement is NaN), NaN if none."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _simple_focal(field: np.ndarray, cell_to_pixel: np.ndarray, size: tuple[int, int]) -> float | None:
    """The field's 1-DoF focal (pixels) for an image of ``size``, or None when no camera fits."""
    from .calibrator import Calibrator

    try:
        simple = Calibrator.solve_field(field, cell_to_pixel, size, "simple")[2]
    except CalibrationError:
        return None
    return None if simple is None else simple.intrinsics.fx
