"""Training the incidence-field network: ``wildcam train --config CONFIG`` or :func:`train`.

Data: perspective views rendered from the panoramas (exact K, random FoV log-uniform in focal,
aspect ratios from portrait to 3.3:1, stretched and off-centre cameras, roll/pitch), plus
calibrated images given by source name, with the paper's resize-crop augmentation and
horizontal flips. Each batch shares one long side and one aspect ratio so little is padded;
every sample's K is carried exactly through each edit to the network's output grid.

Loss (per valid output cell, padded cells masked out):

* ``tangent``: L1 between predicted and true ray tangents ``(v1 / v3, v2 / v3)`` — the
  quantity the solvers threshold;
* ``focal``: per image and axis, the least-squares slope of the predicted tangents over the
  pixel coordinate against the true slope ``1 / f``, as a relative error — directly ``e_f``;
* ``centre``: the principal point implied by the same fits, in e_b units;
* ``cosine``: the paper's ``1 - cos`` between unit rays (small weight).

Validation: rendered views of held-out panoramas, and real photos of every calibrated source
not used for training (whole cameras held out), e_f per source with the 1-DoF and 4-DoF
solvers, logged with the number of images seen. Checkpoints every few minutes; a run resumes
from its last checkpoint (the data stream is a function of the step, so resuming is exact).
SIGTERM or Ctrl-C stops a run at the end of its current step with a checkpoint saved (a second
one stops it at once); rerunning the same config resumes there.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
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
from .data.datasets import ImageRecord, load_image, load_shared_sources
from .data.panorama import (
    Equirect,
    ViewConfig,
    decoded_size,
    draw_focal_per_side,
    load_equirect,
    min_panorama_width,
    panorama_paths,
    render_view,
    sample_view_params,
)
from .incidence import incidence_field
from .metrics import e_b, e_f
from .model.network import IncidenceNet
from .model.preprocess import image_layout, output_grid_intrinsics, output_size, prepare_image, valid_output_size
from .model.weights import load_network, save_network
from .solvers import CalibrationError

__all__ = ["TrainConfig", "train", "load_config"]


@dataclass
class TrainConfig:
    """Everything a run depends on. Paths are relative to the working directory."""

    name: str = "lite0"
    out_dir: str = "runs"
    panorama_root: str = "../shared/data/panoramas"
    calibrated_root: str = "../shared/data/calibrated"
    train_sources: list[str] = field(default_factory=lambda: ["cubefaces"])
    undistort_train_sources: bool = False  # also train on distorted sources, undistorted first
    p_calibrated: float = 0.1
    # Draw a calibrated photo's source (top-level folder, i.e. camera or collection) uniformly
    # first, then a photo of it, so that a long video of one camera does not outweigh the other
    # cameras. False (the runs up to session 24): every photo equally likely.
    balance_sources: bool = False
    # Probability that a calibrated photo gets the paper's edit (per-axis resize U(1, 2), cropped
    # back). 1 (the paper; all runs up to session 24): a real photo is never seen as it was taken,
    # only narrower than its camera and stretched, so "a real photo" itself becomes a cue to a
    # narrow, stretched field (MODEL.md, session 25). Below 1 the rest are seen whole, K exact.
    real_edit_probability: float = 1.0
    holdout_every: int = 10  # every n-th panorama (sorted) is held out for validation
    init_weights: str | None = None  # start from these weights (e.g. the shipped model)
    # IncidenceNet options over the defaults (or over init_weights' architecture): a module
    # they add to init_weights (e.g. ``global_slope``) starts from its own initialisation
    network_options: dict[str, Any] = field(default_factory=dict)
    stride: int = 4
    long_sides: list[int] = field(default_factory=lambda: [224, 256, 288, 320])
    # the long side the trained weights are meant to be run at (their card's ``long_side``, which
    # the Calibrator uses), and validated at
    inference_long_side: int = 320
    batch_size: int = 8
    steps: int = 6000
    max_minutes: float | None = None  # stop (and save) after this wall time
    lr: float = 5e-4
    encoder_lr_scale: float = 0.5
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    min_lr_ratio: float = 0.05
    w_tangent: float = 1.0
    w_focal: float = 1.0
    w_centre: float = 0.5
    w_cosine: float = 1.0
    freeze_encoder_bn: bool = True
    # Normalise the decoder with its running statistics in training too (eval-mode batch norms).
    # In train mode a decoder batch norm centres each batch by its own mean, and a batch has one
    # input shape, so the network learns to lean on a per-shape centring that eval mode (one
    # running mean for all shapes) does not give: the shipped weights' principal point moves by
    # the input's aspect at inference and not in training (MODEL.md, session 23). Frozen, the
    # loss sees the field that inference computes.
    freeze_decoder_bn: bool = False
    ema_decay: float = 0.998  # exponential moving average of the weights, validated and shipped
    freeze_encoder_blocks: int = 3  # stem + first n MBConv blocks (strides 2-4) stay ImageNet: 1.7x faster
    pano_max_width: int = 4096
    # Rendered views are never upsampled by more than this to the batch's long side: a coarse
    # panorama then gives only wide views instead of blurry narrow ones (blur would be a cue to
    # the focal length that real photos, always downscaled, do not have). None: 2x (session 1).
    max_view_upsampling: float | None = None
    # Narrow views zoom into the panoramas' own (soft) detail, so they look softer than wide ones:
    # a view is softened (down-up resize by U(soften_range)) with probability
    # soften_wide_views * clip((FoV_long - 40) / 50, 0, 1), i.e. wide views only.
    soften_wide_views: float = 0.0
    soften_range: tuple[float, float] = (1.3, 2.0)
    # ViewConfig fields over its defaults (e.g. ``p_stretch``, ``stretch_range``, ``p_offcentre``,
    # ``max_offcentre``): the distribution of the rendered views
    view_options: dict[str, Any] = field(default_factory=dict)
    # Draw a view's focal first and render it from a panorama fine enough for it. False (the
    # runs up to session 20): a random panorama, whose resolution then redraws narrow views wider
    # under ``max_view_upsampling`` -- with this folder's panoramas (most 1024-2048 px) 68 % of
    # the views were wider than 80 degrees and 5 % narrower than 40; matched, 38 % and 21 %
    # (a log-uniform focal over 25-120 degrees: 35 % and 24 %; MODEL.md, session 21).
    match_panorama_to_fov: bool = False
    val_every: int = 400
    val_images_per_source: int = 4
    val_views: int = 48
    ckpt_minutes: float = 8.0
    threads: int = 2
    device: str = "cpu"
    seed: int = 0

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir) / self.name


def load_config(path: str | Path) -> TrainConfig:
    """Read a JSON (or YAML, if PyYAML is installed) file of :class:`TrainConfig` fields."""
    path = Path(path)
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise RuntimeError("YAML configs need PyYAML: pip install 'wildcam[train]'") from None
        data = yaml.safe_load(text) or {}
    else:
        data = json.loads(text)
    known = set(TrainConfig.__dataclass_fields__)
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(unknown)}; valid: {sorted(known)}")
    return TrainConfig(**data)


def view_config(options: dict[str, Any]) -> ViewConfig:
    """A :class:`ViewConfig` with ``options`` over its defaults (lists from JSON become tuples).

    Raises:
        ValueError: an option that ViewConfig does not have.
    """
    unknown = set(options) - set(ViewConfig.__dataclass_fields__)
    if unknown:
        raise ValueError(f"unknown view_options: {sorted(unknown)}")
    return ViewConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in options.items()})


# ------------------------------------------------------------------------------------ data stream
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

    def _view(self, rng: np.random.Generator, long_side: int, aspect: float) -> tuple[np.ndarray, Intrinsics]:
        config = replace(
            self.view_config,
            long_side=long_side,
            aspects=(aspect,),
            aspect_weights=(1.0,),
            p_aspect_continuous=0.0,
            min_long_side=self._min_view_long_side(long_side),
        )
        k, focal = self._panorama_for(rng, config)
        pano = self.panorama(k)
        spec = sample_view_params(rng, pano.width, config, focal=focal)
        image = render_view(pano, spec.intr, spec.R)
        if self.cfg.soften_wide_views > 0:
            intr = spec.intr
            fov = math.degrees(2.0 * math.atan(0.5 * max(intr.width, intr.height) / max(intr.fx, intr.fy)))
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


# ------------------------------------------------------------------------------------------ loss
def _axis_fit(coord: torch.Tensor, t: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted least squares ``t = a coord + c`` per image over masked cells; ``(B,)`` each."""
    n = mask.sum(dim=(1, 2, 3)).clamp_min(1.0)
    cm = (mask * coord).sum(dim=(1, 2, 3)) / n
    tm = (mask * t).sum(dim=(1, 2, 3)) / n
    dc = coord - cm[:, None, None, None]
    a = (mask * dc * (t - tm[:, None, None, None])).sum(dim=(1, 2, 3)) / (mask * dc * dc).sum(dim=(1, 2, 3)).clamp_min(
        1e-9
    )
    return a, tm - a * cm


def field_lines(
    tangents: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-image least-squares lines ``tx = ax * col + bx`` and ``ty = ay * row + by`` of
    ``(B, 2, h, w)`` tangents over the masked cells (``col, row`` in cells); ``(B,)`` each."""
    B, _, h, w = tangents.shape
    xs = torch.arange(w, dtype=tangents.dtype, device=tangents.device).view(1, 1, 1, w).expand(B, 1, h, w)
    ys = torch.arange(h, dtype=tangents.dtype, device=tangents.device).view(1, 1, h, 1).expand(B, 1, h, w)
    ax, bx = _axis_fit(xs, tangents[:, :1], mask)
    ay, by = _axis_fit(ys, tangents[:, 1:], mask)
    return ax, bx, ay, by


def field_loss(
    pred: torch.Tensor, true: torch.Tensor, mask: torch.Tensor, grid_k: torch.Tensor, cfg: TrainConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts; ``pred``/``true`` are ``(B, 2, h, w)`` tangents."""
    n = mask.sum().clamp_min(1.0)
    tangent = ((pred - true).abs() * mask).sum() / (2 * n)
    ones = torch.ones_like(pred[:, :1])
    pred_rays = F.normalize(torch.cat([pred, ones], 1), dim=1)
    true_rays = F.normalize(torch.cat([true, ones], 1), dim=1)
    cosine = ((1.0 - (pred_rays * true_rays).sum(1, keepdim=True)) * mask).sum() / n
    fx, fy, cx, cy = (grid_k[:, k].to(pred.dtype) for k in range(4))
    ax, bx, ay, by = field_lines(pred, mask)
    focal = ((ax * fx - 1).abs() + (ay * fy - 1).abs()).mean() / 2
    # principal point: the fitted tangent at the true centre should be 0; times the true focal
    # that is the centre's shift in cells (to first order), here in e_b units (2 dc / size).
    wv = mask[:, 0].amax(dim=1).sum(dim=-1).clamp_min(1.0)  # valid width in cells
    hv = mask[:, 0].amax(dim=2).sum(dim=-1).clamp_min(1.0)
    shift_x = (ax * cx + bx) * fx * 2 / wv
    shift_y = (ay * cy + by) * fy * 2 / hv
    zero = torch.zeros_like(shift_x)
    centre = (
        F.smooth_l1_loss(shift_x, zero, beta=0.05, reduction="none")
        + F.smooth_l1_loss(shift_y, zero, beta=0.05, reduction="none")
    ).mean() / 2
    total = cfg.w_tangent * tangent + cfg.w_focal * focal + cfg.w_centre * centre + cfg.w_cosine * cosine
    parts = {
        k: float(v.detach())
        for k, v in (("tangent", tangent), ("focal", focal), ("centre", centre), ("cosine", cosine))
    }
    return total, parts


# ------------------------------------------------------------------------------------ validation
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
        if name.split("/")[0] in cfg.train_sources or name in cfg.train_sources:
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
    """Per-source mean e_f (1-DoF and 4-DoF) and e_b (4-DoF), their mean over sources, and the
    median signed focal ratio."""
    from .calibrator import Calibrator  # the one field -> K path, shared with inference

    calibrator = Calibrator(network=network, long_side=long_side)
    per_source: dict[str, dict[str, list[float]]] = {}
    fields = calibrator.predict_fields([image for _, image, _ in data.items])
    for (source, image, truth), (field_, cell_to_pixel) in zip(data.items, fields, strict=True):
        stats = per_source.setdefault(
            source, {"e_f_simple": [], "e_f_full": [], "e_b_full": [], "ratio": [], "failed": []}
        )
        size = (image.shape[1], image.shape[0])
        for camera, key in (("simple", "e_f_simple"), ("full", "e_f_full")):
            try:
                _, full, simple = Calibrator.solve_field(field_, cell_to_pixel, size, camera)
                est = (simple if camera == "simple" else full).intrinsics
                stats["failed"].append(0.0)
            except CalibrationError:  # counted, and scored as the FoV-60 guess
                est = Intrinsics.from_fov(60.0, *size)
                stats["failed"].append(1.0)
            stats[key].append(e_f(est, truth))
            if camera == "full":
                stats["e_b_full"].append(e_b(est, truth))
            else:
                stats["ratio"].append(est.fx / truth.fx)
    table = {
        s: {k: float(np.mean(v)) if k != "ratio" else float(np.median(v)) for k, v in d.items()}
        for s, d in per_source.items()
    }
    keys = ("e_f_simple", "e_f_full", "e_b_full", "failed")
    summary = {k: float(np.mean([t[k] for t in table.values()])) for k in keys}
    return {"per_source": table, **summary}


# ---------------------------------------------------------------------------------------- train
def initial_network(cfg: TrainConfig) -> IncidenceNet:
    """The network a run starts from: ImageNet encoder, or ``init_weights`` with
    ``network_options`` applied. Keys of ``init_weights`` must all load; the only keys allowed
    to be missing are those of modules the options add."""
    if not cfg.init_weights:
        return IncidenceNet(pretrained=True, stride=cfg.stride, **cfg.network_options)
    loaded, _ = load_network(cfg.init_weights, verify=False)
    config = {**loaded.config, **cfg.network_options}
    if config == loaded.config:
        return loaded
    network = IncidenceNet.from_config(config)
    added = set(network.state_dict()) - set(loaded.state_dict())
    try:
        result = network.load_state_dict(loaded.state_dict(), strict=False)
    except RuntimeError as exc:  # a shape mismatch
        raise ValueError(f"network_options {cfg.network_options} change modules of {cfg.init_weights}: {exc}") from None
    if result.unexpected_keys or set(result.missing_keys) - added:
        raise ValueError(
            f"network_options {cfg.network_options} change modules of {cfg.init_weights}: "
            f"missing {sorted(set(result.missing_keys) - added)}, unexpected {sorted(result.unexpected_keys)}"
        )
    return network


def _freeze_early_encoder(network: IncidenceNet, n_blocks: int) -> None:
    """Stop gradients through the stem and the first ``n_blocks`` encoder blocks."""
    frozen = ("encoder._conv_stem.", "encoder._bn0.", *(f"encoder._blocks.{i}." for i in range(n_blocks)))
    for name, param in network.named_parameters():
        if n_blocks > 0 and name.startswith(frozen):
            param.requires_grad_(False)


def _param_groups(network: IncidenceNet, cfg: TrainConfig) -> list[dict[str, Any]]:
    trainable = [(n, p) for n, p in network.named_parameters() if p.requires_grad]
    encoder = [p for n, p in trainable if n.startswith("encoder.")]
    rest = [p for n, p in trainable if not n.startswith("encoder.")]
    return [{"params": encoder, "lr": cfg.lr * cfg.encoder_lr_scale}, {"params": rest, "lr": cfg.lr}]


def _lr_factor(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    progress = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def _set_train_mode(network: IncidenceNet, freeze_encoder_bn: bool, freeze_decoder_bn: bool = False) -> None:
    """``network.train()``, with the encoder's and/or the decoder's batch norms kept in eval mode."""
    network.train()
    for name, module in network.named_modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            in_encoder = name.startswith("encoder.")
            if (freeze_encoder_bn and in_encoder) or (freeze_decoder_bn and not in_encoder):
                module.eval()


class WeightAverage:
    """Exponential moving average of a network's floating-point state (parameters and BN
    statistics); integer buffers are copied. ``network()`` is an eval copy with the average."""

    def __init__(self, network: IncidenceNet, decay: float, state: dict[str, torch.Tensor] | None = None) -> None:
        self.decay = decay
        self.config = dict(network.config)
        source = state if state is not None else network.state_dict()
        self.state = {
            k: v.detach().clone().float() if v.is_floating_point() else v.detach().clone() for k, v in source.items()
        }

    @torch.no_grad()
    def update(self, network: IncidenceNet) -> None:
        for key, value in network.state_dict().items():
            average = self.state[key]
            if value.is_floating_point():
                average.mul_(self.decay).add_(value.detach().float(), alpha=1.0 - self.decay)
            else:
                average.copy_(value)

    def network(self) -> IncidenceNet:
        copy = IncidenceNet.from_config(self.config)
        copy.load_state_dict(self.state, strict=True)
        return copy.eval()


def _log(run_dir: Path, record: dict[str, Any]) -> None:
    with open(run_dir / "log.jsonl", "a") as handle:
        handle.write(json.dumps(record) + "\n")


def _progress(step: int, total: int, images: int, rate: float, parts: dict[str, float]) -> str:
    width = 24
    done = int(width * step / max(1, total))
    losses = " ".join(f"{k}={v:.4f}" for k, v in parts.items())
    return f"[{'#' * done}{'.' * (width - done)}] step {step}/{total} images {images} {rate:.1f} img/s {losses}"


@dataclass
class StopRequest:
    """Set by :func:`stop_on_signal` when SIGTERM or SIGINT arrives."""

    requested: bool = False
    signal_name: str = ""


@contextmanager
def stop_on_signal() -> Iterator[StopRequest]:
    """Within the block, the first SIGTERM / SIGINT sets ``requested`` instead of killing the
    process, and puts the previous handlers back so that a second one acts at once. Handlers are
    restored on exit. Outside the main thread (where Python cannot install handlers) nothing is
    caught."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    caught = (signal.SIGTERM, signal.SIGINT)
    previous = {sig: signal.getsignal(sig) for sig in caught}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    def handle(signum: int, _frame: Any) -> None:
        request.requested, request.signal_name = True, signal.Signals(signum).name
        restore()

    for sig in caught:
        if previous[sig] is not signal.SIG_IGN:  # a background job's ignored SIGINT stays ignored
            signal.signal(sig, handle)
    try:
        yield request
    finally:
        restore()


def train(cfg: TrainConfig) -> Path:
    """Run (or resume) training; returns the path of the last checkpoint."""
    with stop_on_signal() as stop:
        return _train(cfg, stop)


def _train(cfg: TrainConfig, stop: StopRequest) -> Path:
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # module init only; the data stream has its own generators
    device = torch.device(cfg.device)
    run_dir = cfg.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(asdict(cfg), indent=2))

    all_panoramas = panorama_paths(cfg.panorama_root)
    held_out = all_panoramas[:: cfg.holdout_every]
    train_panoramas = [p for p in all_panoramas if p not in held_out]
    sources = load_shared_sources(cfg.calibrated_root, include_distorted=cfg.undistort_train_sources)
    calibrated = [r for name, recs in sources.items() if name.split("/")[0] in cfg.train_sources for r in recs]
    stream = TrainingStream(cfg, train_panoramas, calibrated)
    val_real = real_validation_set(cfg)
    val_views = view_validation_set(cfg, held_out)

    network = initial_network(cfg)
    network.to(device).to(memory_format=torch.channels_last)
    _freeze_early_encoder(network, cfg.freeze_encoder_blocks)
    optimizer = torch.optim.AdamW(_param_groups(network, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay)
    base_lrs = [g["lr"] for g in optimizer.param_groups]

    step, images_seen = 0, 0
    checkpoint = run_dir / "last.pt"
    average = None
    if checkpoint.exists():
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
        network.load_state_dict(state["model"], strict=True)
        optimizer.load_state_dict(state["optimizer"])
        step, images_seen = int(state["step"]), int(state["images_seen"])
        if cfg.ema_decay > 0:
            average = WeightAverage(network, cfg.ema_decay, state.get("average"))
        print(f"resumed {checkpoint} at step {step} ({images_seen} images seen)")
    elif cfg.ema_decay > 0:
        average = WeightAverage(network, cfg.ema_decay)

    def shipped_network() -> IncidenceNet:
        return average.network() if average is not None else network

    def save() -> None:
        tmp = checkpoint.with_suffix(".tmp")
        state = {
            "model": network.state_dict(),
            "optimizer": optimizer.state_dict(),
            "step": step,
            "images_seen": images_seen,
        }
        if average is not None:
            state["average"] = average.state
        torch.save(state, tmp)
        tmp.replace(checkpoint)
        meta = {
            "images_seen": images_seen,
            "step": step,
            "long_side": cfg.inference_long_side,
            "run": cfg.name,
            "ema_decay": cfg.ema_decay if average is not None else 0.0,
        }
        save_network(shipped_network(), run_dir / "model.pt", meta)

    def validate() -> None:
        record = {"step": step, "images_seen": images_seen, "time": time.time()}
        evaluated = shipped_network()
        for name, data in (("real", val_real), ("views", val_views)):
            result = evaluate(evaluated, data, long_side=cfg.inference_long_side)
            record[name] = result
            print(
                f"  val {name}: e_f simple {result['e_f_simple']:.3f} full {result['e_f_full']:.3f} "
                f"e_b full {result['e_b_full']:.3f} failed {result['failed']:.2f} (images seen {images_seen})",
                flush=True,
            )
        _log(run_dir, record)

    start, last_ckpt, last_print = time.time(), time.time(), time.time()
    window_images, window_start = 0, time.time()
    if step == 0:
        validate()
    while step < cfg.steps:
        if stop.requested:
            print(f"{stop.signal_name}: stopping at step {step} ({images_seen} images seen), saving {checkpoint}")
            break
        if cfg.max_minutes is not None and time.time() - start > 60 * cfg.max_minutes:
            print(f"time budget of {cfg.max_minutes} min reached at step {step}")
            break
        long_side, samples = stream.batch(step)
        images, tangents, mask, grid_k = make_batch(samples, long_side, network.stride)
        images = images.to(device).contiguous(memory_format=torch.channels_last)
        tangents, mask, grid_k = tangents.to(device), mask.to(device), grid_k.to(device)
        for group, base in zip(optimizer.param_groups, base_lrs, strict=True):
            group["lr"] = base * _lr_factor(step, cfg)
        _set_train_mode(network, cfg.freeze_encoder_bn, cfg.freeze_decoder_bn)
        valid = batch_valid_size(samples, long_side).to(device) if network.uses_valid_size else None
        pred = network.forward_tangents(images, valid)
        loss, parts = field_loss(pred, tangents, mask, grid_k, cfg)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(network.parameters(), 5.0)
        optimizer.step()
        if average is not None:
            average.update(network)
        step += 1
        images_seen += len(samples)
        window_images += len(samples)
        if time.time() - last_print > 30:
            rate = window_images / (time.time() - window_start)
            print(_progress(step, cfg.steps, images_seen, rate, parts), flush=True)
            _log(
                run_dir,
                {"step": step, "images_seen": images_seen, "loss": float(loss.detach()), **parts, "img_per_s": rate},
            )
            last_print, window_images, window_start = time.time(), 0, time.time()
        if step % cfg.val_every == 0:
            validate()
        if time.time() - last_ckpt > 60 * cfg.ckpt_minutes:
            save()
            last_ckpt = time.time()
    save()
    if not stop.requested:  # a stopped run is left as it is, its validation to the resumed run
        validate()
    return checkpoint


def iterate_config_overrides(pairs: list[str]) -> Iterator[tuple[str, Any]]:
    """``key=value`` strings (values parsed as JSON when possible) for CLI overrides."""
    for pair in pairs:
        key, _, value = pair.partition("=")
        try:
            yield key, json.loads(value)
        except json.JSONDecodeError:
            yield key, value
