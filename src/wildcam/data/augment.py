"""Augmentations of calibrated images that keep their intrinsics exact.

Every geometric edit returns ``(image, intr, T)``: the edited ``(H', W', C)`` uint8 image, its
:class:`~wildcam.camera.Intrinsics`, and the ``(3, 3)`` map ``T`` of pixel coordinates
(``x' = T @ [x, y, 1]``, OpenCV pixel centres). For resizes and crops ``K' = T @ K`` (the
paper's Eq. 8), so the incidence field is invariant: ``V'(x') = V(T^-1 x')``. A horizontal flip
also mirrors the scene: ``K' = T @ K @ diag(-1, 1, 1)`` and ``V'(x') = diag(-1, 1, 1) V(T^-1 x')``.
Randomness comes only from the ``np.random.Generator`` passed in.

Why there is no "shrink": the paper's resize-then-crop (per-axis resize by ``U(1, 2)``, crop back
to the original size) can only *lengthen* the focal length, i.e. narrow the field of view.
Widening it would need content outside the photo; resizing down and padding is not a real view
(the network would learn the border), so it is deliberately not offered. Wide views come from
panorama rendering (:mod:`wildcam.data.panorama_views`), whose FoV range reaches 120 degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import RESIZE_CONVENTIONS, Intrinsics, crop_transform, resize_transform

__all__ = [
    "AugmentConfig",
    "PhotometricConfig",
    "augment_image",
    "centred_crop",
    "crop",
    "hflip",
    "photometric_jitter",
    "random_hflip",
    "random_resize_crop",
    "resize_image",
    "resize_with_convention",
    "resize_long_side",
    "resize_to",
    "train_resize_crop",
    "soften",
    "undistort",
    "zoom_crop",
]

Edit = tuple[np.ndarray, Intrinsics, np.ndarray]


def _check(image: np.ndarray, intr: Intrinsics) -> None:
    if image.ndim not in (2, 3) or image.shape[:2] != (intr.height, intr.width):
        raise ValueError(f"image of shape {image.shape} does not match intrinsics {intr.width}x{intr.height}")


# ---------------------------------------------------------------------------------------- geometry
def resize_image(image: np.ndarray, width: int, height: int, enlarge: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Resize to exactly ``width x height`` with OpenCV (pixel-centre aligned, matching
    :func:`~wildcam.camera.resize_transform`): area averaging when shrinking both axes, else
    the OpenCV interpolation ``enlarge`` (bilinear by default)."""
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image.copy()
    interp = cv2.INTER_AREA if width <= w and height <= h else enlarge
    return cv2.resize(image, (int(width), int(height)), interpolation=interp)


def resize_with_convention(image: np.ndarray, width: int, height: int,
                           convention: str) -> tuple[np.ndarray, np.ndarray]:
    """``(resized, T)``: ``image`` (``(H, W[, C])``) resized bilinearly to ``width x height`` by a
    resize ``convention`` (a key of :data:`~wildcam.camera.RESIZE_CONVENTIONS`), in floating point
    and, for an integer image, rounded once (as PyTorch would resize and a file keep it), and the 3x3 map
    ``T`` from the original's pixels to the resized image's. ``half_pixel`` is what
    :func:`resize_image` does with OpenCV (which rounds its weights to 1/2048).

    >>> ramp = np.tile(np.arange(5, dtype=np.uint8) * 50, (2, 1))
    >>> resize_with_convention(ramp, 9, 2, "align_corners")[0][0].tolist()
    [0, 25, 50, 75, 100, 125, 150, 175, 200]
    """
    resize = RESIZE_CONVENTIONS[convention]
    h, w = image.shape[:2]
    out = image.astype(np.float64)
    for axis, side, new in ((1, w, width), (0, h, height)):
        u = np.clip(resize.position(np.arange(new), side, new), 0.0, side - 1.0)
        low = np.floor(u).astype(np.int64)  # u is clipped: low <= side - 1
        high = np.minimum(low + 1, side - 1)
        shape = [1] * out.ndim
        shape[axis] = new
        weight = (u - low).reshape(shape)
        out = np.take(out, low, axis=axis) * (1.0 - weight) + np.take(out, high, axis=axis) * weight
    (sx, _, dx), (sy, _, dy) = resize.transform(w, width), resize.transform(h, height)
    T = np.array([[sx, 0.0, dx], [0.0, sy, dy], [0.0, 0.0, 1.0]])
    if np.issubdtype(image.dtype, np.integer):
        limits = np.iinfo(image.dtype)
        out = np.clip(np.round(out), limits.min, limits.max)
    return out.astype(image.dtype), T


def resize_to(image: np.ndarray, intr: Intrinsics, width: int, height: int, enlarge: int = cv2.INTER_LINEAR) -> Edit:
    """Resize to exactly ``width x height`` (the aspect ratio may change: ``fy / fx`` then does);
    ``enlarge``: see :func:`resize_image`."""
    _check(image, intr)
    T = resize_transform(width / intr.width, height / intr.height)
    return resize_image(image, width, height, enlarge), intr.resized(width, height), T


def resize_long_side(image: np.ndarray, intr: Intrinsics, long_side: int) -> Edit:
    """Resize keeping the aspect ratio so that the longer side is ``long_side`` pixels.

    The short side is rounded to an integer, and K uses the exact per-axis factors of the integer
    sizes (so ``fy / fx`` may move by up to ``0.5 / short_side``).

    >>> img = np.zeros((480, 640, 3), np.uint8)
    >>> out, cam, T = resize_long_side(img, Intrinsics.from_fov(60, 640, 480), 320)
    >>> out.shape, cam.cx, cam.cy
    ((240, 320, 3), 159.5, 119.5)
    """
    s = long_side / max(intr.width, intr.height)
    width, height = max(1, round(intr.width * s)), max(1, round(intr.height * s))
    return resize_to(image, intr, width, height)


def crop(image: np.ndarray, intr: Intrinsics, x0: int, y0: int, width: int, height: int) -> Edit:
    """Keep the ``width x height`` window with top-left pixel ``(x0, y0)``; it must lie inside
    the image (no padding)."""
    _check(image, intr)
    if x0 < 0 or y0 < 0 or x0 + width > intr.width or y0 + height > intr.height:
        raise ValueError(f"crop {width}x{height}+{x0}+{y0} leaves the {intr.width}x{intr.height} image")
    out = image[y0 : y0 + height, x0 : x0 + width].copy()
    return out, intr.cropped(x0, y0, width, height), crop_transform(x0, y0)


def centred_crop(image: np.ndarray, intr: Intrinsics, fraction: float) -> Edit:
    """:func:`crop` of the centred window of ``fraction`` of each side (at least 16 pixels a
    side, at most the image): the view of a longer lens, whose focal in pixels is the photo's own."""
    w = min(intr.width, max(16, round(intr.width * fraction)))
    h = min(intr.height, max(16, round(intr.height * fraction)))
    return crop(image, intr, (intr.width - w) // 2, (intr.height - h) // 2, w, h)


def undistort(
    image: np.ndarray, intr: Intrinsics, dist: tuple[float, ...] | np.ndarray
) -> tuple[np.ndarray, Intrinsics]:
    """Remove lens distortion, keeping the size and only pixels that had image content.

    Args:
        image: ``(H, W[, C])`` uint8 photo taken with ``intr`` and OpenCV distortion ``dist``
            (``k1, k2, p1, p2[, k3 ...]``).

    Returns:
        ``(image', intr')``: the pinhole image of the same ``W x H`` and its exact intrinsics.
        The new K is ``cv2.getOptimalNewCameraMatrix`` with ``alpha = 0`` (no pixel falls
        outside the original frame), with both focals set to the larger of its two, so pixels
        stay square (zooming in keeps every pixel inside the frame).
    """
    _check(image, intr)
    dist_arr = np.asarray(dist, dtype=np.float64).reshape(-1)
    if not np.any(dist_arr):
        return image.copy(), intr
    size = (intr.width, intr.height)
    new_K, _ = cv2.getOptimalNewCameraMatrix(intr.K, dist_arr, size, 0.0, size)
    new_K[0, 0] = new_K[1, 1] = max(new_K[0, 0], new_K[1, 1])
    out = cv2.undistort(image, intr.K, dist_arr, None, new_K)
    return out, Intrinsics.from_K(new_K, intr.width, intr.height)


def random_resize_crop(image: np.ndarray, intr: Intrinsics, rng: np.random.Generator,
                       scale_range: tuple[float, float] = (1.0, 2.0), enlarge: int = cv2.INTER_LINEAR,
                       convention: str = "half_pixel") -> Edit:
    """The paper's augmentation: resize each axis independently by ``U(*scale_range)``, then crop
    back to the original size at a uniformly random integer offset.

    The factors applied are those of the integer sizes, ``round(w * sx) / w``. ``scale_range``
    must start at ``>= 1`` (the crop must stay inside the image; see the module docstring on why
    there is no shrinking). ``enlarge``: the OpenCV interpolation (bilinear by default).
    ``convention``: where the resize samples the original (:data:`~wildcam.camera.RESIZE_CONVENTIONS`):
    ``half_pixel`` resizes with OpenCV; ``align_corners`` and ``paper_code`` (the paper's released
    code, whose enlarged size is ``ceil(w * sx)``) resize bilinearly in floating point
    (:func:`resize_with_convention`). The same ``rng`` state draws the same factors and offsets
    under every convention.
    """
    _check(image, intr)
    lo, hi = scale_range
    if not 1.0 <= lo <= hi:
        raise ValueError(f"scale_range must satisfy 1 <= lo <= hi, got {scale_range}; wide views come "
                         "from panorama rendering, not from shrinking and padding")
    if convention not in RESIZE_CONVENTIONS:
        raise ValueError(f"unknown resize convention {convention!r}; choose from {sorted(RESIZE_CONVENTIONS)}")
    if convention != "half_pixel" and enlarge != cv2.INTER_LINEAR:
        raise ValueError(f"the {convention} convention is modelled for bilinear enlargements only")
    w, h = intr.width, intr.height
    size = math.ceil if convention == "paper_code" else round
    big_w = max(w, size(w * rng.uniform(lo, hi)))
    big_h = max(h, size(h * rng.uniform(lo, hi)))
    x0 = int(rng.integers(0, big_w - w + 1))
    y0 = int(rng.integers(0, big_h - h + 1))
    if convention == "half_pixel":
        big, big_intr, t_resize = resize_to(image, intr, big_w, big_h, enlarge)
    else:
        big, t_resize = resize_with_convention(image, big_w, big_h, convention)
        big_intr = intr.transformed(t_resize, big_w, big_h)
    out, out_intr, t_crop = crop(big, big_intr, x0, y0, w, h)
    return out, out_intr, t_crop @ t_resize


def zoom_crop(image: np.ndarray, intr: Intrinsics, rng: np.random.Generator, long_side: int = 320,
              scale_range: tuple[float, float] = (1.0, 2.0)) -> Edit:
    """The paper's resize-crop done at full resolution: the output has the size
    :func:`resize_long_side` gives (``W x H``), and shows a ``round(w / sx) x round(h / sy)``
    window of the original (random integer offset, ``sx, sy ~ U(*scale_range)`` per axis)
    resized to ``W x H``. Up to the rounding of the window this is the same edit as resizing by
    ``(sx, sy)`` at the training size and cropping back, but detail comes from the original
    pixels rather than from upsampling.
    """
    _check(image, intr)
    lo, hi = scale_range
    if not 1.0 <= lo <= hi:
        raise ValueError(f"scale_range must satisfy 1 <= lo <= hi, got {scale_range}")
    w, h = intr.width, intr.height
    s = long_side / max(w, h)
    out_w, out_h = max(1, round(w * s)), max(1, round(h * s))
    win_w = min(w, max(1, round(w / rng.uniform(lo, hi))))
    win_h = min(h, max(1, round(h / rng.uniform(lo, hi))))
    x0 = int(rng.integers(0, w - win_w + 1))
    y0 = int(rng.integers(0, h - win_h + 1))
    window, window_intr, t_crop = crop(image, intr, x0, y0, win_w, win_h)
    out, out_intr, t_resize = resize_to(window, window_intr, out_w, out_h)
    return out, out_intr, t_resize @ t_crop


def train_resize_crop(image: np.ndarray, intr: Intrinsics, rng: np.random.Generator, long_side: int = 320,
                      scale_range: tuple[float, float] = (1.0, 2.0)) -> Edit:
    """:func:`resize_long_side` to the training size, then :func:`random_resize_crop`."""
    small, small_intr, t1 = resize_long_side(image, intr, long_side)
    out, out_intr, t2 = random_resize_crop(small, small_intr, rng, scale_range)
    return out, out_intr, t2 @ t1


def hflip(image: np.ndarray, intr: Intrinsics) -> Edit:
    """Mirror left-right: ``x' = w - 1 - x``, ``cx' = w - 1 - cx``.

    ``T`` is the pixel map; the rays are mirrored too (``K' = T K diag(-1, 1, 1)``).
    """
    _check(image, intr)
    T = np.array([[-1.0, 0.0, intr.width - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return np.ascontiguousarray(image[:, ::-1]), intr.flipped_horizontally(), T


def random_hflip(image: np.ndarray, intr: Intrinsics, rng: np.random.Generator, p: float = 0.5) -> Edit:
    """:func:`hflip` with probability ``p``, else an unchanged copy and ``T = I``."""
    if rng.random() < p:
        return hflip(image, intr)
    _check(image, intr)
    return image.copy(), intr, np.eye(3)


# ---------------------------------------------------------------------------------------- photometric
@dataclass(frozen=True)
class PhotometricConfig:
    """Colour and quality jitter; none of it touches geometry.

    Attributes:
        brightness, contrast, saturation: factors drawn from ``U(1 - a, 1 + a)``.
        gamma: log-uniform range of the gamma exponent.
        p_gray: probability of converting to grey (3 equal channels), e.g. KITTI-like frames.
        p_blur / blur_sigma: probability and range (pixels) of a Gaussian blur.
        p_noise / noise_sigma: probability and range (grey levels) of Gaussian noise.
        p_jpeg / jpeg_quality: probability and quality range of JPEG re-compression.
    """

    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.3
    gamma: tuple[float, float] = (0.75, 1.35)
    p_gray: float = 0.05
    p_blur: float = 0.2
    blur_sigma: tuple[float, float] = (0.3, 1.2)
    p_noise: float = 0.2
    noise_sigma: tuple[float, float] = (1.0, 5.0)
    p_jpeg: float = 0.3
    jpeg_quality: tuple[int, int] = (30, 90)


def soften(image: np.ndarray, factor: float) -> np.ndarray:
    """Lose detail like an upsampled photo: area-downscale by ``factor`` (``>= 1``) and resize back
    bilinearly to the same ``W x H``. Geometry is untouched (both resizes keep pixel centres), so
    the image's K stays exact.

    >>> soften(np.zeros((4, 6, 3), np.uint8), 2.0).shape
    (4, 6, 3)
    """
    if not factor >= 1.0:
        raise ValueError(f"factor must be >= 1, got {factor}")
    h, w = image.shape[:2]
    small_w, small_h = max(1, round(w / factor)), max(1, round(h / factor))
    if (small_w, small_h) == (w, h):
        return image.copy()
    small = cv2.resize(image, (small_w, small_h), interpolation=cv2.INTER_AREA)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def photometric_jitter(image: np.ndarray, rng: np.random.Generator,
                       config: PhotometricConfig | None = None) -> np.ndarray:
    """Random brightness, contrast, saturation, gamma, grey, blur, noise and JPEG artefacts.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.

    Returns:
        ``(H, W, 3)`` uint8; the same draws from ``rng`` give the same image.
    """
    cfg = config or PhotometricConfig()
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected (H, W, 3) uint8, got {image.shape} {image.dtype}")
    x = image.astype(np.float32) / 255.0
    x = x * rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    mean = float(x.mean())
    x = (x - mean) * rng.uniform(1 - cfg.contrast, 1 + cfg.contrast) + mean
    gray = x @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    x = (x - gray[..., None]) * rng.uniform(1 - cfg.saturation, 1 + cfg.saturation) + gray[..., None]
    if rng.random() < cfg.p_gray:
        x = np.repeat((x @ np.array([0.299, 0.587, 0.114], dtype=np.float32))[..., None], 3, axis=2)
    gamma = math.exp(rng.uniform(math.log(cfg.gamma[0]), math.log(cfg.gamma[1])))
    x = np.clip(x, 0.0, 1.0) ** gamma
    if rng.random() < cfg.p_blur:
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=float(rng.uniform(*cfg.blur_sigma)))
    if rng.random() < cfg.p_noise:
        sigma = float(rng.uniform(*cfg.noise_sigma)) / 255.0
        x = x + rng.normal(0.0, sigma, size=x.shape).astype(np.float32)
    out = np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    if rng.random() < cfg.p_jpeg:
        quality = int(rng.integers(cfg.jpeg_quality[0], cfg.jpeg_quality[1] + 1))
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if ok:
            out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return out


# ---------------------------------------------------------------------------------------- pipeline
@dataclass(frozen=True)
class AugmentConfig:
    """The training pipeline of :func:`augment`.

    Attributes:
        long_side: images are first resized (aspect kept) to this long side.
        p_resize_crop: probability of :func:`random_resize_crop` (paper: always).
        scale_range: its per-axis factor range (``>= 1``).
        p_flip: probability of a horizontal flip.
        photometric: jitter settings, or None for none.
        crop_first: do the resize-crop as the equivalent crop of the full-resolution image
            followed by one resize to the training size, so a photo larger than the training
            size stays sharp (upsampling a downscaled photo would make blur a cue to the
            lengthened focal length). False: the literal order, downscale then resize-crop.
    """

    long_side: int = 320
    p_resize_crop: float = 1.0
    scale_range: tuple[float, float] = (1.0, 2.0)
    p_flip: float = 0.5
    photometric: PhotometricConfig | None = PhotometricConfig()
    crop_first: bool = True


def augment_image(image: np.ndarray, intr: Intrinsics, rng: np.random.Generator,
            config: AugmentConfig | None = None) -> Edit:
    """Resize to ``config.long_side`` keeping aspect, random resize-crop, flip, photometric jitter.

    Returns ``(image, intr, T)`` with ``T`` the composed pixel map (see the module docstring for
    the flip's mirrored rays).
    """
    cfg = config or AugmentConfig()
    if cfg.crop_first and rng.random() < cfg.p_resize_crop:
        out, out_intr, T = zoom_crop(image, intr, rng, cfg.long_side, cfg.scale_range)
    else:
        out, out_intr, T = resize_long_side(image, intr, cfg.long_side)
        if not cfg.crop_first and rng.random() < cfg.p_resize_crop:
            out, out_intr, t = random_resize_crop(out, out_intr, rng, cfg.scale_range)
            T = t @ T
    out, out_intr, t = random_hflip(out, out_intr, rng, cfg.p_flip)
    T = t @ T
    if cfg.photometric is not None:
        out = photometric_jitter(out, rng, cfg.photometric)
    return out, out_intr, T
