"""Letterbox / pillarbox bars: detection, the symmetric trim, and calibrating from the content."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from wildcam.borders import (
    MIN_BAR_SHARE,
    MIN_CONTENT_SHARE,
    TRIM_MARGIN,
    Borders,
    find_uniform_borders,
    symmetric_trim,
)
from wildcam.framing import photo_bars, trimmed_photo
from wildcam.io import LoadedImage

DATA = Path(__file__).parent / "data"


def _content(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Textured RGB content: no row or column of it is uniform."""
    rng = np.random.default_rng(seed)
    return rng.integers(30, 220, size=(height, width, 3), dtype=np.uint8)


def _boxed(content: np.ndarray, left: int, top: int, colour: int = 0) -> np.ndarray:
    h, w = content.shape[:2]
    out = np.full((h + 2 * top, w + 2 * left, 3), colour, np.uint8)
    out[top : top + h, left : left + w] = content
    return out


def _jpeg(image: np.ndarray, quality: int = 85) -> np.ndarray:
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, "JPEG", quality=quality)
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))


def _trim(image: np.ndarray) -> Borders:
    return symmetric_trim(find_uniform_borders(image), image.shape[1], image.shape[0])


def test_letterbox_and_pillarbox_are_measured_exactly_without_compression() -> None:
    content = _content(120, 160)
    found, colours = find_uniform_borders(_boxed(content, 0, 30, colour=16))
    assert found == Borders(0, 30, 0, 30)
    assert colours["top"].tolist() == [16, 16, 16] and colours["bottom"].tolist() == [16, 16, 16]
    assert _trim(_boxed(content, 0, 30)) == Borders(0, 30 + TRIM_MARGIN, 0, 30 + TRIM_MARGIN)
    assert _trim(_boxed(content, 25, 0)) == Borders(25 + TRIM_MARGIN, 0, 25 + TRIM_MARGIN, 0)
    m = TRIM_MARGIN
    assert _trim(_boxed(content, 20, 12)) == Borders(20 + m, 12 + m, 20 + m, 12 + m)


def test_compressed_bars_are_trimmed_past_their_ringing() -> None:
    """After a JPEG save the last rows of a bar ring; the margin takes them with it."""
    real = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    boxed = _jpeg(_boxed(real, 0, 61), quality=75)
    trim = _trim(boxed)
    assert trim.left == trim.right == 0 and trim.top == trim.bottom
    assert 61 <= trim.top <= 61 + TRIM_MARGIN


@pytest.mark.parametrize(
    "case",
    ["no bars", "one-sided band", "two colours", "blank", "too wide", "thin"],
)
def test_what_is_not_a_letterbox_is_left_alone(case: str) -> None:
    content = _content(200, 240, seed=1)
    if case == "one-sided band":  # a blown-out sky at the top only
        content[:50] = 255
    elif case == "two colours":  # a white band over the content, a black one under it
        content = _boxed(content, 0, 30, colour=0)
        content[:30] = 255
    elif case == "blank":
        content = np.full((200, 240, 3), 128, np.uint8)
    elif case == "too wide":  # bars leave under MIN_CONTENT_SHARE of the height
        content = _boxed(_content(int(200 * MIN_CONTENT_SHARE) - 2 * TRIM_MARGIN - 4, 240), 0, 100)
    elif case == "thin":  # one row of black on each side: under MIN_BAR_SHARE
        content = _boxed(content, 0, 1)
    assert _trim(content) == Borders()


def test_rejects_what_is_not_an_image() -> None:
    with pytest.raises(ValueError, match="both sides >= 2"):
        find_uniform_borders(np.zeros((1, 10, 3), np.uint8))


@settings(max_examples=40, deadline=None)
@given(
    left=st.integers(0, 40),
    top=st.integers(0, 40),
    colour=st.integers(0, 255),
    width=st.integers(60, 160),
    height=st.integers(60, 160),
    seed=st.integers(0, 2**16),
)
def test_trim_is_symmetric_and_covers_the_bars(left: int, top: int, colour: int, width: int, height: int,
                                               seed: int) -> None:
    """Whatever the bars, the trim is equal on opposite edges, and it is each bar plus the margin
    exactly when the bar is wide enough and leaves enough content, else nothing."""
    boxed = _boxed(_content(height, width, seed), left, top, colour)
    trim = _trim(boxed)
    assert trim.left == trim.right and trim.top == trim.bottom
    for bar, cut, side in ((left, trim.left, boxed.shape[1]), (top, trim.top, boxed.shape[0])):
        acts = bar >= max(2, MIN_BAR_SHARE * side) and side - 2 * (bar + TRIM_MARGIN) >= MIN_CONTENT_SHARE * side
        assert cut == (bar + TRIM_MARGIN if acts else 0)


def test_photo_bars_never_trims_a_camera_frame() -> None:
    boxed = _boxed(_content(120, 160), 0, 30)
    plain = LoadedImage(pixels=boxed, path=Path("boxed.png"))
    assert photo_bars(plain) == Borders(0, 30 + TRIM_MARGIN, 0, 30 + TRIM_MARGIN)
    framed = LoadedImage(pixels=boxed, path=Path("boxed.jpg"), exif={"exif_width": 160, "exif_height": 180})
    assert photo_bars(framed) is None  # EXIF describes this very frame: the bands are the scene
    assert photo_bars(framed, use_exif=False) is not None
    trimmed = trimmed_photo(plain, photo_bars(plain))
    assert trimmed.size == (160, 120 - 2 * TRIM_MARGIN) and trimmed.pixels.flags.c_contiguous


@pytest.fixture(scope="module")
def calibrator():
    from wildcam import Calibrator

    return Calibrator()


def test_a_letterboxed_photo_is_calibrated_from_its_content(calibrator) -> None:
    """K of the boxed photo is K of the trimmed content moved by the trim: the same focal lengths,
    the principal point shifted by the bars (to 1e-9 px), the same camera model."""
    real = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    boxed = _boxed(real, 0, 70, colour=16)
    result = calibrator.calibrate(boxed)
    cut = TRIM_MARGIN
    inner = calibrator.calibrate(np.ascontiguousarray(real[cut:-cut]))
    k, ki = result.intrinsics, inner.intrinsics
    assert (k.width, k.height) == boxed.shape[1::-1]
    assert k.fx == pytest.approx(ki.fx, rel=1e-12) and k.fy == pytest.approx(ki.fy, rel=1e-12)
    assert k.cx == pytest.approx(ki.cx, abs=1e-9) and k.cy == pytest.approx(ki.cy + 70 + cut, abs=1e-9)
    assert result.camera_model == inner.camera_model
    assert result.evidence["borders"] == {"left": 0, "top": 70 + cut, "right": 0, "bottom": 70 + cut, "trimmed": True}
    if result.camera_model == "simple":  # symmetric bars keep a centred principal point centred
        assert k.cy == pytest.approx((k.height - 1) / 2)
    whole = calibrator.calibrate(boxed, trim_borders=False)
    assert "borders" not in whole.evidence
    assert result.cell_to_pixel is not None
    cell = np.array([0.0, 0.0, 1.0])
    assert (result.cell_to_pixel @ cell)[1] == pytest.approx((inner.cell_to_pixel @ cell)[1] + 70 + cut)


def test_cli_reports_the_bars_and_can_keep_them(tmp_path: Path, capsys) -> None:
    from wildcam.cli import main

    real = np.asarray(Image.open(DATA / "hololens.jpg").convert("RGB"))
    path = tmp_path / "pillarbox.png"
    Image.fromarray(_boxed(real, 90, 0)).save(path)
    assert main(["calibrate", str(path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["evidence"]["borders"]["left"] == 90 + TRIM_MARGIN
    assert record["width"] == real.shape[1] + 180
    assert main(["calibrate", str(path), "--json", "--no-trim-borders"]) == 0
    assert "borders" not in json.loads(capsys.readouterr().out)["evidence"]
    assert main(["calibrate", str(path)]) == 0
    assert f"bars of {90 + TRIM_MARGIN}/0 px trimmed" in capsys.readouterr().out


def test_shared_frames_trim_the_bars_every_frame_has(calibrator) -> None:
    """Frames of a letterboxed video: the pooled calibration is the content's, moved by the trim,
    which is the narrowest frame's (a dark frame's bars reach into its content)."""
    real = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    frames = [_boxed(real, 0, 40), _boxed(np.roll(real, 9, axis=1), 0, 40)]
    dark = frames[1].copy()
    dark[40:60] = 0  # its top bar looks 20 px deeper
    result = calibrator.calibrate_shared([frames[0], dark])
    cut = 40 + TRIM_MARGIN
    assert result.evidence["borders"]["top"] == cut
    inner = calibrator.calibrate_shared([np.ascontiguousarray(f[cut:-cut]) for f in (frames[0], dark)])
    assert result.intrinsics.fx == pytest.approx(inner.intrinsics.fx, rel=1e-12)
    assert result.intrinsics.cy == pytest.approx(inner.intrinsics.cy + cut, abs=1e-9)
    kept = calibrator.calibrate_shared([frames[0], dark], trim_borders=False)
    assert "borders" not in kept.evidence


def test_shared_bars_need_every_frame_boxed() -> None:
    from wildcam.framing import shared_bars

    content = _content(120, 160)
    boxed = LoadedImage(pixels=_boxed(content, 0, 30), path=Path("a.png"))
    bare = LoadedImage(pixels=_content(180, 160, seed=5), path=Path("b.png"))
    assert shared_bars([boxed, boxed]) == Borders(0, 30 + TRIM_MARGIN, 0, 30 + TRIM_MARGIN)
    assert shared_bars([boxed, bare]) is None
