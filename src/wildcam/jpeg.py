"""How strongly a JPEG file was compressed: its quality on the IJG scale, from its quantisation tables.

Most encoders (libjpeg, Pillow, OpenCV, browsers, most editors) scale the example luminance table
of the JPEG standard (ITU-T T.81, Annex K) by the IJG rule: ``scale = 5000 / q`` below
quality 50, else ``200 - 2 q``, and each entry becomes ``clamp((T * scale + 50) // 100, 1, 255)``.
:func:`quality_from_table` inverts that rule: the quality whose scaled table is nearest the file's
in log units. Cameras and phones often use tables of their own; their estimate is then the IJG
quality of about the same coarseness, which is what matters here: a strong compression erases the
periodic trace a resize leaves (:mod:`wildcam.cues.resampling`).

>>> quality_from_table(ijg_luminance_table(75))
75
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image

__all__ = ["IJG_LUMINANCE", "ijg_luminance_table", "jpeg_quality", "quality_from_table"]

#: the example luminance quantisation table of ITU-T T.81 Annex K, row-major (natural order)
IJG_LUMINANCE = (
    16, 11, 10, 16, 24, 40, 51, 61,
    12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77,
    24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101,
    72, 92, 95, 98, 112, 100, 103, 99,
)  # fmt: skip


def ijg_luminance_table(quality: int) -> np.ndarray:
    """``(64,)`` int: the luminance table an IJG encoder writes at ``quality`` (1-100), row-major.

    >>> ijg_luminance_table(50)[:4].tolist(), ijg_luminance_table(100)[:4].tolist()
    ([16, 11, 10, 16], [1, 1, 1, 1])
    """
    if not 1 <= quality <= 100:
        raise ValueError(f"quality must be within 1-100, got {quality}")
    scale = 5000 // quality if quality < 50 else 200 - 2 * quality
    return np.clip((np.array(IJG_LUMINANCE) * scale + 50) // 100, 1, 255)


_LOG_TABLES = np.log(np.stack([ijg_luminance_table(q) for q in range(1, 101)]).astype(np.float64))


def quality_from_table(table: Sequence[int]) -> int:
    """The IJG quality (1-100) whose luminance table is nearest ``table`` (64 entries, row-major,
    as Pillow's ``Image.quantization[0]``), by the mean absolute difference of their logs; ties go
    to the higher quality.

    >>> quality_from_table([1] * 64), quality_from_table([255] * 64)
    (100, 1)
    """
    values = np.asarray(table, dtype=np.float64)
    if values.shape != (64,) or not np.all(values >= 1):
        raise ValueError(f"a quantisation table has 64 entries of at least 1, got shape {values.shape}")
    distance = np.abs(_LOG_TABLES - np.log(values)).mean(axis=1)
    return int(100 - np.argmin(distance[::-1]))


def jpeg_quality(image: Image.Image) -> int | None:
    """The IJG quality of an opened JPEG file (:func:`quality_from_table` of its luminance table;
    also for MPO, the JPEG container some cameras write); None for any other format or a JPEG
    without a usable table."""
    if image.format not in ("JPEG", "MPO"):
        return None
    tables = getattr(image, "quantization", None) or {}
    table = tables.get(0)
    if table is None or len(table) != 64:
        return None
    try:
        return quality_from_table(list(table))
    except ValueError:
        return None
