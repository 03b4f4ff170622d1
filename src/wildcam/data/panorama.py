"""Perspective training views rendered from equirectangular panoramas.

Conventions
-----------
* **World frame** (fixed to the panorama): ``x`` right, ``y`` down, ``z`` forward, like an
  OpenCV camera with ``R = I`` looking at the panorama's centre (longitude 0, latitude 0).
  Longitude ``lon = atan2(x, z)`` grows to the right (east), latitude
  ``lat = atan2(-y, hypot(x, z))`` is ``+90`` degrees at the top row and ``-90`` at the bottom.
* **Equirect pixels**: column ``i`` has its centre at longitude ``((i + 0.5) / Wp) * 360 - 180``
  degrees and row ``j`` at latitude ``90 - ((j + 0.5) / Hp) * 180``, i.e. continuous coordinates
  ``u = (lon / 360 + 0.5) * Wp - 0.5`` and ``v = (0.5 - lat / 180) * Hp - 0.5`` (the same
  pixel-centre convention as :mod:`wildcam.camera`, so any uniform resize of the whole panorama
  keeps the mapping exact).
* **Rotation** ``R`` is camera-to-world: the ray of view pixel ``(x, y)`` is
  ``R @ K^-1 [x, y, 1]``. :func:`rotation_from_ypr` builds ``R = R_yaw @ R_pitch @ R_roll``
  (yaw about world ``y``, positive = turn right; pitch about camera ``x``, positive = look up;
  roll about the optical axis).

Sampling is bilinear with :func:`torch.nn.functional.grid_sample` on a window of the panorama
gathered with column indices modulo ``Wp`` (horizontal wrap-around) and one extra row above and
below taken across the pole (the row ``-1`` at column ``i`` is row ``0`` at column ``i + Wp/2``).
Only the window the view touches is converted to float, which keeps narrow views of large
panoramas cheap. An :class:`Equirect` optionally carries a 2x pyramid; :func:`render_view` then
samples the coarsest level that is still at least as fine as the view (anti-aliasing for wide,
low-resolution views).
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torch.utils.data import Dataset

from ..camera import Intrinsics
from ..incidence import incidence_field

__all__ = [
    "Equirect",
    "ViewConfig",
    "ViewSpec",
    "PanoramaViews",
    "decoded_size",
    "draw_focal_per_side",
    "equirect_to_rays",
    "load_equirect",
    "min_panorama_width",
    "panorama_paths",
    "rays_to_equirect",
    "render_view",
    "render_view_float",
    "rotation_from_ypr",
    "sample_view_params",
]


# ---------------------------------------------------------------------------------------- geometry
def rays_to_equirect(rays: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous equirect pixel coordinates of world rays.

    Args:
        rays: ``(..., 3)`` world-frame directions (any positive scale).
        width, height: panorama size ``Wp x Hp`` in pixels.

    Returns:
        ``(u, v)``, each ``(...)`` float64, with ``u`` in ``[-0.5, Wp - 0.5]`` and ``v`` in
        ``[-0.5, Hp - 0.5]``; pixel ``(i, j)`` has its centre at ``(u, v) = (i, j)``.

    >>> u, v = rays_to_equirect(np.array([0.0, 0.0, 1.0]), 360, 180)
    >>> float(u), float(v)
    (179.5, 89.5)
    """
    rays = np.asarray(rays, dtype=np.float64)
    lon = np.arctan2(rays[..., 0], rays[..., 2])
    lat = np.arctan2(-rays[..., 1], np.hypot(rays[..., 0], rays[..., 2]))
    u = (lon / (2.0 * math.pi) + 0.5) * width - 0.5
    v = (0.5 - lat / math.pi) * height - 0.5
    return u, v


def equirect_to_rays(u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unit world rays ``(..., 3)`` of continuous equirect coordinates; inverse of
    :func:`rays_to_equirect`."""
    lon = ((np.asarray(u, dtype=np.float64) + 0.5) / width - 0.5) * 2.0 * math.pi
    lat = (0.5 - (np.asarray(v, dtype=np.float64) + 0.5) / height) * math.pi
    return np.stack([np.cos(lat) * np.sin(lon), -np.sin(lat), np.cos(lat) * np.cos(lon)], axis=-1)


def rotation_from_ypr(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation ``(3, 3)`` from yaw, pitch, roll in degrees.

    ``R = R_y(yaw) @ R_x(pitch) @ R_z(roll)``: yaw turns right about the world's down axis,
    positive pitch looks up, roll turns the image about the optical axis.

    >>> R = rotation_from_ypr(90.0, 0.0, 0.0)
    >>> np.round(R @ [0.0, 0.0, 1.0], 6).tolist()  # the optical axis points to +x (lon +90)
    [1.0, 0.0, 0.0]
    """
    a, b, c = (math.radians(t) for t in (yaw, pitch, roll))
    r_yaw = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    r_pitch = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(b), -math.sin(b)], [0.0, math.sin(b), math.cos(b)]])
    r_roll = np.array([[math.cos(c), -math.sin(c), 0.0], [math.sin(c), math.cos(c), 0.0], [0.0, 0.0, 1.0]])
    return r_yaw @ r_pitch @ r_roll


# ---------------------------------------------------------------------------------------- texture
def _pole_padded(img: torch.Tensor) -> torch.Tensor:
    """``(C, H, W)`` -> ``(C, H + 2, W)`` with one row across each pole (column shift ``W // 2``)."""
    shift = img.shape[-1] // 2
    top = torch.roll(img[:, :1], shifts=-shift, dims=2)
    bottom = torch.roll(img[:, -1:], shifts=-shift, dims=2)
    return torch.cat([top, img, bottom], dim=1).contiguous()


@dataclass
class Equirect:
    """A decoded equirectangular panorama ready for sampling.

    Attributes:
        levels: pyramid, finest first; each ``(3, Hl + 2, Wl)`` (uint8 or float, values in
            ``0..255``), with the pole rows added by :func:`_pole_padded`. Level ``l`` is the
            panorama resized to ``Wl x Hl`` (a uniform resize of the whole sphere, hence exact).
    """

    levels: list[torch.Tensor]

    @classmethod
    def from_array(cls, image: np.ndarray | torch.Tensor, *, pyramid: bool = True, min_width: int = 256) -> Equirect:
        """Wrap a panorama: numpy ``(Hp, Wp, 3)`` / ``(Hp, Wp)`` or torch ``(3, Hp, Wp)``.

        With ``pyramid`` the image is halved (``cv2.INTER_AREA``) while the width stays
        ``>= min_width``. Float input is kept as float32 (for exactness tests); uint8 stays uint8.
        """
        if isinstance(image, torch.Tensor):
            if image.ndim != 3 or image.shape[0] not in (1, 3):
                raise ValueError(f"torch panorama must be (3, Hp, Wp), got {tuple(image.shape)}")
            arr = image.expand(3, -1, -1).permute(1, 2, 0).cpu().numpy()
        else:
            arr = np.asarray(image)
            if arr.ndim == 2:
                arr = np.repeat(arr[..., None], 3, axis=2)
            if arr.ndim != 3 or arr.shape[2] != 3:
                raise ValueError(f"numpy panorama must be (Hp, Wp, 3), got {arr.shape}")
        if arr.dtype != np.uint8:
            arr = arr.astype(np.float32)
        arrays = [np.ascontiguousarray(arr) if arr.flags.writeable else np.array(arr)]
        while pyramid and arrays[-1].shape[1] // 2 >= min_width and arrays[-1].shape[0] >= 2:
            h, w = arrays[-1].shape[:2]
            arrays.append(cv2.resize(arrays[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
        levels = [_pole_padded(torch.from_numpy(a).permute(2, 0, 1)) for a in arrays]
        return cls(levels)

    @property
    def width(self) -> int:
        """Width of the finest level in pixels."""
        return int(self.levels[0].shape[2])

    @property
    def height(self) -> int:
        """Height of the finest level in pixels (without the pole rows)."""
        return int(self.levels[0].shape[1]) - 2

    @property
    def nbytes(self) -> int:
        """Memory held by all levels in bytes."""
        return sum(t.numel() * t.element_size() for t in self.levels)

    def to_image(self) -> np.ndarray:
        """The finest level as ``(Hp, Wp, 3)`` numpy (uint8 or float32)."""
        return self.levels[0][:, 1:-1].permute(1, 2, 0).numpy()


def decoded_size(width: int, height: int, max_width: int | None) -> tuple[int, int]:
    """Size :func:`load_equirect` decodes a ``width x height`` panorama to: halved (exactly, when
    divisible) until the width is ``<= max_width``."""
    w, h = width, height
    while max_width is not None and w > max_width:
        w, h = max(1, round(w / 2)), max(1, round(h / 2))
    return w, h


def load_equirect(path: str | Path, *, max_width: int | None = 2048, pyramid: bool = True) -> Equirect:
    """Decode a panorama file into an :class:`Equirect`.

    Panoramas wider than ``max_width`` are halved until they fit; for JPEG the halving is done
    by the decoder (``Image.draft``, DCT scaling), about 10x faster than a full decode of a
    4096-wide file. The result is then resized to exactly :func:`decoded_size` if needed.
    """
    with Image.open(path) as im:
        target = decoded_size(im.width, im.height, max_width)
        if target != im.size:
            im.draft("RGB", target)
        arr = np.asarray(im.convert("RGB"))
    if (arr.shape[1], arr.shape[0]) != target:
        arr = cv2.resize(arr, target, interpolation=cv2.INTER_AREA)
    return Equirect.from_array(arr, pyramid=pyramid)


# ---------------------------------------------------------------------------------------- rendering
def _choose_level(pano: Equirect, intr: Intrinsics, antialias: bool) -> int:
    """Coarsest level whose angular pixel ``2 pi / Wl`` is no larger than the view's smallest
    (central) angular pixel ``1 / max(fx, fy)``."""
    if not antialias:
        return 0
    need = 2.0 * math.pi * max(intr.fx, intr.fy)
    level = 0
    for i, t in enumerate(pano.levels):
        if t.shape[2] >= need:
            level = i
    return level


def render_view_float(pano: Equirect | np.ndarray | torch.Tensor, intr: Intrinsics, R: np.ndarray,
                      *, antialias: bool = True) -> torch.Tensor:
    """Render a pinhole view as float.

    Args:
        pano: an :class:`Equirect`, or a panorama array as accepted by
            :meth:`Equirect.from_array` (wrapped without a pyramid).
        intr: the view's intrinsics; the output is ``intr.height x intr.width``.
        R: ``(3, 3)`` camera-to-world rotation.
        antialias: sample the pyramid level matching the view's resolution.

    Returns:
        ``(3, H, W)`` float32 tensor, values in the panorama's range (``0..255``).
    """
    if not isinstance(pano, Equirect):
        pano = Equirect.from_array(pano, pyramid=False)
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R must be 3x3, got shape {R.shape}")
    tex = pano.levels[_choose_level(pano, intr, antialias)]
    wp, hp = int(tex.shape[2]), int(tex.shape[1]) - 2

    rays = incidence_field(intr, normalize=False, dtype=np.float64) @ R.T  # (H, W, 3) world rays
    lon = np.arctan2(rays[..., 0], rays[..., 2])
    lat = np.arctan2(-rays[..., 1], np.hypot(rays[..., 0], rays[..., 2]))
    # Unwrap longitudes around the optical axis so the window is contiguous across the seam.
    axis = R[:, 2]
    lon0 = math.atan2(axis[0], axis[2])
    lon = lon0 + np.remainder(lon - lon0 + math.pi, 2.0 * math.pi) - math.pi
    u = (lon / (2.0 * math.pi) + 0.5) * wp - 0.5
    v = (0.5 - lat / math.pi) * hp - 0.5 + 1.0  # +1: the pole row on top

    c0, c1 = math.floor(u.min()), math.floor(u.max()) + 1
    r0, r1 = max(0, math.floor(v.min())), min(hp + 1, math.floor(v.max()) + 1)
    cols = torch.remainder(torch.arange(c0, c1 + 1), wp)
    window = tex[:, r0 : r1 + 1].index_select(2, cols).float()  # (3, nr, nc)
    nr, nc = window.shape[1], window.shape[2]
    gx = (2.0 * (u - c0) + 1.0) / nc - 1.0
    gy = (2.0 * (v - r0) + 1.0) / nr - 1.0
    grid = torch.from_numpy(np.stack([gx, gy], axis=-1).astype(np.float32))[None]
    out = F.grid_sample(window[None], grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out[0]


def render_view(pano: Equirect | np.ndarray | torch.Tensor, intr: Intrinsics, R: np.ndarray,
                *, antialias: bool = True) -> np.ndarray:
    """Render a pinhole view ``(H, W, 3)`` uint8; see :func:`render_view_float` for the
    arguments. The ray of view pixel ``(x, y)`` is ``R @ K^-1 [x, y, 1]`` (OpenCV pixel centres).

    >>> pano = np.zeros((64, 128, 3), np.uint8); pano[:, 64:] = 255  # right half (lon > 0) white
    >>> view = render_view(pano, Intrinsics.from_fov(90.0, 8, 4), np.eye(3))
    >>> view[0, :, 0].tolist()
    [0, 0, 0, 0, 255, 255, 255, 255]
    """
    out = render_view_float(pano, intr, R, antialias=antialias)
    return out.round_().clamp_(0, 255).to(torch.uint8).permute(1, 2, 0).contiguous().numpy()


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
