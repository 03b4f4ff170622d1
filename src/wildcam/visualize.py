"""Drawings of incidence fields over images, like the paper's figures."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .camera import Intrinsics
from .incidence import incidence_field
from .io import write_bytes_atomic

__all__ = ["draw_field", "save_image_atomic"]


def _arrows(
    canvas: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    tangents: np.ndarray,
    scale: float,
    colour: tuple[int, int, int],
    thickness: int,
) -> None:
    for x, y, (tx, ty) in zip(xs, ys, tangents, strict=True):
        if not (np.isfinite(tx) and np.isfinite(ty)):
            continue
        tip = (int(round(x + scale * tx)), int(round(y + scale * ty)))
        cv2.arrowedLine(canvas, (int(round(x)), int(round(y))), tip, colour, thickness, cv2.LINE_AA, tipLength=0.25)


def draw_field(
    image: np.ndarray,
    field: np.ndarray,
    cell_to_pixel: np.ndarray,
    *,
    estimate: Intrinsics | None = None,
    arrows: int = 16,
) -> np.ndarray:
    """Draw the predicted field (orange arrows) and, if given, the field of ``estimate``
    (green arrows) over ``image``.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        field: ``(h, w, 3)`` rays on a grid whose cell ``(j, i)`` is image pixel
            ``cell_to_pixel @ [j, i, 1]``.
        cell_to_pixel: 3x3 diagonal affine.
        estimate: intrinsics whose own field is drawn for comparison.
        arrows: arrows across the longer side.

    Returns:
        ``(H, W, 3)`` uint8 RGB drawing. An arrow starts at a pixel and points along the ray's
        tangent ``(v1 / v3, v2 / v3)``: its length grows away from the principal point.
    """
    canvas = np.ascontiguousarray(image.copy())
    H, W = canvas.shape[:2]
    h, w = field.shape[:2]
    step = max(1, max(h, w) // arrows)
    rows = np.arange(step // 2, h, step)
    cols = np.arange(step // 2, w, step)
    jj, ii = np.meshgrid(cols, rows)
    xs = cell_to_pixel[0, 0] * jj.ravel() + cell_to_pixel[0, 2]
    ys = cell_to_pixel[1, 1] * ii.ravel() + cell_to_pixel[1, 2]
    rays = field[ii.ravel(), jj.ravel()].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        predicted = rays[:, :2] / rays[:, 2:3]
    scale = 0.5 * step * max(cell_to_pixel[0, 0], cell_to_pixel[1, 1]) / max(np.nanmax(np.abs(predicted)), 1e-6)
    thickness = max(1, round(max(H, W) / 400))
    if estimate is not None:
        true = incidence_field(estimate, normalize=False, dtype=np.float64)
        xi = np.clip(np.round(xs).astype(int), 0, W - 1)
        yi = np.clip(np.round(ys).astype(int), 0, H - 1)
        _arrows(canvas, xs, ys, true[yi, xi, :2], scale, (60, 220, 60), thickness)
    _arrows(canvas, xs, ys, predicted, scale, (255, 140, 0), thickness)
    return canvas


def save_image_atomic(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB uint8 image (format from the suffix) through a temporary file and a rename,
    so an existing file is never left half-written."""
    path = Path(path)
    suffix = path.suffix or ".png"
    try:
        ok, data = cv2.imencode(suffix, cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    except cv2.error:  # OpenCV raises, rather than returning False, for a suffix it has no encoder for
        ok = False
    if not ok:
        raise ValueError(f"{path}: cannot encode an image with suffix {suffix!r}")
    write_bytes_atomic(path, data.tobytes())
    return path
