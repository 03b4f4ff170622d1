"""Which perspective views of the panoramas to render, and the training dataset of them.

:func:`sample_view_params` draws a view (field of view log-uniform, aspect, stretch, principal
point, yaw / pitch / roll) from a :class:`ViewConfig`, fitted to the panorama's resolution;
:class:`PanoramaViews` renders item ``i`` of a seeded stream of such views with
:func:`wildcam.data.panorama.render_view` (exact K by construction). The world frame and the
rotation convention are :mod:`wildcam.data.panorama`'s.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from torch.utils.data import Dataset

from ..camera import Intrinsics
from .panorama import Equirect, decoded_size, load_equirect, render_view, rotation_from_ypr

__all__ = [
    "PanoramaViews",
    "ViewConfig",
    "ViewSpec",
    "draw_focal_per_side",
    "min_panorama_width",
    "panorama_paths",
    "sample_view_params",
]


# ---------------------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class ViewConfig:
    """Distribution of rendered views (see :func:`sample_view_params`). Angles in degrees.

    Attributes:
        long_side: nominal long side of the view in pixels.
        min_long_side: the view may shrink down to this long side when the panorama is too
            coarse for the drawn FoV; below that the FoV is widened (redrawn).
        aspects / aspect_weights: discrete aspect ratios ``w / h`` and their probabilities
            (portrait 9:16, 3:4, square, 4:3, 3:2, 16:9, 2:1, KITTI 1241:376 = 3.3:1).
        p_aspect_continuous: probability of a log-uniform aspect over ``[min, max]`` of
            ``aspects`` instead of a discrete one.
        fov_range: FoV range across ``fov_axis``; the focal ``f / side`` is drawn log-uniformly
            between the two ends (so wide views are not under-represented).
        fov_axis: ``"long"`` (default: the sensor's long side, i.e. horizontal for landscape
            views and vertical for portrait ones, which are rotated landscape cameras) or ``"x"``.
        p_stretch / stretch_range: probability and log-uniform range of the ratio of the other
            axis's focal to the FoV axis's focal (``fy / fx`` for landscape views) -- images
            resized non-uniformly.
        p_offcentre / max_offcentre: probability that the principal point is moved, and the
            largest shift per axis as a fraction of that side (uniform, axes independent).
        roll_sigma, max_roll, p_wide_roll: roll is ``N(0, roll_sigma)`` clipped to ``max_roll``,
            or with ``p_wide_roll`` uniform in ``+-max_roll``.
        pitch_sigma, max_pitch, p_wide_pitch: likewise for pitch.
        min_pixel_ratio: the view's central angular pixel ``1 / f`` must be at least this
            multiple of the panorama's ``2 pi / Wp``.
        size_multiple: round ``w`` and ``h`` to a multiple of this.
    """

    long_side: int = 320
    min_long_side: int = 160
    aspects: tuple[float, ...] = (9 / 16, 3 / 4, 1.0, 4 / 3, 3 / 2, 16 / 9, 2.0, 1241 / 376)
    aspect_weights: tuple[float, ...] = (0.12, 0.08, 0.06, 0.32, 0.12, 0.18, 0.06, 0.06)
    p_aspect_continuous: float = 0.2
    fov_range: tuple[float, float] = (25.0, 120.0)
    fov_axis: str = "long"
    p_stretch: float = 0.15
    stretch_range: tuple[float, float] = (0.8, 1.25)
    p_offcentre: float = 0.3
    max_offcentre: float = 0.25
    roll_sigma: float = 2.0
    max_roll: float = 10.0
    p_wide_roll: float = 0.2
    pitch_sigma: float = 10.0
    max_pitch: float = 30.0
    p_wide_pitch: float = 0.4
    min_pixel_ratio: float = 1.0
    size_multiple: int = 1

    def __post_init__(self) -> None:
        if len(self.aspects) != len(self.aspect_weights):
            raise ValueError("aspects and aspect_weights must have the same length")
        if not 0.0 < self.fov_range[0] < self.fov_range[1] < 180.0:
            raise ValueError(f"fov_range must be increasing within (0, 180), got {self.fov_range}")
        if self.fov_axis not in ("long", "x"):
            raise ValueError(f"fov_axis must be 'long' or 'x', got {self.fov_axis!r}")
        if not 0 < self.min_long_side <= self.long_side:
            raise ValueError("need 0 < min_long_side <= long_side")


@dataclass(frozen=True)
class ViewSpec:
    """A view to render: intrinsics, camera-to-world rotation ``R`` (3, 3), and the yaw, pitch,
    roll (degrees) it was built from."""

    intr: Intrinsics
    R: np.ndarray = field(repr=False, compare=False)
    ypr: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _focal_per_side(fov_deg: float) -> float:
    """The focal over the side that a field of view of ``fov_deg`` spans."""
    return 0.5 / math.tan(math.radians(fov_deg) / 2.0)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _clipped_normal(rng: np.random.Generator, sigma: float, limit: float, p_wide: float) -> float:
    if rng.random() < p_wide:
        return float(rng.uniform(-limit, limit))
    return float(np.clip(rng.normal(0.0, sigma), -limit, limit))


def _round_to(x: float, multiple: int) -> int:
    return max(multiple, int(round(x / multiple)) * multiple)


def sample_view_params(
    rng: np.random.Generator, pano_width: int, config: ViewConfig | None = None, *, focal: float | None = None
) -> ViewSpec:
    """Draw a random view of a panorama of ``pano_width`` pixels (the width actually sampled).

    Order of draws (all from ``rng``, so the result is a function of its state): aspect,
    normalised focal, stretch, principal-point shift, yaw, pitch, roll. When the drawn focal
    needs a finer panorama than available (see ``ViewConfig.min_pixel_ratio``) the long side is
    reduced, down to ``min_long_side``; if that is not enough, the focal is redrawn log-uniformly
    over the feasible part of the range (a wider FoV). ``focal``: the normalised focal (per
    pixel of the FoV axis, :func:`draw_focal_per_side`) drawn beforehand, used instead of a draw
    of its own (the feasibility rule still applies).
    """
    cfg = config or ViewConfig()
    if rng.random() < cfg.p_aspect_continuous:
        aspect = _log_uniform(rng, min(cfg.aspects), max(cfg.aspects))
    else:
        weights = np.asarray(cfg.aspect_weights, dtype=np.float64)
        aspect = float(cfg.aspects[rng.choice(len(cfg.aspects), p=weights / weights.sum())])

    # Focal per pixel of the FoV axis, log-uniform; the wide end has the small focal.
    fn_lo = _focal_per_side(cfg.fov_range[1])
    fn = draw_focal_per_side(rng, cfg) if focal is None else float(focal)
    stretch = _log_uniform(rng, *cfg.stretch_range) if rng.random() < cfg.p_stretch else 1.0
    fov_along_x = cfg.fov_axis == "x" or aspect >= 1.0
    # (FoV-axis side) / (long side): 1, except for the width of a portrait view with fov_axis="x".
    side_per_long = 1.0 if cfg.fov_axis == "long" or aspect >= 1.0 else aspect

    f_allowed = pano_width / (2.0 * math.pi * cfg.min_pixel_ratio)  # largest focal in view pixels
    focal_per_long = fn * side_per_long * max(1.0, stretch)  # largest focal per long-side pixel
    long_side = min(float(cfg.long_side), f_allowed / focal_per_long)
    if long_side < cfg.min_long_side:  # too coarse even at min_long_side: redraw a wider FoV
        fn_feasible = f_allowed / (cfg.min_long_side * side_per_long * max(1.0, stretch))
        fn = _log_uniform(rng, fn_lo, fn_feasible) if fn_feasible > fn_lo else fn_lo
        focal_per_long = fn * side_per_long * max(1.0, stretch)
        long_side = min(float(cfg.long_side), max(16.0, f_allowed / focal_per_long))
    long_side = math.floor(long_side)

    if aspect >= 1.0:
        w, h = _round_to(long_side, cfg.size_multiple), _round_to(long_side / aspect, cfg.size_multiple)
    else:
        w, h = _round_to(long_side * aspect, cfg.size_multiple), _round_to(long_side, cfg.size_multiple)
    f_axis = fn * (w if fov_along_x else h)
    fx, fy = (f_axis, f_axis * stretch) if fov_along_x else (f_axis * stretch, f_axis)

    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    if rng.random() < cfg.p_offcentre:
        cx += float(rng.uniform(-cfg.max_offcentre, cfg.max_offcentre)) * w
        cy += float(rng.uniform(-cfg.max_offcentre, cfg.max_offcentre)) * h

    yaw = float(rng.uniform(-180.0, 180.0))
    pitch = _clipped_normal(rng, cfg.pitch_sigma, cfg.max_pitch, cfg.p_wide_pitch)
    roll = _clipped_normal(rng, cfg.roll_sigma, cfg.max_roll, cfg.p_wide_roll)
    intr = Intrinsics(fx, fy, cx, cy, w, h)
    return ViewSpec(intr, rotation_from_ypr(yaw, pitch, roll), (yaw, pitch, roll))


def draw_focal_per_side(rng: np.random.Generator, config: ViewConfig) -> float:
    """A normalised focal (focal over the FoV axis's side) log-uniform over ``config.fov_range``,
    the draw :func:`sample_view_params` makes (one value from ``rng``)."""
    return _log_uniform(rng, _focal_per_side(config.fov_range[1]), _focal_per_side(config.fov_range[0]))


def min_panorama_width(focal: float, config: ViewConfig) -> float:
    """The narrowest panorama (pixels across 360 degrees) that renders a view of normalised
    ``focal`` at ``config.min_long_side`` without a redraw to a wider FoV (unstretched views;
    see ``ViewConfig.min_pixel_ratio``)."""
    return 2.0 * math.pi * config.min_pixel_ratio * focal * config.min_long_side



# ---------------------------------------------------------------------------------------- dataset
def panorama_paths(root: str | Path, *, tiers: Sequence[str] | None = None) -> list[Path]:
    """Panorama files listed in ``root/manifest.json`` (sorted), optionally only those whose
    ``tier`` is in ``tiers`` (e.g. ``["open-or-permissive-repo"]``). Without a manifest, every
    ``*.jpg``/``*.png`` in ``root``."""
    root = Path(root)
    manifest = root / "manifest.json"
    if not manifest.exists():
        return sorted(p for p in root.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    images = json.loads(manifest.read_text())["images"]
    return sorted(root / name for name, meta in images.items() if tiers is None or meta.get("tier") in tiers)


class PanoramaViews(Dataset):
    """Random perspective views of panoramas: item ``i`` is ``(image, intr, source)`` with
    ``image`` ``(H, W, 3)`` uint8, ``intr`` its exact :class:`Intrinsics` and ``source`` the
    panorama's file stem.

    Item ``i`` depends only on ``(seed, i)``: panorama ``perm_e[i % n]`` where ``perm_e`` is a
    permutation of the ``n`` panoramas seeded by ``(seed, e = i // n)`` (every panorama once per
    ``n`` items), and the view drawn by :func:`sample_view_params` from
    ``np.random.default_rng([seed, i])``. So DataLoader workers and resumed runs see the same
    items; use ``num_views`` larger than one epoch for more variety.

    Decoded panoramas are kept in a per-instance LRU cache of at most ``cache_bytes`` (each
    DataLoader worker holds its own). A 2048x1024 panorama with its pyramid takes ~8.4 MB, the
    shared set of 154 decoded at ``max_width=2048`` ~0.78 GB, so the default 1 GiB holds it all.

    Views differ in size (aspect ratio, and a smaller long side for coarse panoramas), so the
    default collate cannot stack them: use e.g. ``collate_fn=list`` and resize or pad in the
    trainer.
    """

    def __init__(self, paths: Sequence[str | Path], num_views: int | None = None, *, seed: int = 0,
                 config: ViewConfig | None = None, max_width: int | None = 2048,
                 cache_bytes: int = 1 << 30, antialias: bool = True) -> None:
        if not paths:
            raise ValueError("need at least one panorama")
        self.paths = [Path(p) for p in paths]
        self.num_views = len(self.paths) * 100 if num_views is None else int(num_views)
        self.seed = int(seed)
        self.config = config or ViewConfig()
        self.max_width = max_width
        self.cache_bytes = int(cache_bytes)
        self.antialias = antialias
        self._cache: OrderedDict[int, Equirect] = OrderedDict()
        self._widths: dict[int, int] = {}

    def __len__(self) -> int:
        return self.num_views

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()  # do not ship decoded panoramas to worker processes
        return state

    def panorama_index(self, index: int) -> int:
        """Which panorama item ``index`` uses."""
        n = len(self.paths)
        perm = np.random.default_rng([self.seed, index // n, 1]).permutation(n)
        return int(perm[index % n])

    def decoded_width(self, pano_index: int) -> int:
        """Width the panorama is sampled at (from the file header, no decode)."""
        if pano_index not in self._widths:
            with Image.open(self.paths[pano_index]) as im:
                self._widths[pano_index] = decoded_size(im.width, im.height, self.max_width)[0]
        return self._widths[pano_index]

    def view_spec(self, index: int) -> tuple[int, ViewSpec]:
        """``(panorama index, view)`` of item ``index`` without rendering it."""
        if not 0 <= index < self.num_views:
            raise IndexError(index)
        k = self.panorama_index(index)
        rng = np.random.default_rng([self.seed, index, 0])
        return k, sample_view_params(rng, self.decoded_width(k), self.config)

    def panorama(self, pano_index: int) -> Equirect:
        """The decoded panorama (cached)."""
        pano = self._cache.get(pano_index)
        if pano is not None:
            self._cache.move_to_end(pano_index)
            return pano
        pano = load_equirect(self.paths[pano_index], max_width=self.max_width)
        self._cache[pano_index] = pano
        while len(self._cache) > 1 and sum(p.nbytes for p in self._cache.values()) > self.cache_bytes:
            self._cache.popitem(last=False)
        return pano

    def __getitem__(self, index: int) -> tuple[np.ndarray, Intrinsics, str]:
        k, spec = self.view_spec(index)
        image = render_view(self.panorama(k), spec.intr, spec.R, antialias=self.antialias)
        return image, spec.intr, self.paths[k].stem
