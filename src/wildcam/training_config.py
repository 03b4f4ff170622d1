"""What a training run depends on: :class:`TrainConfig`, read from JSON or YAML
(:func:`load_config`), its fields' types checked (:func:`checked_config`), and ``KEY=VALUE``
overrides from the command line (:func:`iterate_config_overrides`). Used by :mod:`wildcam.train`.
"""

from __future__ import annotations

import json
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = ["TrainConfig", "checked_config", "iterate_config_overrides", "load_config"]


@dataclass
class TrainConfig:
    """Everything a run depends on. Paths are relative to the working directory."""

    name: str = "lite0"
    out_dir: str = "runs"
    panorama_root: str = "../shared/data/panoramas"
    calibrated_root: str = "../shared/data/calibrated"
    train_sources: list[str] = field(default_factory=lambda: ["cubefaces"])
    # More calibrated photos to train on, in any layout :func:`wildcam.data.read_dataset` reads:
    # ``{"format": "colmap" | "kitti" | "table" | "manifest", "path": ..., reader options}``,
    # e.g. ``{"format": "colmap", "path": "scene/sparse/0"}``. Used like ``train_sources``
    # (``p_calibrated``, ``undistort_train_sources``); never validated on.
    extra_datasets: list[dict[str, Any]] = field(default_factory=list)
    undistort_train_sources: bool = False  # also train on distorted sources, undistorted first
    p_calibrated: float = 0.1
    # Draw a calibrated photo's source (top-level folder, i.e. camera or collection) uniformly
    # first, then a photo of it, so that a long video of one camera does not outweigh the other
    # cameras. False (the runs up to session 24): every photo equally likely.
    balance_sources: bool = False
    # Probability that a calibrated photo gets the paper's edit (per-axis resize U(1, 2), cropped
    # back). 1 (the paper; all runs up to session 24): a real photo is never seen as it was taken,
    # only narrower than its camera and stretched, so "a real photo" itself becomes a cue to a
    # narrow, stretched field (docs/model_history.md, session 25). Below 1 the rest are seen whole, K exact.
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
    # the input's aspect at inference and not in training (docs/model_history.md, session 23). Frozen, the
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
    # (a log-uniform focal over 25-120 degrees: 35 % and 24 %; docs/model_history.md, session 21).
    match_panorama_to_fov: bool = False
    val_every: int = 400
    val_images_per_source: int = 4
    val_views: int = 48
    ckpt_minutes: float = 8.0
    threads: int = 2
    # processes that make the batches ahead of the training step (spawned; each renders on one
    # thread); 0: the training process makes them. Batch ``step`` depends only on (seed, step),
    # so a run is the same whatever the number (wildcam.training_data.training_batches).
    data_workers: int = 0
    device: str = "cpu"
    seed: int = 0

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir) / self.name

    def trains_on(self, source: str) -> bool:
        """Whether the calibrated source ``source`` (``"folder"`` or ``"folder/camera"``) is
        trained on: it, or its folder, is named in ``train_sources`` (then it is not validated on).

        >>> TrainConfig(train_sources=["exif_consumer"]).trains_on("exif_consumer/apple_iphone_6")
        True
        """
        return source in self.train_sources or source.split("/")[0] in self.train_sources


def load_config(path: str | Path) -> TrainConfig:
    """Read a JSON (or YAML, if PyYAML is installed) file of :class:`TrainConfig` fields.

    Raises:
        ValueError: the file does not parse, is not one object (mapping), names an unknown field
            or gives a field a value of the wrong type (:func:`checked_config`).
    """
    path = Path(path)
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise RuntimeError("YAML configs need PyYAML: pip install 'wildcam[train]'") from None
        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            raise ValueError(f"not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if not isinstance(data, dict):
        raise ValueError(f"a config is one object of TrainConfig fields, got a {type(data).__name__}")
    known = set(TrainConfig.__dataclass_fields__)
    unknown = set(map(str, data)) - known
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(unknown)}; valid: {sorted(known)}")
    return checked_config(TrainConfig(**data))


def checked_config(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with each field's value checked against its annotation (JSON lists given for
    tuples become tuples).

    Raises:
        ValueError: a field's value has the wrong type, e.g. ``"steps": "many"``.

    >>> checked_config(TrainConfig(soften_range=[1.2, 1.8])).soften_range
    (1.2, 1.8)
    >>> checked_config(TrainConfig(steps="many"))
    Traceback (most recent call last):
    ...
    ValueError: config field steps must be int, got 'many'
    """
    hints = typing.get_type_hints(TrainConfig)
    changes = {}
    for name in TrainConfig.__dataclass_fields__:
        value, hint = getattr(cfg, name), hints[name]
        if not _fits(value, hint):
            raise ValueError(f"config field {name} must be {_type_name(hint)}, got {value!r}")
        if typing.get_origin(hint) is tuple and isinstance(value, list):
            changes[name] = tuple(value)
    return replace(cfg, **changes) if changes else cfg


def _fits(value: Any, hint: Any) -> bool:
    """Whether ``value`` (as JSON or YAML gives it) is of the type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, arg) for arg in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if origin is list:
        return isinstance(value, (list, tuple)) and all(_fits(v, args[0]) for v in value)
    if origin is tuple:
        return isinstance(value, (list, tuple)) and len(value) == len(args) and all(
            _fits(v, a) for v, a in zip(value, args, strict=True))
    if origin is dict:
        return isinstance(value, dict) and all(isinstance(k, str) for k in value)
    return isinstance(value, hint)


def _type_name(hint: Any) -> str:
    """A type annotation as a reader writes it (``int``, ``float | None``, ``list[str]``)."""
    return getattr(hint, "__name__", None) if typing.get_origin(hint) is None else str(hint).replace("typing.", "")


def iterate_config_overrides(pairs: list[str]) -> Iterator[tuple[str, Any]]:
    """``key=value`` strings (values parsed as JSON when possible) for CLI overrides."""
    for pair in pairs:
        key, _, value = pair.partition("=")
        try:
            yield key, json.loads(value)
        except json.JSONDecodeError:
            yield key, value
