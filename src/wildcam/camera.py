"""Pinhole camera intrinsics and the image edits that change them.

Pixel convention (OpenCV): pixel ``(0, 0)`` is the *centre* of the top-left pixel, so the
image spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``. Under this convention

* resizing by ``s`` maps a coordinate ``c -> (c + 0.5) * s - 0.5`` and ``f -> f * s``;
* cropping at ``(x0, y0)`` maps ``c -> c - x0``;
* padding ``left``/``top`` pixels maps ``c -> c + left``.

Every edit is an affine map of pixel coordinates, written as a 3x3 matrix ``delta_K`` with
``x' = delta_K @ x`` and ``K' = delta_K @ K`` (the paper's Eq. 8). This module imports nothing
of wildcam's: it is the ground floor the rest stands on.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RESIZE_CONVENTIONS",
    "Intrinsics",
    "ResizeConvention",
    "colmap_cameras_text",
    "resize_transform",
    "crop_transform",
    "pad_transform",
]


def resize_transform(sx: float, sy: float) -> np.ndarray:
    """3x3 pixel map of a resize by ``(sx, sy)``: ``x' = (x + 0.5) * sx - 0.5``."""
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def crop_transform(x0: float, y0: float) -> np.ndarray:
    """3x3 pixel map of a crop whose top-left kept pixel is ``(x0, y0)``: ``x' = x - x0``."""
    return np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])


def pad_transform(left: float, top: float) -> np.ndarray:
    """3x3 pixel map of padding ``left`` columns and ``top`` rows: ``x' = x + left``."""
    return crop_transform(-left, -top)


@dataclass(frozen=True)
class ResizeConvention:
    """Where a resize of one axis from ``side0`` to ``n`` pixels samples the original for the
    resized frame's column ``t``: at ``u = (t + alpha) a + beta`` (the original's pixels, in the
    convention above) with the step ``a = (side0 - original_less) / (n - resized_less)``. Resizing
    tools differ here by fractions of a pixel; :func:`resize_transform` is ``half_pixel``'s.

    >>> half = RESIZE_CONVENTIONS["half_pixel"]
    >>> float(half.position(0, 640, 960)), half.transform(640, 960, 0).tolist()
    (-0.16666666666666669, [1.5, 0.0, 0.25])
    """

    name: str
    alpha: float
    beta: float
    original_less: int
    resized_less: int

    def step(self, original_side: int, resized_side: int) -> float:
        """``a``: original pixels per resized pixel."""
        return (original_side - self.original_less) / (resized_side - self.resized_less)

    def resized_side(self, original_side: int, factor: float) -> int:
        """The resized side ``n`` whose step is nearest ``1 / factor``."""
        return round((original_side - self.original_less) * factor + self.resized_less)

    def position(self, columns: Any, original_side: int, resized_side: int) -> np.ndarray:
        """``u`` of the resized frame's ``columns`` (any real numbers), original pixels."""
        step = self.step(original_side, resized_side)
        return (np.asarray(columns, dtype=np.float64) + self.alpha) * step + self.beta

    def transform(self, original_side: int, resized_side: int, offset: float = 0.0) -> np.ndarray:
        """``(scale, 0, shift)``: the 1-D pixel map ``x' = scale x + shift`` from the original to
        the resized frame cropped at ``offset`` (its first kept column), the inverse of
        :meth:`position`; one row of a 3x3 ``delta_K``."""
        step = self.step(original_side, resized_side)
        return np.array([1.0 / step, 0.0, -self.beta / step - self.alpha - offset])


#: resize conventions, by name:
#:
#: * ``half_pixel``: pixel centres at half-integers in both frames, ``a = side0 / n`` (OpenCV,
#:   Pillow, scikit-image, TensorFlow 2, PyTorch ``interpolate(align_corners=False)``);
#: * ``align_corners``: the first and last pixel centres of both frames meet,
#:   ``a = (side0 - 1) / (n - 1)`` (PyTorch ``interpolate(align_corners=True)``, TensorFlow 1's
#:   ``align_corners``);
#: * ``paper_code``: the edit of the paper's released code (``grid_sample`` with
#:   ``align_corners=True`` at half-pixel sampling points), ``u = (t + 0.5) (side0 - 1) / n``.
RESIZE_CONVENTIONS: dict[str, ResizeConvention] = {
    "half_pixel": ResizeConvention("half_pixel", 0.5, -0.5, 0, 0),
    "align_corners": ResizeConvention("align_corners", 0.0, 0.0, 1, 1),
    "paper_code": ResizeConvention("paper_code", 0.5, 0.0, 1, 0),
}


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels.

    Attributes:
        fx, fy: focal lengths in pixels (> 0).
        cx, cy: principal point in pixels, OpenCV convention (see module docstring).
        width, height: image size in pixels (> 0).

    >>> cam = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    >>> cam.scaled(0.5).fx, cam.scaled(0.5).cx
    (250.0, 159.5)
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"intrinsics must be finite, got fx,fy,cx,cy = {values}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if int(self.width) != self.width or int(self.height) != self.height:
            raise ValueError(f"image size must be integral, got {self.width}x{self.height}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_K(cls, K: Any, width: int, height: int) -> Intrinsics:
        """Build from a 3x3 matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (skew must be 0)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be 3x3, got shape {K.shape}")
        K = K / K[2, 2]
        if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]) or np.any(np.abs(K[2, :2]) > 1e-12) or abs(K[1, 0]) > 1e-12:
            raise ValueError(f"K must be upper-triangular without skew, got\n{K}")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)

    @classmethod
    def from_fov(cls, fov_deg: float, width: int, height: int, axis: str = "long") -> Intrinsics:
        """Square-pixel camera with a centred principal point and the given field of view.

        Args:
            fov_deg: full field of view in degrees across ``axis``.
            axis: ``"x"``, ``"y"`` or ``"long"`` (the longer image side).
        """
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        if axis == "long":
            axis = "x" if width >= height else "y"
        if axis not in ("x", "y"):
            raise ValueError(f"axis must be 'x', 'y' or 'long', got {axis!r}")
        side = width if axis == "x" else height
        f = 0.5 * side / math.tan(math.radians(fov_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Intrinsics:
        """Inverse of :meth:`to_dict`; extra keys are ignored."""
        try:
            return cls(*(data[k] for k in ("fx", "fy", "cx", "cy", "width", "height")))
        except KeyError as exc:
            raise ValueError(f"intrinsics dict lacks key {exc.args[0]!r}") from None

    @classmethod
    def from_json(cls, text: str) -> Intrinsics:
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------------ views
    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 calibration matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> np.ndarray:
        """(3, 3) float64 inverse of :attr:`K`."""
        return np.array(
            [[1.0 / self.fx, 0.0, -self.cx / self.fx], [0.0, 1.0 / self.fy, -self.cy / self.fy], [0.0, 0.0, 1.0]]
        )

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.width, self.height

    @property
    def fov_x(self) -> float:
        """Generalised horizontal field of view in degrees (paper appendix).

        The image edges are taken at ``-0.5`` and ``w - 0.5`` (outer pixel boundaries), so a
        centred camera gives ``2 * atan(w / (2 fx))``.
        """
        return _fov(self.width, self.cx, self.fx)

    @property
    def fov_y(self) -> float:
        """Generalised vertical field of view in degrees; see :attr:`fov_x`."""
        return _fov(self.height, self.cy, self.fy)

    def is_simple(self, rtol: float = 1e-6) -> bool:
        """True when ``fx == fy`` and the principal point is at the image centre."""
        scale = max(self.width, self.height)
        return (
            abs(self.fx - self.fy) <= rtol * self.fx
            and abs(self.cx - (self.width - 1) / 2.0) <= rtol * scale
            and abs(self.cy - (self.height - 1) / 2.0) <= rtol * scale
        )

    # ------------------------------------------------------------------ edits
    def transformed(self, delta_K: Any, width: int, height: int) -> Intrinsics:
        """Intrinsics after an affine pixel map ``delta_K`` (3x3): ``K' = delta_K @ K``."""
        return Intrinsics.from_K(np.asarray(delta_K, dtype=np.float64) @ self.K, width, height)

    def scaled(self, sx: float, sy: float | None = None) -> Intrinsics:
        """Resize by factors ``(sx, sy)``; the new size is ``round(w * sx) x round(h * sy)``.

        K uses exactly ``sx``/``sy``. When an image was resized to a given integer size, use
        :meth:`resized`, which derives the exact per-axis factors from the sizes.
        """
        sy = sx if sy is None else sy
        if sx <= 0 or sy <= 0:
            raise ValueError(f"scale factors must be positive, got {sx}, {sy}")
        w, h = max(1, round(self.width * sx)), max(1, round(self.height * sy))
        return self.transformed(resize_transform(sx, sy), w, h)

    def resized(self, width: int, height: int) -> Intrinsics:
        """Intrinsics of this image resized to exactly ``width`` x ``height`` pixels."""
        return self.transformed(resize_transform(width / self.width, height / self.height), width, height)

    def cropped(self, x0: float, y0: float, width: int, height: int) -> Intrinsics:
        """Keep the ``width`` x ``height`` window whose top-left pixel is ``(x0, y0)``.

        The window may extend past the image (that part is then padding).
        """
        return self.transformed(crop_transform(x0, y0), width, height)

    def padded(self, left: int = 0, top: int = 0, right: int = 0, bottom: int = 0) -> Intrinsics:
        """Add ``left``/``top``/``right``/``bottom`` pixels of border."""
        w, h = self.width + left + right, self.height + top + bottom
        return self.transformed(pad_transform(left, top), w, h)

    def flipped_horizontally(self) -> Intrinsics:
        """Intrinsics of the mirrored image (``x' = w - 1 - x``): ``cx' = w - 1 - cx``."""
        return Intrinsics(self.fx, self.fy, self.width - 1 - self.cx, self.cy, self.width, self.height)

    def transposed(self) -> Intrinsics:
        """Intrinsics of the transposed image (x and y swapped), used for 90-degree rotations."""
        return Intrinsics(self.fy, self.fx, self.cy, self.cx, self.height, self.width)

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict[str, Any]:
        """``{"fx", "fy", "cx", "cy", "width", "height"}`` with plain Python numbers."""
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def to_colmap(self, camera_id: int = 1, model: str = "PINHOLE") -> str:
        """One line of a COLMAP ``cameras.txt``.

        COLMAP puts pixel centres at ``+0.5`` (the top-left pixel's corner is ``(0, 0)``), so
        its principal point is ours plus 0.5. ``SIMPLE_PINHOLE`` writes the mean focal.
        """
        cx, cy = self.cx + 0.5, self.cy + 0.5
        if model == "PINHOLE":
            params = (self.fx, self.fy, cx, cy)
        elif model == "SIMPLE_PINHOLE":
            params = (0.5 * (self.fx + self.fy), cx, cy)
        else:
            raise ValueError(f"model must be 'PINHOLE' or 'SIMPLE_PINHOLE', got {model!r}")
        return " ".join([str(camera_id), model, str(self.width), str(self.height), *(repr(p) for p in params)])

    def to_opencv_yaml(self, path: str | Path) -> Path:
        """Write an OpenCV ``FileStorage`` YAML with ``image_width``, ``image_height``,
        ``camera_matrix`` and zero ``distortion_coefficients``; returns the path."""
        path = Path(path)
        K = self.K
        data = ", ".join(repr(float(v)) for v in K.ravel())
        text = (
            "%YAML:1.0\n---\n"
            f"image_width: {self.width}\n"
            f"image_height: {self.height}\n"
            "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            f"   data: [ {data} ]\n"
            "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
            "   data: [ 0., 0., 0., 0., 0. ]\n"
        )
        path.write_text(text)
        return path


def colmap_cameras_text(cameras: list[tuple[Intrinsics, str]]) -> str:
    """The text of a COLMAP ``cameras.txt`` holding ``cameras``, ``(intrinsics, label)`` each.

    Camera ``i`` (from 1, in the list's order) is preceded by a comment ``# camera i: label``
    (e.g. the photo's file name: COLMAP's ``images.txt`` refers to cameras by id). A camera with
    ``fx == fy`` is written as ``SIMPLE_PINHOLE``, any other as ``PINHOLE``; principal points in
    COLMAP's convention (:meth:`Intrinsics.to_colmap`: ours plus 0.5).

    >>> cam = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    >>> print(colmap_cameras_text([(cam, "a.jpg")]).splitlines()[-1])
    1 SIMPLE_PINHOLE 640 480 500.0 320.0 240.0
    """
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cameras)}",
        "# written by wildcam (principal points in COLMAP's convention: pixel centres at +0.5)",
    ]
    for camera_id, (intrinsics, label) in enumerate(cameras, start=1):
        model = "SIMPLE_PINHOLE" if intrinsics.fx == intrinsics.fy else "PINHOLE"
        lines += [f"# camera {camera_id}: {' '.join(label.split())}", intrinsics.to_colmap(camera_id, model)]
    return "\n".join(lines) + "\n"


def _fov(size: int, c: float, f: float) -> float:
    return math.degrees(math.atan((size - 0.5 - c) / f) - math.atan((-0.5 - c) / f))
