"""Image loading: EXIF orientation, formats, and a clear error for every kind of bad file."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from wildcam.io import ImageLoadError, displayed_size, load_image, rgb_pixels


def write_jpeg(path, array, orientation=None):
    image = Image.fromarray(array)
    exif = image.getexif()
    if orientation is not None:
        exif[0x0112] = orientation
    image.save(path, exif=exif.tobytes())
    return path


def test_plain_rgb(tmp_path):
    array = np.zeros((30, 40, 3), np.uint8)
    array[:, :20] = 255
    loaded = load_image(write_jpeg(tmp_path / "a.jpg", array))
    assert loaded.pixels.shape == (30, 40, 3) and loaded.pixels.dtype == np.uint8
    assert loaded.size == (40, 30) and loaded.orientation == 1


def test_exif_rotation_is_applied(tmp_path):
    """Orientation 6 (rotate 90 CW to display): a 40x30 stored image displays as 30x40."""
    array = np.zeros((30, 40, 3), np.uint8)
    array[:5, :5] = 255  # bright top-left corner as stored
    loaded = load_image(write_jpeg(tmp_path / "r.jpg", array, orientation=6))
    assert loaded.size == (30, 40) and loaded.stored_size == (40, 30) and loaded.orientation == 6
    # rotating 90 degrees clockwise moves the stored top-left corner to the top-right
    assert loaded.pixels[:5, -5:].mean() > 200 and loaded.pixels[:5, :5].mean() < 50


def test_grey_and_16_bit_png(tmp_path):
    Image.fromarray(np.full((10, 12), 7, np.uint8)).save(tmp_path / "g.png")
    assert load_image(tmp_path / "g.png").pixels.shape == (10, 12, 3)
    Image.fromarray(np.arange(120, dtype=np.uint16).reshape(10, 12) * 500).save(tmp_path / "d.png")
    assert load_image(tmp_path / "d.png").pixels.max() == 255


def test_rgba_png(tmp_path):
    Image.fromarray(np.zeros((10, 12, 4), np.uint8)).save(tmp_path / "a.png")
    assert load_image(tmp_path / "a.png").pixels.shape == (10, 12, 3)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: p / "missing.jpg", "no such file"),
        (lambda p: p, "not a regular file"),
        (lambda p: (p / "empty.jpg").write_bytes(b"") or p / "empty.jpg", "empty"),  # write_bytes returns 0
        (lambda p: (p / "text.jpg").write_bytes(b"hello, not an image") and p / "text.jpg", "not an image"),
    ],
    ids=["missing", "directory", "empty", "text"],
)
def test_bad_files_raise_clear_errors(tmp_path, make, message):
    with pytest.raises(ImageLoadError, match=message):
        load_image(make(tmp_path))


def test_truncated_jpeg(tmp_path):
    rng = np.random.default_rng(0)
    path = write_jpeg(tmp_path / "t.jpg", rng.integers(0, 255, (200, 200, 3), dtype=np.uint8))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(ImageLoadError, match="cannot decode"):
        load_image(path)


def test_huge_image_refused_before_decoding(tmp_path):
    path = tmp_path / "big.png"
    Image.new("L", (3000, 3000)).save(path)
    with pytest.raises(ImageLoadError, match="over the limit"):
        load_image(path, max_pixels=1_000_000)


def test_same_camera_from_exif_needs_every_field_to_agree(tmp_path):
    from wildcam.exif import same_camera_from_exif

    path = tmp_path / "zoomed.jpg"
    exif = Image.Exif()
    exif[0x010F], exif[0x0110] = "Apple", "iPhone 6"
    exif.get_ifd(0x8769).update({0x920A: 4.15, 0xA405: 29.0, 0xA404: 2.0})
    Image.fromarray(np.zeros((30, 40, 3), np.uint8)).save(path, exif=exif)
    zoomed = load_image(path).exif
    assert zoomed["digital_zoom_ratio"] == 2.0 and zoomed["focal_length_35mm"] == 29.0
    plain = {k: v for k, v in zoomed.items() if k != "digital_zoom_ratio"}
    size = (40, 30)
    assert same_camera_from_exif(plain, size, dict(plain), size) is not None
    assert same_camera_from_exif(plain, size, {**plain, "digital_zoom_ratio": 1.0}, size) is not None
    assert same_camera_from_exif(plain, size, zoomed, size) is None  # digital zoom differs
    assert same_camera_from_exif(plain, size, plain, (30, 40)) is None  # another size
    assert same_camera_from_exif(plain, size, {**plain, "model": "iPhone 7"}, size) is None
    assert same_camera_from_exif(plain, size, {**plain, "focal_length_35mm": 52.0}, size) is None
    assert same_camera_from_exif({}, size, {}, size) is None  # no EXIF: never tied


def write_heic(path, array, orientation=None, focal_35mm=None):
    """``array`` saved as HEIC by pillow-heif, with an EXIF orientation and 35 mm focal if given."""
    pillow_heif = pytest.importorskip("pillow_heif")
    exif = Image.Exif()
    if orientation is not None:
        exif[0x0112] = orientation
    if focal_35mm is not None:
        exif.get_ifd(0x8769)[0xA405] = focal_35mm
    pillow_heif.from_pillow(Image.fromarray(array)).save(path, quality=95, exif=exif.tobytes())
    return path


def test_heic_photo_is_read_as_displayed_with_its_exif(tmp_path):
    """A HEIC photo (the iPhone's format) stored 40x30 with orientation 6 displays as 30x40, with
    the stored top-left corner at the top right, as the same photo saved as JPEG does; its EXIF
    focal is read. The file's name does not matter: the format is read from its first bytes."""
    array = np.zeros((30, 40, 3), np.uint8)
    array[:8, :8] = 255
    path = write_heic(tmp_path / "IMG_0001.jpg", array, orientation=6, focal_35mm=26)
    loaded = load_image(path)
    assert loaded.size == (30, 40) and loaded.stored_size == (40, 30) and loaded.orientation == 6
    assert loaded.pixels[:5, -5:].mean() > 200 and loaded.pixels[:5, :5].mean() < 50
    assert loaded.exif["focal_length_35mm"] == 26
    assert displayed_size(path) == (30, 40) == displayed_size(write_jpeg(tmp_path / "r.jpg", array, orientation=6))
    jpeg = load_image(write_jpeg(tmp_path / "same.jpg", array, orientation=6))
    assert np.abs(loaded.pixels.astype(int) - jpeg.pixels.astype(int)).mean() < 8


def test_heic_bad_files_raise_clear_errors(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    path = write_heic(tmp_path / "t.heic", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    with pytest.raises(ImageLoadError, match="over the limit"):
        load_image(path, max_pixels=1000)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageLoadError, match="cannot decode"):
        load_image(path)
    monkeypatch.setitem(__import__("sys").modules, "pillow_heif", None)  # as if not installed
    with pytest.raises(ImageLoadError, match="needs pillow-heif"):
        load_image(path)


def _gradient(height: int, width: int) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width]
    return np.stack([x * 255 // width, y * 255 // height, (x + y) % 256], axis=2).astype(np.uint8)


def test_a_jpeg_over_the_limit_is_decoded_smaller_only_when_allowed(tmp_path):
    """A 641x481 JPEG at a limit of 100 000 pixels: refused by default; with
    ``reduce_large_jpeg`` decoded at 1/2 (321x241 fits, the last column and row standing for one
    file pixel), at 1/4 under 20 000, refused under 1/8's 4 941 (81x61). The pixels are the file's
    averaged over 2x2 blocks."""
    array = _gradient(481, 641)
    path = tmp_path / "big.jpg"
    Image.fromarray(array).save(path, quality=95)
    with pytest.raises(ImageLoadError, match="over the limit"):
        load_image(path, max_pixels=100_000)
    half = load_image(path, max_pixels=100_000, reduce_large_jpeg=True)
    assert half.decode_scale == 2 and half.size == (321, 241)
    assert half.file_size == (641, 481) == half.stored_size
    full = load_image(path).pixels.astype(float)
    blocks = full[:480, :640].reshape(240, 2, 320, 2, 3).mean(axis=(1, 3))
    assert np.abs(half.pixels[:240, :320] - blocks).mean() < 2.0
    assert load_image(path, max_pixels=20_000, reduce_large_jpeg=True).decode_scale == 4
    with pytest.raises(ImageLoadError, match="even decoded at 1/8"):
        load_image(path, max_pixels=4_000, reduce_large_jpeg=True)
    assert load_image(path, reduce_large_jpeg=True).decode_scale == 1  # under the default limit


def test_a_reduced_decode_keeps_the_exif_orientation_and_the_files_size(tmp_path):
    array = np.zeros((48, 64, 3), np.uint8)
    array[:8, :8] = 255  # bright top-left corner as stored
    path = write_jpeg(tmp_path / "r.jpg", array, orientation=6)
    loaded = load_image(path, max_pixels=1000, reduce_large_jpeg=True)
    assert loaded.decode_scale == 2 and loaded.size == (24, 32)
    assert loaded.file_size == (48, 64) and loaded.stored_size == (64, 48)
    assert loaded.pixels[:3, -3:].mean() > 200 and loaded.pixels[:3, :3].mean() < 50
    x_file = loaded.to_file() @ np.array([0.0, 0.0, 1.0])
    assert x_file[:2].tolist() == [0.5, 0.5]  # decoded pixel 0 is the centre of file pixels 0 and 1


def test_only_a_jpeg_is_decoded_smaller(tmp_path):
    path = tmp_path / "big.png"
    Image.fromarray(_gradient(120, 160)).save(path)
    with pytest.raises(ImageLoadError, match="over the limit"):
        load_image(path, max_pixels=10_000, reduce_large_jpeg=True)


def test_in_memory_images_become_rgb_like_a_file_of_their_mode(tmp_path):
    """Grey arrays repeat their channel, RGBA drops alpha, and a PIL image of any mode gives the
    pixels that its file would."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (12, 17, 3), dtype=np.uint8)
    grey = rgb[..., 0]
    assert np.array_equal(rgb_pixels(rgb), rgb)
    assert np.array_equal(rgb_pixels(grey), np.dstack([grey] * 3))
    assert np.array_equal(rgb_pixels(grey[..., None]), np.dstack([grey] * 3))
    assert np.array_equal(rgb_pixels(np.dstack([rgb, grey])), rgb)
    for mode in ("L", "P", "RGBA", "CMYK"):
        image = Image.fromarray(rgb).convert(mode)
        image.save(tmp_path / f"x_{mode}.{'jpg' if mode == 'CMYK' else 'png'}")
        if mode != "CMYK":  # JPEG is lossy
            assert np.array_equal(rgb_pixels(image), load_image(tmp_path / f"x_{mode}.png").pixels), mode


@pytest.mark.parametrize(
    ("array", "says"),
    [
        (np.zeros((12, 17, 3), np.float32), "convert it to 0-255 uint8"),
        (np.zeros((3, 12, 17), np.uint8), "channels go last"),
        (np.zeros((12, 17, 2), np.uint8), "got uint8 (12, 17, 2)"),
        (np.zeros(5, np.uint8), "got uint8 (5,)"),
        (None, "got object ()"),
    ],
)
def test_arrays_that_are_no_image_say_what_they_are_and_how_to_convert(array, says):
    with pytest.raises(ValueError, match="image must be a path, a PIL image, or a uint8 array") as caught:
        rgb_pixels(array)
    assert says in str(caught.value)
