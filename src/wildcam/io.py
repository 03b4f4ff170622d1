"""Image loading with EXIF orientation applied and clear errors for bad files.

Intrinsics reported by wildcam are for the image *as displayed*: the EXIF orientation tag is
applied (rotating/mirroring the stored pixels) before anything else, as ``cv2.imread`` and
most viewers do. :class:`LoadedImage` records the tag and the stored size so callers can say so.

Every format Pillow reads is read through it. HEIF/HEIC photos (the default format of iPhones
since iOS 11) are decoded by ``pillow-heif`` (libheif), called directly rather than registered
into Pillow, so loading a photo changes no global state; libheif applies the file's own rotation
and mirroring, and the EXIF orientation it replaces is reported as the photo's ``orientation``.
"""

from __future__ import annotations

import io
import os
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageOps, JpegImagePlugin, UnidentifiedImageError

from .camera import resize_transform
from .jpeg import jpeg_quality

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "JPEG_REDUCTIONS",
    "ImageLoadError",
    "LoadedImage",
    "displayed_size",
    "is_heif",
    "is_video",
    "jpeg_round_trip",
    "load_image",
    "readable_file",
    "rgb_pixels",
    "write_bytes_atomic",
]

DEFAULT_MAX_PIXELS = 80_000_000
"""Images with more pixels than this are refused (decompression-bomb guard), or, where the caller
allows it (``load_image(..., reduce_large_jpeg=True)``), a JPEG is decoded smaller."""

#: the reductions (1/2, 1/4, 1/8 of each side) libjpeg's DCT scaling decodes a JPEG at directly:
#: the first whose pixels fit the limit is used for a JPEG over it (a 108 or 200 MP phone photo)
JPEG_REDUCTIONS = (2, 4, 8)

_EXIF_ORIENTATION = 0x0112
#: EXIF orientations that turn the image by a quarter: its displayed width is its stored height
_SIDES_SWAPPED = frozenset({5, 6, 7, 8})
_EXIF_IFD = 0x8769
_EXIF_TAGS = {
    0x920A: "focal_length_mm",
    0xA405: "focal_length_35mm",
    0xA404: "digital_zoom_ratio",
    0xA20E: "focal_plane_x_resolution",
    0xA20F: "focal_plane_y_resolution",
    0xA210: "focal_plane_resolution_unit",
    0xA002: "exif_width",
    0xA003: "exif_height",
}


class ImageLoadError(ValueError):
    """A file could not be read as an image; the message says why and names the file."""


@dataclass(frozen=True)
class LoadedImage:
    """A decoded image.

    Attributes:
        pixels: ``(H, W, 3)`` uint8 RGB, EXIF orientation applied.
        path: where it came from.
        orientation: the EXIF orientation tag (1 = none; 5-8 swap width and height).
        stored_size: ``(width, height)`` of the pixels as stored in the file.
        exif: camera metadata when present: ``make``, ``model``, ``focal_length_mm``,
            ``focal_length_35mm``, ``digital_zoom_ratio``, focal-plane resolution tags.
        jpeg_quality: the file's JPEG quality on the IJG scale (:func:`wildcam.jpeg.jpeg_quality`;
            a strong compression can hide a resize's trace); None when it is not a JPEG.
        decode_scale: 1, or the reduction ``s`` (2, 4 or 8) a JPEG over the pixel limit was
            decoded at (``load_image(..., reduce_large_jpeg=True)``): then ``pixels`` has
            ``ceil(1/s)`` of the file's pixels per side, pixel ``i`` standing for the file's
            pixels ``s i`` to ``s i + s - 1`` (:meth:`to_file`), and ``stored_size`` is the file's.
    """

    pixels: np.ndarray
    path: Path
    orientation: int = 1
    stored_size: tuple[int, int] = (0, 0)
    exif: dict[str, Any] = field(default_factory=dict)
    jpeg_quality: int | None = None
    decode_scale: int = 1

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of ``pixels`` as displayed."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[0])

    @property
    def file_size(self) -> tuple[int, int]:
        """``(width, height)`` of the file's image as displayed: :attr:`size`, unless it was
        decoded smaller (``decode_scale`` > 1)."""
        if self.decode_scale == 1:
            return self.size
        width, height = self.stored_size
        return (height, width) if self.orientation in _SIDES_SWAPPED else (width, height)

    def require_full_size(self, purpose: str) -> None:
        """Refuse a photo decoded smaller than its file for ``purpose`` (e.g. ``"restore"``),
        which needs the file's own pixels.

        Raises:
            ValueError: ``decode_scale`` is not 1.
        """
        if self.decode_scale != 1:
            raise ValueError(f"{self.path}: {purpose} needs the photo at its full size, "
                             f"not decoded at 1/{self.decode_scale}")

    def to_file(self) -> np.ndarray:
        """3x3 map from ``pixels``' coordinates to the file's (the identity unless decoded
        smaller): ``x_file = (x + 0.5) s - 0.5`` with ``s = decode_scale``.

        >>> import numpy as np
        >>> LoadedImage(np.zeros((2, 3, 3), np.uint8), Path("a.jpg"), decode_scale=4).to_file()[0].tolist()
        [4.0, 0.0, 1.5]
        """
        return resize_transform(float(self.decode_scale), float(self.decode_scale))


def _to_rgb8(image: Image.Image) -> np.ndarray:
    if image.mode in ("I;16", "I;16B", "I;16L", "I", "F"):
        values = np.asarray(image, dtype=np.float64)
        top = float(np.nanmax(values)) if values.size else 0.0
        grey = np.clip(values / top * 255.0 if top > 0 else values, 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def rgb_pixels(image: Any) -> np.ndarray:
    """An in-memory image as ``(H, W, 3)`` uint8 RGB, its pixels as given (no EXIF orientation).

    Accepted: a PIL image of any mode (grey, palette, RGBA, CMYK, 16-bit: as a file of that mode
    is read), or a uint8 array ``(H, W)`` / ``(H, W, 1)`` (grey), ``(H, W, 3)`` (RGB) or
    ``(H, W, 4)`` (RGBA; alpha dropped).

    Raises:
        ValueError: any other array; the message says how to convert it.

    >>> rgb_pixels(np.full((2, 3), 7, np.uint8)).shape, rgb_pixels(np.zeros((2, 3, 4), np.uint8)).shape
    ((2, 3, 3), (2, 3, 3))
    """
    if isinstance(image, Image.Image):
        return _to_rgb8(image)
    array = np.asarray(image)
    shape_ok = array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3, 4))
    if array.dtype == np.uint8 and shape_ok:
        if array.ndim == 2:
            array = array[..., None]
        return np.repeat(array, 3, axis=2) if array.shape[2] == 1 else array[..., :3]
    hint = ""
    if array.dtype != np.uint8 and shape_ok:
        hint = ": convert it to 0-255 uint8 first"
    elif array.ndim == 3 and array.shape[0] in (1, 3, 4) and array.shape[2] not in (1, 3, 4):
        hint = ": channels go last, e.g. array.transpose(1, 2, 0)"
    raise ValueError(
        f"image must be a path, a PIL image, or a uint8 array (H, W, 3) RGB, (H, W, 4) RGBA or (H, W) grey, "
        f"got {array.dtype} {array.shape}{hint}"
    )


def _exif_metadata(image: Image.Image) -> dict[str, Any]:
    out: dict[str, Any] = {}
    try:
        exif = image.getexif()
        if not exif:
            return out
        for tag, name in ((0x010F, "make"), (0x0110, "model")):
            if tag in exif:
                out[name] = str(exif[tag]).strip("\x00 ").strip()
        sub = exif.get_ifd(_EXIF_IFD)
        for tag, name in _EXIF_TAGS.items():
            if tag in sub:
                try:
                    out[name] = float(sub[tag])
                except (TypeError, ValueError, ZeroDivisionError):
                    continue
    except Exception:  # noqa: BLE001 - malformed EXIF must never stop the image from loading
        return out
    return out


#: ISO-BMFF brands of HEIF images coded with HEVC, which ``pillow-heif`` decodes
_HEVC_BRANDS = frozenset({b"heic", b"heix", b"heim", b"heis", b"hevc", b"hevx", b"hevm", b"hevs"})
#: generic image brands, used by HEIC and AVIF files alike: their compatible brands decide
_GENERIC_BRANDS = frozenset({b"mif1", b"msf1"})


def is_heif(path: str | Path) -> bool:
    """Whether the file at ``path`` starts like a HEIF/HEIC image coded with HEVC (an ISO-BMFF
    ``ftyp`` box with a HEVC brand as its major brand, or a generic image brand with a HEVC
    brand among its compatible ones), whatever its name. AVIF files are left to Pillow.

    >>> import tempfile, os
    >>> def starts(major, *compatible):
    ...     box = major + bytes(4) + b"".join(compatible)
    ...     with tempfile.NamedTemporaryFile(delete=False) as f:
    ...         f.write((8 + len(box)).to_bytes(4, "big") + b"ftyp" + box)
    ...     try:
    ...         return is_heif(f.name)
    ...     finally:
    ...         os.unlink(f.name)
    >>> starts(b"heic", b"mif1"), starts(b"mif1", b"heic"), starts(b"mif1", b"avif"), starts(b"avif", b"mif1")
    (True, True, False, False)
    """
    with open(path, "rb") as handle:
        head = handle.read(64)
    if len(head) < 12 or head[4:8] != b"ftyp":
        return False
    major = head[8:12]
    if major in _HEVC_BRANDS:
        return True
    box_end = min(int.from_bytes(head[:4], "big"), len(head))
    compatible = {head[k:k + 4] for k in range(16, box_end - 3, 4)}
    return major in _GENERIC_BRANDS and bool(compatible & _HEVC_BRANDS)


#: ISO-BMFF major brands of still images (HEIF, AVIF and their generic brands): not videos
_STILL_BRANDS = _HEVC_BRANDS | _GENERIC_BRANDS | {b"avif", b"avis", b"avci", b"jpeg"}


def is_video(path: str | Path) -> bool:
    """Whether the file at ``path`` starts like a video container: an ISO-BMFF ``ftyp`` box whose
    major brand is not a still image's, ``RIFF....AVI `` or the Matroska/WebM EBML header.

    >>> import tempfile, os
    >>> def starts(head):
    ...     with tempfile.NamedTemporaryFile(delete=False) as f:
    ...         f.write(head + bytes(16))
    ...     try:
    ...         return is_video(f.name)
    ...     finally:
    ...         os.unlink(f.name)
    >>> starts(b"\\0\\0\\0\\x18ftypisom"), starts(b"\\0\\0\\0\\x18ftypheic"), starts(b"\\xff\\xd8\\xff\\xe0")
    (True, False, False)
    >>> starts(b"\\0\\0\\0\\x18ftyphevs")  # a HEIF image sequence: pillow-heif's, not a video
    False
    >>> starts(b"RIFF\\0\\0\\0\\0AVI "), starts(b"RIFF\\0\\0\\0\\0WEBP"), starts(b"\\x1a\\x45\\xdf\\xa3")
    (True, False, True)
    """
    with open(path, "rb") as handle:
        head = handle.read(12)
    if len(head) >= 12 and head[4:8] == b"ftyp":
        return head[8:12] not in _STILL_BRANDS
    if len(head) >= 12 and head[:4] == b"RIFF":
        return head[8:12] == b"AVI "
    return head[:4] == b"\x1a\x45\xdf\xa3"


def _open_heif_file(path: Path) -> Any:
    """The ``pillow_heif.HeifFile`` of ``path``, its pixels not yet decoded.

    Raises:
        ImageLoadError: ``pillow-heif`` is not installed.
    """
    try:
        import pillow_heif
    except ImportError:
        raise ImageLoadError(f"{path}: a HEIF/HEIC photo; reading it needs pillow-heif "
                             "(pip install pillow-heif)") from None
    return pillow_heif.open_heif(path, convert_hdr_to_8bit=True)


def displayed_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of the image at ``path`` as displayed (EXIF orientation, or a HEIF
    file's own rotation, applied), from its header only: no pixels are decoded."""
    path = Path(path)
    if is_heif(path):
        heif = _open_heif_file(path)
        return heif.size  # libheif's size is after the file's rotation
    with Image.open(path) as image:
        width, height = image.size
        if image.getexif().get(_EXIF_ORIENTATION, 1) in _SIDES_SWAPPED:
            width, height = height, width
    return width, height


def _decode_heif(path: Path, max_pixels: int) -> tuple[np.ndarray, int, tuple[int, int], dict[str, Any]]:
    """``(pixels, orientation, stored size, exif)`` of a HEIF file (see :func:`load_image`):
    libheif applies the file's rotation, and ``orientation`` is the EXIF tag it replaced."""
    heif = _open_heif_file(path)
    _check_size(path, *heif.size, max_pixels)
    image = heif.to_pillow()
    orientation = int(image.info.get("original_orientation") or 1)
    width, height = image.size
    stored = (height, width) if orientation in _SIDES_SWAPPED else (width, height)
    return _to_rgb8(image), orientation, stored, _exif_metadata(image)


def readable_file(path: str | Path) -> Path:
    """``path`` as a :class:`~pathlib.Path` when it names a non-empty regular file.

    Raises:
        ImageLoadError: missing, not a regular file (a folder), or empty; the message starts with the path.
    """
    path = Path(path)
    if not path.exists():
        raise ImageLoadError(f"{path}: no such file")
    if not path.is_file():
        raise ImageLoadError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise ImageLoadError(f"{path}: the file is empty")
    return path


def load_image(
    path: str | Path, *, max_pixels: int | None = None, reduce_large_jpeg: bool = False
) -> LoadedImage:
    """Decode ``path`` to RGB uint8 with its EXIF orientation applied.

    ``max_pixels`` (None: :data:`DEFAULT_MAX_PIXELS`) guards against decompression bombs. With
    ``reduce_large_jpeg``, a JPEG over it is decoded at the first of :data:`JPEG_REDUCTIONS`
    that fits (libjpeg's DCT scaling: never the full-size pixels, so a 200 MP photo costs what a
    50 MP one does), and ``decode_scale`` says so. Whoever uses such an image must map what it
    measures back to the file (:meth:`LoadedImage.to_file`): :class:`~wildcam.calibrator.Calibrator`
    does, and reports K for the file's pixels.

    Raises:
        ImageLoadError: missing, a directory, empty, not an image, truncated, or larger than
            ``max_pixels`` (a JPEG with ``reduce_large_jpeg``: even at 1/8). The message starts
            with the path.
    """
    max_pixels = DEFAULT_MAX_PIXELS if max_pixels is None else max_pixels
    path = readable_file(path)
    if is_video(path):
        raise ImageLoadError(f"{path}: a video, not an image: calibrate its frames as one camera with "
                             "`wildcam calibrate --shared` (wildcam.video.video_frames)")
    quality, scale = None, 1
    try:
        if is_heif(path):
            pixels, orientation, (width, height), exif = _decode_heif(path, max_pixels)
        else:
            pixels, orientation, (width, height), exif, quality, scale = _decode_with_pillow(
                path, max_pixels, reduce_large_jpeg)
    except ImageLoadError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise ImageLoadError(f"{path}: the image is too large to decode safely") from None
    except UnidentifiedImageError:
        raise ImageLoadError(f"{path}: not an image file (or an unsupported format)") from None
    except OSError as exc:
        raise ImageLoadError(f"{path}: cannot decode the image ({exc})") from None
    except (ValueError, SyntaxError, MemoryError, RuntimeError) as exc:
        raise ImageLoadError(f"{path}: cannot decode the image ({type(exc).__name__}: {exc})") from None
    if pixels.ndim != 3 or pixels.shape[0] == 0 or pixels.shape[1] == 0:
        raise ImageLoadError(f"{path}: decoded to an empty image")
    return LoadedImage(pixels=pixels, path=path, orientation=orientation, stored_size=(width, height), exif=exif,
                       jpeg_quality=quality, decode_scale=scale)


def _decode_with_pillow(
    path: Path, max_pixels: int, reduce_large_jpeg: bool = False
) -> tuple[np.ndarray, int, tuple[int, int], dict[str, Any], int | None, int]:
    """``(pixels, orientation, stored size, exif, JPEG quality, decode scale)`` of a file Pillow
    reads (see :func:`load_image`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        # Image.open applies Pillow's own pixel limit (89 MP) before any draft can shrink the
        # decode; for a JPEG that may be decoded smaller, the size check below is the guard
        may_reduce = reduce_large_jpeg and _starts_like_jpeg(path)
        opened = JpegImagePlugin.JpegImageFile(path) if may_reduce else Image.open(path)
        with opened as image:
            width, height = image.size
            scale = 1
            if may_reduce and width * height > max_pixels:
                scale = _draft_to_fit(path, image, max_pixels)
            else:
                _check_size(path, width, height, max_pixels)
            image.load()
            orientation = int(image.getexif().get(_EXIF_ORIENTATION, 1) or 1)
            exif = _exif_metadata(image)
            quality = jpeg_quality(image)
            return _to_rgb8(ImageOps.exif_transpose(image)), orientation, (width, height), exif, quality, scale


def _starts_like_jpeg(path: Path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(3) == b"\xff\xd8\xff"


def _draft_to_fit(path: Path, image: Image.Image, max_pixels: int) -> int:
    """Set ``image`` (a JPEG not yet loaded, over ``max_pixels``) to decode at the first of
    :data:`JPEG_REDUCTIONS` whose pixels fit, and return that reduction."""
    width, height = image.size

    def reduced(s: int) -> tuple[int, int]:
        return -(-width // s), -(-height // s)

    fitting = [s for s in JPEG_REDUCTIONS if reduced(s)[0] * reduced(s)[1] <= max_pixels]
    if not fitting:
        raise ImageLoadError(f"{_over_limit(path, width, height, max_pixels)} even decoded at 1/{JPEG_REDUCTIONS[-1]}")
    wanted = fitting[0]
    image.draft(image.mode, (width // wanted, height // wanted))
    scale = next((s for s in JPEG_REDUCTIONS if reduced(s) == image.size), None)
    if scale is None or reduced(scale)[0] * reduced(scale)[1] > max_pixels:
        raise ImageLoadError(f"{_over_limit(path, width, height, max_pixels)}, and this JPEG cannot be decoded smaller")
    return scale


def _check_size(path: Path, width: int, height: int, max_pixels: int) -> None:
    """Refuse, before decoding, an image of zero size or of more than ``max_pixels``."""
    if width <= 0 or height <= 0:
        raise ImageLoadError(f"{path}: the image has zero size ({width}x{height})")
    if width * height > max_pixels:
        raise ImageLoadError(_over_limit(path, width, height, max_pixels))


def _over_limit(path: Path, width: int, height: int, max_pixels: int) -> str:
    """The error message for an image of ``width`` x ``height`` over ``max_pixels``."""
    return f"{path}: {width}x{height} is {width * height / 1e6:.0f} MP, over the limit of {max_pixels / 1e6:.0f} MP"


def jpeg_round_trip(pixels: np.ndarray, quality: int) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB ``pixels`` encoded as JPEG at ``quality`` (1-100, PIL's encoder) and
    decoded: what a photo saved as JPEG looks like (benchmarks of JPEG-saved edits).

    >>> import numpy as np
    >>> jpeg_round_trip(np.full((8, 8, 3), 128, np.uint8), 90).shape
    (8, 8, 3)
    """
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buffer, format="JPEG", quality=quality)
    buffer.seek(0)
    with Image.open(buffer) as decoded:
        return np.asarray(decoded.convert("RGB"))


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename, so
    an existing file is replaced whole or not at all (never left half-written)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
