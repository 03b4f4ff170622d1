"""Training the incidence-field network: ``wildcam train --config CONFIG`` or :func:`train`.

Data: perspective views rendered from the panoramas (exact K, random FoV log-uniform in focal,
aspect ratios from portrait to 3.3:1, stretched and off-centre cameras, roll/pitch), plus
calibrated images given by source name, with the paper's resize-crop augmentation and
horizontal flips. Each batch shares one long side and one aspect ratio so little is padded;
every sample's K is carried exactly through each edit to the network's output grid.

Loss: :func:`wildcam.training_loss.field_loss` (tangents, per-image focal and centre fits, cosine).

Validation: rendered views of held-out panoramas, and real photos of every calibrated source
not used for training (whole cameras held out), e_f per source with the 1-DoF and 4-DoF
solvers, logged with the number of images seen. Checkpoints every few minutes; a run resumes
from its last checkpoint (the data stream is a function of the step, so resuming is exact).
SIGTERM or Ctrl-C stops a run at the end of its current step with a checkpoint saved (a second
one stops it at once); rerunning the same config resumes there. With ``data_workers``, spawned
processes make the batches ahead of the step (the same batches: see
:func:`wildcam.training_data.training_batches`).
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from .data.datasets import ImageRecord, load_shared_sources, read_dataset
from .data.panorama_views import panorama_paths
from .model.devices import cuda_unavailable
from .model.network import IncidenceNet
from .model.weights import load_network, save_network
from .training_config import TrainConfig, checked_config, iterate_config_overrides, load_config
from .training_data import (
    TrainingStream,
    batch_valid_size,
    make_batch,
    photos_by_source,
    training_batches,
    view_config,
)
from .training_loss import field_lines, field_loss
from .training_validation import ValidationSet, evaluate, real_validation_set, view_validation_set

__all__ = [
    "train",
    "training_inputs",
    # moved to wildcam.training_config, wildcam.training_data, wildcam.training_loss and
    # wildcam.training_validation, importable from here as before
    "TrainConfig",
    "checked_config",
    "iterate_config_overrides",
    "load_config",
    "TrainingStream",
    "ValidationSet",
    "batch_valid_size",
    "evaluate",
    "field_lines",
    "field_loss",
    "make_batch",
    "photos_by_source",
    "real_validation_set",
    "view_config",
    "view_validation_set",
]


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
        self.device = next(network.parameters()).device  # a resumed state comes from the CPU
        source = state if state is not None else network.state_dict()
        self.state = {
            k: (v.detach().float() if v.is_floating_point() else v.detach()).to(self.device, copy=True)
            for k, v in source.items()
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
        """An eval copy of the network with the averaged state, on the trained network's device."""
        copy = IncidenceNet.from_config(self.config).to(self.device)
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
    """Run (or resume) training; returns the path of the last checkpoint.

    Raises:
        ValueError: a field of ``cfg`` has the wrong type (:func:`checked_config`).
    """
    cfg = checked_config(cfg)
    with stop_on_signal() as stop:
        return _train(cfg, stop)


def training_inputs(cfg: TrainConfig) -> tuple[list[Path], list[Path], list[ImageRecord]]:
    """``(training panoramas, held-out panoramas, calibrated training photos)`` of a run.

    Raises:
        ValueError: ``panorama_root`` is no folder or holds no panoramas to train on (after
            ``holdout_every``), an ``extra_datasets`` entry that cannot be read
            (:func:`~wildcam.data.read_dataset`), or a name in
            ``train_sources`` is no source with usable photos under ``calibrated_root`` (a typo, or
            a distorted camera without ``undistort_train_sources``), ``device`` is a CUDA device
            this torch build does not see, or ``data_workers`` is negative. Checked before the
            run's folder is made.
    """
    root = Path(cfg.panorama_root)
    if not root.is_dir():
        raise ValueError(f"panorama_root {root}: no such folder")
    all_panoramas = panorama_paths(root)
    if not all_panoramas:
        raise ValueError(f"panorama_root {root}: no panoramas in it (.jpg / .png, or a manifest.json)")
    held_out = all_panoramas[:: cfg.holdout_every]
    if len(held_out) == len(all_panoramas):
        raise ValueError(f"panorama_root {root}: holding out every {cfg.holdout_every}th of its "
                         f"{len(all_panoramas)} panorama(s) leaves none to train on")
    sources = load_shared_sources(cfg.calibrated_root, include_distorted=cfg.undistort_train_sources)
    usable = sorted({name.split("/")[0] for name in sources})
    missing = sorted(set(cfg.train_sources) - set(usable) - set(sources))
    if missing:
        raise ValueError(
            f"train_sources {missing}: no source with usable photos of that name under {cfg.calibrated_root} "
            f"(usable: {usable}; a distorted camera needs undistort_train_sources)"
        )
    problem = cuda_unavailable(cfg.device)
    if problem is not None:
        raise ValueError(f"device {cfg.device}: {problem}")
    if cfg.data_workers < 0:
        raise ValueError(f"data_workers must be 0 (the training process makes the batches) or more, "
                         f"got {cfg.data_workers}")
    calibrated = [r for name, recs in sources.items() if cfg.trains_on(name) for r in recs]
    for spec in cfg.extra_datasets:
        calibrated += read_dataset(spec, include_distorted=cfg.undistort_train_sources)
    return [p for p in all_panoramas if p not in held_out], held_out, calibrated


def _train(cfg: TrainConfig, stop: StopRequest) -> Path:
    train_panoramas, held_out, calibrated = training_inputs(cfg)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # module init only; the data stream has its own generators
    device = torch.device(cfg.device)
    run_dir = cfg.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(asdict(cfg), indent=2))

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
            if not data.items:  # no held-out source (a run on the user's own photos only)
                continue
            result = evaluate(evaluated, data, long_side=cfg.inference_long_side)
            record[name] = result
            print(
                f"  val {name}: e_f simple {result['e_f_simple']:.3f} full {result['e_f_full']:.3f} "
                f"e_b full {result['e_b_full']:.3f} failed {result['failed']:.2f} "
                f"crop exponent {result['crop_exponent']:.2f} (images seen {images_seen})",
                flush=True,
            )
        _log(run_dir, record)

    start, last_ckpt, last_print = time.time(), time.time(), time.time()
    window_images, window_start = 0, time.time()
    if step == 0:
        validate()
    feed = training_batches(stream, network.stride, step, cfg.steps, cfg.data_workers)
    while step < cfg.steps:
        if stop.requested:
            print(f"{stop.signal_name}: stopping at step {step} ({images_seen} images seen), saving {checkpoint}")
            break
        if cfg.max_minutes is not None and time.time() - start > 60 * cfg.max_minutes:
            print(f"time budget of {cfg.max_minutes} min reached at step {step}")
            break
        batch = next(feed)
        assert batch.step == step, (batch.step, step)
        images = batch.images.to(device).contiguous(memory_format=torch.channels_last)
        tangents, mask, grid_k = batch.tangents.to(device), batch.mask.to(device), batch.grid_k.to(device)
        for group, base in zip(optimizer.param_groups, base_lrs, strict=True):
            group["lr"] = base * _lr_factor(step, cfg)
        _set_train_mode(network, cfg.freeze_encoder_bn, cfg.freeze_decoder_bn)
        valid = batch.valid_size.to(device) if network.uses_valid_size else None
        pred = network.forward_tangents(images, valid)
        loss, parts = field_loss(pred, tangents, mask, grid_k, cfg)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(network.parameters(), 5.0)
        optimizer.step()
        if average is not None:
            average.update(network)
        step += 1
        images_seen += len(batch)
        window_images += len(batch)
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
    feed.close()  # stops the batch workers
    save()
    if not stop.requested:  # a stopped run is left as it is, its validation to the resumed run
        validate()
    return checkpoint
