"""Whether a photo can be calibrated from its pixels: it must be big enough
(:func:`check_image_size`) and show something (:func:`blank_reason`).

A lens-cap shot, a video's fade to black or an over-exposed white frame is one colour give or
take the noise. The network still predicts a field for it (its own bias, which on black and white
frames fits no simple camera, so ``camera="auto"`` answered a 4-DoF camera with an off-centre
principal point), the line detector finds nothing, and a pooled ``--shared`` solve would take
that bias as one more frame's evidence. :func:`blank_reason` says when a photo is such a frame,
so the calibrator answers from what does not need pixels (the FoV prior, an EXIF focal) and says
why.

The test is the spread of the photo's grey levels between its 0.1st and 99.9th percentiles (so a
few hot pixels or a JPEG speck do not count as content): a frame is blank when that spread is at
most :data:`BLANK_MAX_SPREAD`. Measured on the 532 calibrated photos of ``shared/data``, the
smallest spread of a real photo is 22.7 (a cloudless sky cube face); JPEG noise on a flat frame
is 1-3 levels.

>>> import numpy as np
>>> blank_reason(np.zeros((48, 64, 3), np.uint8))
'the image shows no detail (its grey levels span 0.0 of 255)'
>>> photo = np.zeros((48, 64, 3), np.uint8); photo[:, 32:] = 200
>>> blank_reason(photo) is None
True
"""

from __future__ import annotations

import math

import numpy as np

from .io import ImageLoadError, LoadedImage

__all__ = ["BLANK_MAX_SPREAD", "MIN_IMAGE_SIDE", "blank_reason", "check_image_size", "grey_spread"]

#: the smallest image side (pixels) calibrated: below it there is no geometry to read
MIN_IMAGE_SIDE = 16

#: a photo whose grey levels span at most this (of 255, between the 0.1st and 99.9th percentiles) is blank
BLANK_MAX_SPREAD = 4.0
#: at most this many pixels are looked at (an evenly strided subsample of a larger photo)
MAX_SAMPLES = 65_536


def grey_spread(pixels: np.ndarray) -> float:
    """The spread of ``pixels``' grey levels (``(H, W, 3)`` or ``(H, W)``, uint8): the 99.9th
    minus the 0.1st percentile of the mean over channels, on at most :data:`MAX_SAMPLES` pixels
    (for uint8 read off a histogram of the channels' sum, to a third of a level).

    Raises:
        ValueError: not a 2-D or 3-D array, or an empty one.
    """
    array = np.asarray(pixels)
    if array.ndim not in (2, 3) or array.size == 0:
        raise ValueError(f"pixels must be a non-empty (H, W) or (H, W, C) array, got shape {array.shape}")
    height, width = array.shape[:2]
    stride = max(1, math.ceil(math.sqrt(height * width / MAX_SAMPLES)))
    sample = array[::stride, ::stride]
    if sample.dtype != np.uint8:
        grey = (sample.mean(axis=2) if sample.ndim == 3 else sample).astype(np.float64)
        low, high = np.percentile(grey, [0.1, 99.9])
        return float(high - low)
    # uint8: the channels' sum (0 to 255 * channels) counted, its percentiles read off the counts
    channels = sample.shape[2] if sample.ndim == 3 else 1
    total = sample.sum(axis=2, dtype=np.uint16) if sample.ndim == 3 else sample.astype(np.uint16)
    cumulative = np.cumsum(np.bincount(total.ravel(), minlength=255 * channels + 1))
    n = int(cumulative[-1])
    low, high = (int(np.searchsorted(cumulative, q * n, side="left")) for q in (0.001, 0.999))
    return float(high - low) / channels


def blank_reason(pixels: np.ndarray) -> str | None:
    """Why ``pixels`` (``(H, W, 3)`` uint8) cannot be calibrated from its content, or None when it
    shows detail (its :func:`grey_spread` is over :data:`BLANK_MAX_SPREAD`)."""
    spread = grey_spread(pixels)
    if spread > BLANK_MAX_SPREAD:
        return None
    return f"the image shows no detail (its grey levels span {spread:.1f} of 255)"


def check_image_size(loaded: LoadedImage) -> LoadedImage:
    """``loaded`` itself when both its sides have at least :data:`MIN_IMAGE_SIDE` pixels.

    Raises:
        wildcam.io.ImageLoadError: a smaller image (there is no geometry to read in it).
    """
    height, width = loaded.pixels.shape[:2]
    if min(width, height) < MIN_IMAGE_SIDE:
        raise ImageLoadError(f"{loaded.path}: the image is {width}x{height} px; calibration needs at least "
                             f"{MIN_IMAGE_SIDE} px on each side")
    return loaded
