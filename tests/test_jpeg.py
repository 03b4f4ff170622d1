"""JPEG quality from a file's quantisation tables, and what it says about the resampling trace."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from wildcam.io import load_image
from wildcam.jpeg import ijg_luminance_table, quality_from_table


@given(st.integers(1, 100))
def test_every_ijg_table_reads_back_as_its_quality(quality):
    """Every IJG table is recognised (neighbouring qualities that share one table count alike)."""
    found = quality_from_table(ijg_luminance_table(quality).tolist())
    assert np.array_equal(ijg_luminance_table(found), ijg_luminance_table(quality))


def test_a_scaled_table_between_two_qualities_reads_as_the_nearer():
    table = np.clip(np.round(ijg_luminance_table(80) * 1.05), 1, 255)  # a little coarser than 80
    assert quality_from_table(table.tolist()) in (78, 79, 80)


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="64 entries"):
        quality_from_table([10] * 63)
    with pytest.raises(ValueError, match="64 entries"):
        quality_from_table([0] * 64)


@pytest.fixture
def photo() -> np.ndarray:
    rng = np.random.default_rng(0)
    return cv2.GaussianBlur((rng.random((96, 128, 3)) * 255).astype(np.uint8), (0, 0), 1.0)


@pytest.mark.parametrize("quality", [30, 75, 90, 95])
def test_loaded_jpegs_know_their_quality(tmp_path, photo, quality):
    Image.fromarray(photo).save(tmp_path / "pil.jpg", quality=quality)
    cv2.imwrite(str(tmp_path / "cv.jpg"), photo[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert load_image(tmp_path / "pil.jpg").jpeg_quality == quality
    assert load_image(tmp_path / "cv.jpg").jpeg_quality == quality


def test_other_formats_have_no_jpeg_quality(tmp_path, photo):
    Image.fromarray(photo).save(tmp_path / "a.png")
    Image.fromarray(photo).save(tmp_path / "a.webp", quality=60)
    assert load_image(tmp_path / "a.png").jpeg_quality is None
    assert load_image(tmp_path / "a.webp").jpeg_quality is None
