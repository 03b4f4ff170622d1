"""Depth maps to coloured point clouds with a camera's K (paper Eq. 1: ``P = D(x) K^-1 x``).

A pixel ``(u, v)`` (OpenCV centres, see :mod:`wildcam.camera`) of depth ``z`` metres becomes the
camera-frame point ``((u - cx) z / fx, (v - cy) z / fy, z)``: x right, y down, z forward.

Depth files (:func:`read_depth`): 16-bit PNG in millimetres (``png_scale`` units per metre;
TUM RGB-D uses 5000), ``.npy`` / ``.npz`` (key ``depth``, else the first array) in metres, and
OpenEXR in metres when this OpenCV can read it. Zero, negative, NaN and infinite depths are
invalid and skipped.

A depth map of another resolution than the image is taken as a resize of the image's frame
(``depth_scale_to="image"``): its exact K is ``intr.resized(w_d, h_d)``, so each depth sample
lands where it belongs in the image without resampling the depth.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..camera import Intrinsics
from ..io import rgb_pixels, write_bytes_atomic

__all__ = [
    "DEPTH_SUFFIXES",
    "DepthReadError",
    "PNG_UNITS_PER_METRE",
    "depth_camera",
    "depth_to_points",
    "read_depth",
    "write_ply",
]

#: 16-bit PNG depth units per metre (millimetres)
PNG_UNITS_PER_METRE = 1000.0
DEPTH_SUFFIXES = (".png", ".npy", ".npz", ".exr")


class DepthReadError(ValueError):
    """A depth file could not be read; the message starts with the path."""


# ---------------------------------------------------------------------------------------- reading
def _as_depth(array: Any, path: Path) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if array.ndim != 2 or array.size == 0:
        raise DepthReadError(f"{path}: a depth map must be a 2-D (H, W) array, got shape {array.shape}")
    if array.dtype.kind not in "uif":
        raise DepthReadError(f"{path}: a depth map must be numeric, got dtype {array.dtype}")
    return array.astype(np.float32)


def _read_png(path: Path, png_scale: float) -> np.ndarray:
    data = np.fromfile(path, dtype=np.uint8)
    array = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if array is None:
        raise DepthReadError(f"{path}: not a readable PNG")
    if array.dtype != np.uint16 or array.ndim != 2:
        channels = 1 if array.ndim == 2 else array.shape[2]
        raise DepthReadError(f"{path}: a depth PNG must be single-channel 16-bit, got {channels} channel(s) of "
                             f"{array.dtype}")
    return array.astype(np.float32) / np.float32(png_scale)


def _read_numpy(path: Path) -> np.ndarray:
    try:
        loaded = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise DepthReadError(f"{path}: not a readable numpy file ({exc})") from None
    if isinstance(loaded, np.lib.npyio.NpzFile):
        with loaded:
            if not loaded.files:
                raise DepthReadError(f"{path}: the .npz holds no arrays")
            key = "depth" if "depth" in loaded.files else loaded.files[0]
            try:
                return loaded[key]
            except ValueError as exc:
                raise DepthReadError(f"{path}: cannot read array {key!r} ({exc})") from None
    return loaded


def _read_exr(path: Path) -> np.ndarray:
    if not cv2.haveImageReader(str(path)):
        raise DepthReadError(f"{path}: EXR depth is unsupported here: this OpenCV cannot read OpenEXR (built "
                             "without it, or OPENCV_IO_ENABLE_OPENEXR=1 was not set before start); convert it to "
                             ".npy (metres) or a 16-bit PNG (millimetres)")
    array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise DepthReadError(f"{path}: not a readable EXR")
    if array.ndim == 3:
        if not all(np.array_equal(array[..., 0], array[..., i], equal_nan=True) for i in range(array.shape[2])):
            raise DepthReadError(f"{path}: a depth EXR must have one channel (or equal channels)")
        array = array[..., 0]
    return array


def read_depth(path: str | Path, *, png_scale: float = PNG_UNITS_PER_METRE) -> np.ndarray:
    """Read a depth map in metres.

    Args:
        path: ``.png`` (16-bit, ``png_scale`` units per metre), ``.npy`` / ``.npz`` (metres;
            key ``depth`` else the first array) or ``.exr`` (metres, if OpenCV can read it).
        png_scale: PNG units per metre (1000: millimetres; TUM RGB-D: 5000).

    Returns:
        ``(H, W)`` float32 metres; invalid samples stay 0 / NaN / inf.

    Raises:
        DepthReadError: missing, unreadable, unsupported, or not a 2-D numeric map.
    """
    path = Path(path)
    if not path.exists():
        raise DepthReadError(f"{path}: no such file")
    if not path.is_file():
        raise DepthReadError(f"{path}: not a regular file")
    if not png_scale > 0:
        raise DepthReadError(f"{path}: png_scale must be positive, got {png_scale}")
    suffix = path.suffix.lower()
    if suffix == ".png":
        return _read_png(path, png_scale)
    if suffix in (".npy", ".npz"):
        return _as_depth(_read_numpy(path), path)
    if suffix == ".exr":
        return _as_depth(_read_exr(path), path)
    raise DepthReadError(f"{path}: unsupported depth format {suffix!r} (use one of {', '.join(DEPTH_SUFFIXES)})")


# ---------------------------------------------------------------------------------------- geometry
def depth_camera(intr: Intrinsics, depth_shape: tuple[int, ...], depth_scale_to: str | None = None) -> Intrinsics:
    """The K of a depth map of shape ``(H_d, W_d)`` that belongs to the image ``intr`` describes.

    ``depth_scale_to=None``: the depth must have the image's size. ``"image"``: the depth map
    is a resize of the image's frame (any per-axis factors); its exact K is
    ``intr.resized(W_d, H_d)``.

    Raises:
        ValueError: a size mismatch without ``depth_scale_to="image"``, or a bad option.
    """
    if depth_scale_to not in (None, "image"):
        raise ValueError(f"depth_scale_to must be None or 'image', got {depth_scale_to!r}")
    if len(depth_shape) != 2 or min(depth_shape) < 1:
        raise ValueError(f"depth must be a non-empty (H, W) array, got shape {tuple(depth_shape)}")
    hd, wd = int(depth_shape[0]), int(depth_shape[1])
    if (wd, hd) == intr.size:
        return intr
    if depth_scale_to is None:
        raise ValueError(f"depth map is {wd}x{hd} but the image is {intr.width}x{intr.height}; pass "
                         "depth_scale_to='image' if the depth map is a resize of the image")
    return intr.resized(wd, hd)


def depth_to_points(depth: np.ndarray, intr: Intrinsics, image: Any = None, *,
                    depth_scale_to: str | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project a depth map.

    Args:
        depth: ``(H_d, W_d)`` depth in metres along the optical axis (z, not ray length);
            0, negative, NaN and inf are skipped.
        intr: K of the image (its size is the image's).
        image: optional image of ``intr``'s size for colours: ``(H, W, 3)`` uint8 RGB, or
            anything :func:`~wildcam.io.rgb_pixels` takes (grey, RGBA, a PIL image).
        depth_scale_to: see :func:`depth_camera`; with ``"image"`` the colours are the image
            resized to the depth's size (area average when shrinking, else bilinear; pixel
            centres aligned like the K).

    Returns:
        ``(points, colours)``: ``(N, 3)`` float64 camera-frame metres for the valid pixels in
        row-major order, and ``(N, 3)`` uint8 RGB, or None without ``image``.
    """
    depth = np.asarray(depth)
    cam = depth_camera(intr, depth.shape, depth_scale_to)
    z_all = depth.astype(np.float64)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z_all) & (z_all > 0)
    rows, cols = np.nonzero(valid)
    z = z_all[rows, cols]
    points = np.stack([(cols - cam.cx) * z / cam.fx, (rows - cam.cy) * z / cam.fy, z], axis=1)
    if image is None:
        return points, None
    rgb = _image_rgb(image, intr)
    if cam is not intr:
        from ..data.augment import resize_image  # the one pixel-centre-aligned image resize

        rgb = resize_image(rgb, cam.width, cam.height)
    return points, np.ascontiguousarray(rgb[rows, cols])


def _image_rgb(image: Any, intr: Intrinsics) -> np.ndarray:
    image = rgb_pixels(image)
    if image.shape[:2] != (intr.height, intr.width):
        raise ValueError(f"image of shape {image.shape} does not match the intrinsics' {intr.width}x{intr.height}")
    return image


# ---------------------------------------------------------------------------------------- PLY
def write_ply(path: str | Path, points: np.ndarray, colours: np.ndarray | None = None) -> Path:
    """Write a binary little-endian PLY: ``x, y, z`` float32 (+ ``red, green, blue`` uchar).

    Written to a temporary file beside ``path`` and renamed over it, so ``path`` is either the
    old file or the complete new one.

    Args:
        points: ``(N, 3)`` coordinates (metres).
        colours: ``(N, 3)`` uint8 RGB, or None for an uncoloured cloud.
    """
    path = Path(path)
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got shape {points.shape}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colours is not None:
        colours = np.asarray(colours)
        if colours.shape != points.shape or colours.dtype != np.uint8:
            raise ValueError(f"colours must be (N, 3) uint8 like points {points.shape}, got {colours.dtype} "
                             f"{colours.shape}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(points), dtype=fields)
    for i, axis in enumerate("xyz"):
        vertices[axis] = points[:, i]
    if colours is not None:
        for i, channel in enumerate(("red", "green", "blue")):
            vertices[channel] = colours[:, i]
    types = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment written by wildcam",
              f"element vertex {len(points)}", *(f"property {types[t]} {name}" for name, t in fields), "end_header"]
    write_bytes_atomic(path, ("\n".join(header) + "\n").encode("ascii") + vertices.tobytes())
    return path
