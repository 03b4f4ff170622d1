"""Straight line segments of a photo, for geometric cues such as vanishing points.

Segments are found by OpenCV's line segment detector (LSD, von Gioi et al. 2012) on a grey
copy of the image whose long side is at most ``max_side`` pixels, and reported in the
pixel coordinates of the ORIGINAL image under the convention of :mod:`wildcam.camera`
(pixel ``(0, 0)`` is the centre of the top-left pixel): a resize by ``s`` maps
``c -> (c + 0.5) * s - 0.5``, so a coordinate found in the small image maps back by
``c -> (c + 0.5) / s - 0.5``.

A segment is a row ``(x1, y1, x2, y2)`` of a ``(N, 4)`` float64 array, in pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["to_grey", "detect_line_segments", "segment_lengths"]

# LSD's own Gaussian sub-sampling factor (OpenCV's default). Its reported coordinates are
# the sub-sampled ones divided by this factor, which under the pixel-centre convention is
# off by ``0.5 * (1 / scale - 1)`` pixels; :func:`detect_line_segments` corrects that.
_LSD_SCALE = 0.8


def to_grey(image: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 grey image from ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` RGB or
    ``(H, W, 4)`` RGBA input (uint8, or float in ``[0, 1]``)."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        image = image[..., :3]
        if image.dtype != np.uint8:
            image = _as_uint8(image)
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    if image.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")
    return np.ascontiguousarray(_as_uint8(image) if image.dtype != np.uint8 else image)


def _as_uint8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image, dtype=np.float64)
    if image.size and np.nanmax(image) <= 1.0:
        image = image * 255.0
    return np.clip(np.nan_to_num(image), 0, 255).round().astype(np.uint8)


def segment_lengths(segments: np.ndarray) -> np.ndarray:
    """``(N,)`` lengths in pixels of ``(N, 4)`` segments ``(x1, y1, x2, y2)``."""
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    return np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])


def detect_line_segments(
    image: np.ndarray,
    *,
    max_side: int = 640,
    min_length: float = 0.025,
    border: float = 0.015,
) -> np.ndarray:
    """Line segments of an image, in original pixel coordinates.

    Args:
        image: ``(H, W)`` grey or ``(H, W, 3)`` RGB image, uint8 (see :func:`to_grey`).
        max_side: the image is downscaled (``cv2.INTER_AREA``) so that its long side is at
            most this many pixels before detection; it is never upscaled.
        min_length: segments shorter than this fraction of the image diagonal are dropped
            (the diagonal is taken at whatever scale, so the filter is resolution-free).
        border: segments with both endpoints within this fraction of the long side of the
            same image edge are dropped: they are the frame of padded, cropped or undistorted
            images, not scene lines.

    Returns:
        ``(N, 4)`` float64 ``(x1, y1, x2, y2)`` in pixels of the ORIGINAL image, longest first.

    >>> img = np.zeros((480, 640), np.uint8); img[100:300, 100:400] = 255
    >>> segs = detect_line_segments(img)
    >>> segs.shape
    (4, 4)
    >>> bool(np.all(np.isclose(np.sort(segs[:, [1, 3]].ravel())[:2], 99.5, atol=0.1)))
    True
    """
    grey = to_grey(image)
    h, w = grey.shape
    scale = min(1.0, max_side / max(h, w))
    if scale < 1.0:
        small_w, small_h = max(1, round(w * scale)), max(1, round(h * scale))
        small = cv2.resize(grey, (small_w, small_h), interpolation=cv2.INTER_AREA)
    else:
        small_w, small_h, small = w, h, grey
    sx, sy = small_w / w, small_h / h

    detector = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, _LSD_SCALE)
    found = detector.detect(small)[0]
    if found is None or np.size(found) == 0:  # OpenCV 4 may return None; 5 returns (0, 4)
        return np.zeros((0, 4))
    # OpenCV 4.x: (N, 1, 4); OpenCV 5.x: (N, 4).
    segs = np.asarray(found, dtype=np.float64).reshape(-1, 4) + 0.5 * (1.0 / _LSD_SCALE - 1.0)

    lengths = segment_lengths(segs)
    keep = (lengths >= min_length * np.hypot(small_w, small_h)) & ~_on_border(
        segs, small_w, small_h, border * max(small_w, small_h)
    )
    segs, lengths = segs[keep], lengths[keep]
    segs = segs[np.argsort(-lengths, kind="stable")]

    # back to original pixels: c -> (c + 0.5) / s - 0.5
    segs[:, [0, 2]] = (segs[:, [0, 2]] + 0.5) / sx - 0.5
    segs[:, [1, 3]] = (segs[:, [1, 3]] + 0.5) / sy - 0.5
    return segs


def _on_border(segs: np.ndarray, width: int, height: int, margin: float) -> np.ndarray:
    """``(N,)`` True where both endpoints lie within ``margin`` pixels of the same image edge."""
    x, y = segs[:, [0, 2]], segs[:, [1, 3]]
    near = [x < margin - 0.5, x > width - 0.5 - margin, y < margin - 0.5, y > height - 0.5 - margin]
    return np.any([n.all(axis=1) for n in near], axis=0)
