"""Perspective views rendered from equirectangular panoramas (which views to render for
training: :mod:`wildcam.data.panorama_views`).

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

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from ..camera import Intrinsics
from ..incidence import incidence_field

__all__ = [
    "Equirect",
    "decoded_size",
    "equirect_to_rays",
    "load_equirect",
    "rays_to_equirect",
    "render_view",
    "render_view_float",
    "rotation_from_ypr",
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
