"""The training data stream: deterministic batches of rendered views and augmented calibrated
photos, and the network inputs and targets made from them (:func:`make_batch`).

Each batch shares one long side and one aspect ratio so little is padded; every sample's K is
carried exactly through each edit to the network's output grid. Used by :mod:`wildcam.train`.
"""

from __future__ import annotations

import math
import signal
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import torch
from PIL import Image

from .camera import Intrinsics
from .data.augment import (
    AugmentConfig,
    PhotometricConfig,
    augment_image,
    crop,
    photometric_jitter,
    random_hflip,
    soften,
    undistort,
)
from .data.datasets import ImageRecord, load_image
from .data.panorama import Equirect, decoded_size, load_equirect, render_view
from .data.panorama_views import ViewConfig, ViewSpec, draw_focal_per_side, min_panorama_width, sample_view_params
from .incidence import incidence_field
from .model.preprocess import image_layout, output_grid_intrinsics, output_size, prepare_image, valid_output_size

if TYPE_CHECKING:
    from .training_config import TrainConfig

__all__ = [
    "TrainingBatch",
    "TrainingStream",
    "batch_valid_size",
    "make_batch",
    "photos_by_source",
    "training_batch",
    "training_batches",
    "view_config",
]


def view_config(options: dict[str, Any]) -> ViewConfig:
    """A :class:`ViewConfig` with ``options`` over its defaults (lists from JSON become tuples).

    Raises:
        ValueError: an option that ViewConfig does not have.
    """
    unknown = set(options) - set(ViewConfig.__dataclass_fields__)
    if unknown:
        raise ValueError(f"unknown view_options: {sorted(unknown)}")
    return ViewConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in options.items()})


def photos_by_source(records: list[ImageRecord]) -> list[list[int]]:
    """Indices into ``records`` grouped by top-level source (``"exif_consumer/canon"`` ->
    ``"exif_consumer"``), groups in sorted order of their names.

    >>> from wildcam.camera import Intrinsics
    >>> k = Intrinsics(100.0, 100.0, 49.5, 49.5, 100, 100)
    >>> names = [("a", "kitti"), ("b", "exif/x"), ("c", "exif/y"), ("d", "kitti")]
    >>> recs = [ImageRecord(Path(n), k, s) for n, s in names]
    >>> photos_by_source(recs)
    [[1, 2], [0, 3]]
    """
    groups: dict[str, list[int]] = {}
    for k, record in enumerate(records):
        groups.setdefault(record.source.split("/")[0], []).append(k)
    return [groups[name] for name in sorted(groups)]


def _long_side_fov(intr: Intrinsics) -> float:
    """A rendered view's field of view across its long side, degrees, at its larger focal
    (the view's nominal one: a centred principal point, as the training's FoV ranges mean it)."""
    return math.degrees(2.0 * math.atan(0.5 * max(intr.width, intr.height) / max(intr.fx, intr.fy)))


class TrainingStream:
    """Deterministic batches: batch ``step`` depends only on ``(seed, step)``."""

    def __init__(self, cfg: TrainConfig, panoramas: list[Path], calibrated: list[ImageRecord]) -> None:
        self.cfg = cfg
        self.panoramas = panoramas
        self.calibrated = calibrated
        self.view_config = view_config(cfg.view_options)
        self._pano_cache: dict[int, Equirect] = {}
        self._image_cache: dict[int, tuple[np.ndarray, Intrinsics]] = {}
        self._by_source = photos_by_source(calibrated)
        self._pano_widths: np.ndarray | None = None
        self.photometric = PhotometricConfig()

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without its caches of decoded panoramas and photos (a worker process decodes
        its own), which the batches do not depend on."""
        state = self.__dict__.copy()
        state["_pano_cache"], state["_image_cache"] = {}, {}
        return state

    def panorama_widths(self) -> np.ndarray:
        """``(n,)`` width of each panorama as :meth:`panorama` decodes it (from the file headers)."""
        if self._pano_widths is None:
            widths = []
            for path in self.panoramas:
                with Image.open(path) as im:
                    widths.append(decoded_size(im.width, im.height, self.cfg.pano_max_width)[0])
            self._pano_widths = np.asarray(widths, dtype=np.float64)
        return self._pano_widths

    def _panorama_for(self, rng: np.random.Generator, config: ViewConfig) -> tuple[int, float | None]:
        """``(panorama index, pre-drawn normalised focal or None)`` of the next view: with
        ``match_panorama_to_fov`` the focal is drawn first and the panorama uniformly among those
        fine enough for it (the finest when none is), else a uniformly random panorama."""
        if not self.cfg.match_panorama_to_fov:
            return int(rng.integers(len(self.panoramas))), None
        focal = draw_focal_per_side(rng, config)
        widths = self.panorama_widths()
        fine = np.flatnonzero(widths >= min_panorama_width(focal, config))
        if fine.size == 0:
            fine = np.flatnonzero(widths == widths.max())
        return int(fine[rng.integers(fine.size)]), focal

    def panorama(self, k: int) -> Equirect:
        if k not in self._pano_cache:
            self._pano_cache[k] = load_equirect(self.panoramas[k], max_width=self.cfg.pano_max_width)
        return self._pano_cache[k]

    def _aspect(self, rng: np.random.Generator) -> float:
        vc = self.view_config
        if rng.random() < vc.p_aspect_continuous:
            lo, hi = min(vc.aspects), max(vc.aspects)
            return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        weights = np.asarray(vc.aspect_weights, dtype=np.float64)
        return float(vc.aspects[rng.choice(len(vc.aspects), p=weights / weights.sum())])

    def _min_view_long_side(self, long_side: int) -> int:
        if self.cfg.max_view_upsampling is None:
            return min(self.view_config.min_long_side, long_side)
        return max(16, min(long_side, math.ceil(long_side / self.cfg.max_view_upsampling)))

    def view_spec(self, rng: np.random.Generator, long_side: int, aspect: float) -> tuple[int, ViewSpec]:
        """``(panorama index, view)`` of the next rendered view of a batch of ``long_side`` and
        ``aspect``, drawn from ``rng`` without decoding a panorama (its width comes from the file's
        header, as :meth:`panorama` would decode it)."""
        config = replace(
            self.view_config,
            long_side=long_side,
            aspects=(aspect,),
            aspect_weights=(1.0,),
            p_aspect_continuous=0.0,
            min_long_side=self._min_view_long_side(long_side),
        )
        k, focal = self._panorama_for(rng, config)
        return k, sample_view_params(rng, int(self.panorama_widths()[k]), config, focal=focal)

    def view_fovs(self, draws: int, seed: int = 0) -> np.ndarray:
        """``(draws,)`` fields of view (degrees across the long side) of rendered views drawn as the
        batches draw them (a long side and an aspect, then a view), at ``seed``: what the
        panoramas' resolutions let the training see, without rendering."""
        rng = np.random.default_rng([seed, 7])
        fovs = np.empty(draws)
        for i in range(draws):
            long_side = int(rng.choice(self.cfg.long_sides))
            fovs[i] = _long_side_fov(self.view_spec(rng, long_side, self._aspect(rng))[1].intr)
        return fovs

    def _view(self, rng: np.random.Generator, long_side: int, aspect: float) -> tuple[np.ndarray, Intrinsics]:
        k, spec = self.view_spec(rng, long_side, aspect)
        pano = self.panorama(k)
        image = render_view(pano, spec.intr, spec.R)
        if self.cfg.soften_wide_views > 0:
            fov = _long_side_fov(spec.intr)
            if rng.random() < self.cfg.soften_wide_views * min(1.0, max(0.0, (fov - 40.0) / 50.0)):
                image = soften(image, float(rng.uniform(*self.cfg.soften_range)))
        image, intr, _ = random_hflip(image, spec.intr, rng)
        return photometric_jitter(image, rng, self.photometric), intr

    def _photo(self, rng: np.random.Generator, long_side: int, aspect: float) -> tuple[np.ndarray, Intrinsics]:
        if self.cfg.balance_sources:
            members = self._by_source[int(rng.integers(len(self._by_source)))]
            k = members[int(rng.integers(len(members)))]
        else:
            k = int(rng.integers(len(self.calibrated)))
        if k not in self._image_cache:
            record = self.calibrated[k]
            image, intr = load_image(record.path), record.intr
            if record.dist is not None:
                image, intr = undistort(image, intr, record.dist)
            self._image_cache[k] = (image, intr)
        image, intr = self._image_cache[k]
        image, intr, _ = augment_image(
            image, intr, rng, AugmentConfig(long_side=long_side, p_resize_crop=self.cfg.real_edit_probability))
        # crop to the batch's aspect ratio at a random offset (exact: a crop only shifts c)
        h, w = image.shape[:2]
        cw, ch = (w, max(8, round(w / aspect))) if w / h < aspect else (max(8, round(h * aspect)), h)
        cw, ch = min(cw, w), min(ch, h)
        x0, y0 = int(rng.integers(w - cw + 1)), int(rng.integers(h - ch + 1))
        image, intr, _ = crop(image, intr, x0, y0, cw, ch)
        return image, intr

    def batch(self, step: int) -> tuple[int, list[tuple[np.ndarray, Intrinsics]]]:
        """``(long side, samples)`` of batch ``step``."""
        rng = np.random.default_rng([self.cfg.seed, step])
        long_side = int(rng.choice(self.cfg.long_sides))
        aspect = self._aspect(rng)
        samples = []
        for _ in range(self.cfg.batch_size):
            use_photo = self.calibrated and rng.random() < self.cfg.p_calibrated
            samples.append(self._photo(rng, long_side, aspect) if use_photo else self._view(rng, long_side, aspect))
        return long_side, samples


def make_batch(
    samples: list[tuple[np.ndarray, Intrinsics]], long_side: int, stride: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Network inputs and targets of a list of ``(image, K)``.

    Returns ``images (B, 3, Hc, Wc)``, ``tangents (B, 2, hc, wc)`` (true, on the output grid),
    ``mask (B, 1, hc, wc)`` (1 on cells inside the image) and ``grid_k (B, 4)`` = the output
    grid's ``(fx, fy, cx, cy)`` in cells. Every image is padded at the bottom/right only, to the
    largest padded size of the batch, which does not change its K.
    """
    prepared = [prepare_image(image, long_side) for image, _ in samples]
    wc = max(p.padded_size[0] for p in prepared)
    hc = max(p.padded_size[1] for p in prepared)
    images = torch.zeros(len(samples), 3, hc, wc)
    tangents = torch.zeros(len(samples), 2, hc // stride, wc // stride)
    mask = torch.zeros(len(samples), 1, hc // stride, wc // stride)
    grid_k = torch.zeros(len(samples), 4, dtype=torch.float64)
    for i, (prep, (_, intr)) in enumerate(zip(prepared, samples, strict=True)):
        _, hp, wp = prep.tensor.shape
        images[i, :, :hp, :wp] = prep.tensor
        grid = output_grid_intrinsics(prep, intr, stride)
        wo, ho = output_size(prep, stride)
        grid = grid.padded(right=wc // stride - wo, bottom=hc // stride - ho)
        field = incidence_field(grid, normalize=False)
        tangents[i] = torch.from_numpy(field[..., :2]).permute(2, 0, 1)
        wv, hv = valid_output_size(prep, stride)
        mask[i, :, :hv, :wv] = 1.0
        grid_k[i] = torch.tensor([grid.fx, grid.fy, grid.cx, grid.cy], dtype=torch.float64)
    return images, tangents, mask, grid_k


def batch_valid_size(samples: list[tuple[np.ndarray, Intrinsics]], long_side: int) -> torch.Tensor:
    """``(B, 2)`` width and height, in network-input pixels, of each sample's unpadded part in
    :func:`make_batch`'s images (what :meth:`IncidenceNet.forward_tangents` takes as ``valid_size``)."""
    sizes = [image_layout(image.shape[1], image.shape[0], long_side).resized_size for image, _ in samples]
    return torch.tensor(sizes, dtype=torch.float32)


@dataclass(frozen=True)
class TrainingBatch:
    """One training step's network inputs and targets (:func:`training_batch`).

    Attributes:
        step: the step it is for.
        long_side: the batch's long side (network-input pixels).
        images, tangents, mask, grid_k: :func:`make_batch`'s tensors.
        valid_size: :func:`batch_valid_size`, ``(B, 2)``.
    """

    step: int
    long_side: int
    images: torch.Tensor
    tangents: torch.Tensor
    mask: torch.Tensor
    grid_k: torch.Tensor
    valid_size: torch.Tensor

    def __len__(self) -> int:
        return int(self.images.shape[0])


def training_batch(stream: TrainingStream, step: int, stride: int) -> TrainingBatch:
    """Batch ``step`` of ``stream`` as tensors for a network of output ``stride``."""
    long_side, samples = stream.batch(step)
    images, tangents, mask, grid_k = make_batch(samples, long_side, stride)
    return TrainingBatch(step, long_side, images, tangents, mask, grid_k, batch_valid_size(samples, long_side))


class _StepBatches(torch.utils.data.Dataset):
    """Item ``i``: :func:`training_batch` of step ``first + i`` (for a DataLoader's workers)."""

    def __init__(self, stream: TrainingStream, stride: int, first: int, last: int) -> None:
        self.stream, self.stride, self.first, self.last = stream, stride, first, last

    def __len__(self) -> int:
        return max(0, self.last - self.first)

    def __getitem__(self, index: int) -> TrainingBatch:
        return training_batch(self.stream, self.first + index, self.stride)


def _quiet_worker(_worker_id: int) -> None:
    """A batch worker's set-up: one thread each, and SIGTERM / SIGINT left to the training
    process, which stops at the end of a step and saves (the workers are shut down with it)."""
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def training_batches(stream: TrainingStream, stride: int, first: int, last: int, workers: int = 0
                     ) -> Iterator[TrainingBatch]:
    """:func:`training_batch` of steps ``first`` .. ``last - 1``, in order.

    With ``workers`` > 0, that many spawned processes make them ahead of the training step
    (a torch DataLoader, two batches each in flight), so that a GPU does not wait for the CPU to
    render views: one thread renders about 56 images per second at the shipped sizes. Batch
    ``step`` depends only on the seed and the step, so the batches are the same whatever the
    number of workers. Should the workers fail (one killed, or the shared memory their batches
    pass through full, as a container may have little), the rest are made here, with a
    warning: a long unattended run goes on, only slower. Close the iterator (or let it go) to
    stop the workers.
    """
    done = first  # the first step not yet handed out
    if workers > 0:
        loader = torch.utils.data.DataLoader(
            _StepBatches(stream, stride, first, last), batch_size=None, shuffle=False, num_workers=workers,
            worker_init_fn=_quiet_worker, multiprocessing_context="spawn", prefetch_factor=2,
        )
        try:
            for batch in loader:
                yield batch
                done += 1
        except RuntimeError as exc:  # a worker that died, or shared memory that ran out
            warnings.warn(f"the batch workers failed ({exc}); making the batches here from step {done}",
                          RuntimeWarning, stacklevel=2)
    for step in range(done, last):
        yield training_batch(stream, step, stride)
