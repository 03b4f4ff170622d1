"""Calibrated-image sources: readers that turn calibration files into :class:`ImageRecord` lists,
and the :class:`CalibratedImages` torch dataset.

All intrinsics are converted to the OpenCV pixel convention of :mod:`wildcam.camera` (pixel
``(0, 0)`` is the centre of the top-left pixel). Readers:

* :func:`read_manifest` -- the ``manifest.json`` of ``/work/shared/data/calibrated/*``;
* :func:`read_colmap` -- COLMAP text models (``cameras.txt`` + ``images.txt``); COLMAP puts
  pixel centres at ``+0.5``, so ``c_opencv = c_colmap - 0.5``;
* :func:`read_kitti` -- KITTI ``calib.txt`` (odometry, ``P0``..``P3``) or
  ``calib_cam_to_cam.txt`` (raw, ``P_rect_00``..``P_rect_03``) for a folder of images; the
  values are used as they are (as in the shared KITTI manifest);
* :func:`read_table` -- CSV or JSON of per-image ``file, fx, fy, cx, cy[, width, height]``.

Distortion: a record's ``dist`` holds non-zero OpenCV coefficients (``k1, k2, p1, p2[, k3...]``)
when the image is *not* undistorted. The method assumes undistorted images, so readers drop
such images unless ``include_distorted=True``.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from torch.utils.data import Dataset

from ..camera import Intrinsics
from ..io import displayed_size
from ..io import load_image as read_image
from .augment import AugmentConfig, augment_image, resize_long_side

__all__ = [
    "CalibratedImages",
    "ImageRecord",
    "SHARED_SPLITS",
    "load_image",
    "load_shared_sources",
    "read_colmap",
    "read_colmap_cameras",
    "read_dataset",
    "read_kitti",
    "read_manifest",
    "read_table",
]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class ImageRecord:
    """One calibrated image.

    Attributes:
        path: the image file.
        intr: its intrinsics (OpenCV convention) for the image as displayed (EXIF applied).
        source: name of the source (dataset / camera) for hold-out splits.
        dist: non-zero distortion coefficients, or None when the image is undistorted.
        meta: anything else the source gave (camera, scene, pose, ...).
    """

    path: Path
    intr: Intrinsics
    source: str
    dist: tuple[float, ...] | None = None
    meta: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def distorted(self) -> bool:
        return self.dist is not None


def _nonzero_dist(values: Iterable[float] | None) -> tuple[float, ...] | None:
    if values is None:
        return None
    dist = tuple(float(v) for v in values)
    return dist if any(v != 0.0 for v in dist) else None


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text.replace("\x00", "")).strip("_").lower() or "unknown"


# ---------------------------------------------------------------------------------------- readers
def read_manifest(path: str | Path, *, source: str | None = None, include_distorted: bool = False,
                  split_by: str | None = None) -> list[ImageRecord]:
    """Records of a ``manifest.json`` (``images`` -> file -> ``width, height, fx, fy, cx, cy``,
    optional ``dist`` and other keys, kept in ``meta``).

    Args:
        path: the manifest file or its folder; image files are relative to that folder.
        source: source name; default the folder name.
        include_distorted: keep images with a non-zero ``dist`` (flagged in ``record.dist``).
        split_by: a per-image key (e.g. ``"camera"``); the source becomes
            ``"{source}/{slug(value)}"`` (``"unknown"`` where the key is missing).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    folder = path.parent
    source = source or folder.name
    images = json.loads(path.read_text())["images"]
    records = []
    for name, meta in sorted(images.items()):
        dist = _nonzero_dist(meta.get("dist"))
        if dist is not None and not include_distorted:
            continue
        src = source if split_by is None else f"{source}/{_slug(str(meta.get(split_by, 'unknown')))}"
        extra = {k: v for k, v in meta.items() if k not in ("width", "height", "fx", "fy", "cx", "cy", "dist")}
        records.append(ImageRecord(folder / name, Intrinsics.from_dict(meta), src, dist, extra))
    return records


# COLMAP camera models: pinhole ones (possibly with OpenCV-style distortion) and fisheye ones.
_COLMAP_PINHOLE = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"}
_COLMAP_FISHEYE = {"SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "OPENCV_FISHEYE", "FOV", "THIN_PRISM_FISHEYE"}


def _colmap_camera(model: str, width: int, height: int, params: Sequence[float]) -> tuple[Intrinsics, tuple | None]:
    """Intrinsics (OpenCV convention) and distortion (OpenCV order, or the raw params of a
    fisheye model) of one ``cameras.txt`` entry."""
    p = [float(v) for v in params]
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "FOV"):
        fx = fy = p[0]
        cx, cy, rest = p[1], p[2], p[3:]
    elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE", "THIN_PRISM_FISHEYE"):
        fx, fy, cx, cy, rest = p[0], p[1], p[2], p[3], p[4:]
    else:
        raise ValueError(f"unsupported COLMAP camera model {model!r}")
    if model == "SIMPLE_RADIAL":
        rest = [rest[0], 0.0, 0.0, 0.0]
    elif model == "RADIAL":
        rest = [rest[0], rest[1], 0.0, 0.0]
    dist = _nonzero_dist(rest)
    if model in _COLMAP_FISHEYE:  # never a pinhole image, even with zero coefficients
        dist = tuple(rest) if any(rest) else (0.0,)
    return Intrinsics(fx, fy, cx - 0.5, cy - 0.5, width, height), dist


def _text_lines(path: Path) -> list[str]:
    return [line.strip() for line in path.read_text().splitlines()]


def read_colmap_cameras(path: str | Path) -> dict[int, tuple[str, Intrinsics, tuple | None]]:
    """The cameras of a COLMAP ``cameras.txt``: ``{camera_id: (model, intrinsics, distortion)}``,
    intrinsics in the OpenCV convention (``c_opencv = c_colmap - 0.5``), distortion as
    :func:`read_colmap` reports it (None for a pinhole camera). Reads what ``wildcam calibrate
    --colmap`` writes."""
    path = Path(path)
    cameras: dict[int, tuple[str, Intrinsics, tuple | None]] = {}
    for line in _text_lines(path):
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        model, width, height = tok[1], int(tok[2]), int(tok[3])
        if model not in _COLMAP_PINHOLE and model not in _COLMAP_FISHEYE:
            raise ValueError(f"unsupported COLMAP camera model {model!r} in {path}")
        intr, dist = _colmap_camera(model, width, height, tok[4:])
        cameras[int(tok[0])] = (model, intr, dist)
    return cameras


def read_colmap(folder: str | Path, *, images_dir: str | Path | None = None, source: str | None = None,
                include_distorted: bool = False) -> list[ImageRecord]:
    """Records of a COLMAP text model.

    Args:
        folder: holds ``cameras.txt`` and ``images.txt`` (e.g. ``sparse/0``).
        images_dir: where the image ``NAME`` s are; default ``folder/images`` if it exists, else
            ``folder/../../images`` (the ``sparse/0`` layout), else ``folder``.
        source: default the folder name (the parent's for ``sparse/N``).
        include_distorted: keep images of SIMPLE_RADIAL / RADIAL / OPENCV / FULL_OPENCV cameras
            with non-zero coefficients and of fisheye models (``record.dist`` flags them;
            ``meta["model"]`` names the model).

    Principal points are converted: ``c_opencv = c_colmap - 0.5``.
    """
    folder = Path(folder)
    if images_dir is None:
        candidates = [folder / "images", folder.parent.parent / "images", folder]
        images_dir = next(p for p in candidates if p.is_dir())
    images_dir = Path(images_dir)
    if source is None:
        source = folder.parent.parent.name if folder.parent.name == "sparse" else folder.name

    cameras = read_colmap_cameras(folder / "cameras.txt")
    records = []
    lines = _text_lines(folder / "images.txt")
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        i += 1  # the POINTS2D line that follows every image line (possibly empty)
        camera_id, name = int(tok[8]), " ".join(tok[9:])
        model, intr, dist = cameras[camera_id]
        if dist is not None and not include_distorted:
            continue
        meta = {"model": model, "camera_id": camera_id, "qvec": [float(v) for v in tok[1:5]],
                "tvec": [float(v) for v in tok[5:8]]}
        records.append(ImageRecord(images_dir / name, intr, source, dist, meta))
    return sorted(records, key=lambda r: str(r.path))


def _kitti_calib(path: Path) -> dict[str, np.ndarray]:
    values = {}
    for line in _text_lines(path):
        key, sep, rest = line.partition(":")
        if not sep:
            continue
        try:
            values[key.strip()] = np.array([float(v) for v in rest.split()])
        except ValueError:  # e.g. calib_time: 09-Jan-2012 13:57:47
            continue
    return values


def read_kitti(image_dir: str | Path, *, calib: str | Path | None = None, camera: int | None = None,
               source: str | None = None) -> list[ImageRecord]:
    """Records for a folder of KITTI images.

    Args:
        image_dir: e.g. ``sequences/00/image_0`` (odometry) or ``.../image_02/data`` (raw).
        calib: ``calib.txt`` (keys ``P0``..``P3``) or ``calib_cam_to_cam.txt`` (keys
            ``P_rect_00``..``P_rect_03``); default: the first of those found in ``image_dir`` and
            up to three folders above it.
        camera: camera index; default parsed from the folder name (``image_0`` -> 0,
            ``image_02`` -> 2, looking through a trailing ``data``).
        source: default ``"kitti_cam{camera}"``.

    ``K = P[:, :3]`` of the (rectified) projection matrix; the size is read from each image.
    """
    image_dir = Path(image_dir)
    if camera is None:
        name = image_dir.parent.name if image_dir.name == "data" else image_dir.name
        match = re.fullmatch(r"image_?(\d+)", name)
        if match is None:
            raise ValueError(f"cannot tell the camera from {image_dir}; pass camera=")
        camera = int(match.group(1))
    if calib is None:
        folders = [image_dir, *list(image_dir.parents)[:3]]
        found = [d / n for d in folders for n in ("calib.txt", "calib_cam_to_cam.txt") if (d / n).exists()]
        if not found:
            raise FileNotFoundError(f"no calib.txt or calib_cam_to_cam.txt near {image_dir}")
        calib = found[0]
    values = _kitti_calib(Path(calib))
    key = next((k for k in (f"P{camera}", f"P_rect_{camera:02d}") if k in values), None)
    if key is None:
        raise KeyError(f"{calib} has neither P{camera} nor P_rect_{camera:02d}")
    P = values[key].reshape(3, 4)
    source = source or f"kitti_cam{camera}"
    records = []
    for path in sorted(p for p in image_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
        width, height = displayed_size(path)
        intr = Intrinsics.from_K(P[:, :3], width, height)
        records.append(ImageRecord(path, intr, source, None, {"calib": str(calib), "key": key}))
    return records


def read_table(path: str | Path, *, image_root: str | Path | None = None, source: str | None = None,
               convention: str = "opencv") -> list[ImageRecord]:
    """Records of a CSV (header ``file,fx,fy,cx,cy[,width,height]``) or JSON file (a list of such
    objects, or an object mapping file -> ``{fx, fy, cx, cy[, width, height]}``).

    Args:
        image_root: folder the ``file`` entries are relative to; default the table's folder.
        source: default the table's file stem.
        convention: ``"opencv"`` (pixel centres at integers) or ``"colmap"`` (at ``+0.5``: the
            principal point is shifted by ``-0.5``).

    Missing ``width``/``height`` are read from the image header (EXIF orientation applied).
    """
    path = Path(path)
    if convention not in ("opencv", "colmap"):
        raise ValueError(f"convention must be 'opencv' or 'colmap', got {convention!r}")
    root = Path(image_root) if image_root is not None else path.parent
    source = source or path.stem
    if path.suffix.lower() == ".json":
        data = json.loads(path.read_text())
        if isinstance(data, dict):
            data = data.get("images", data)
            rows = [{"file": k, **v} for k, v in data.items()] if isinstance(data, dict) else data
        else:
            rows = data
    else:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    shift = 0.5 if convention == "colmap" else 0.0
    records = []
    for row in rows:
        row = {str(k).strip(): v for k, v in row.items()}
        file = root / str(row["file"]).strip()
        if row.get("width") not in (None, "") and row.get("height") not in (None, ""):
            width, height = int(float(row["width"])), int(float(row["height"]))
        else:
            width, height = displayed_size(file)
        fx, fy, cx, cy = (float(row[k]) for k in ("fx", "fy", "cx", "cy"))
        intr = Intrinsics(fx, fy, cx - shift, cy - shift, width, height)
        records.append(ImageRecord(file, intr, source))
    return records


@dataclass(frozen=True)
class _DatasetReader:
    """One format of :func:`read_dataset`: its reader, the options a spec may give it besides its
    path, and whether it takes ``include_distorted``."""

    read: Any
    options: tuple[str, ...]
    keeps_distorted: bool


#: the formats :func:`read_dataset` reads
DATASET_FORMATS = {
    "manifest": _DatasetReader(read_manifest, ("source", "split_by"), True),
    "colmap": _DatasetReader(read_colmap, ("images_dir", "source"), True),
    "kitti": _DatasetReader(read_kitti, ("calib", "camera", "source"), False),
    "table": _DatasetReader(read_table, ("image_root", "source", "convention"), False),
}


def read_dataset(spec: dict[str, Any], *, include_distorted: bool = False) -> list[ImageRecord]:
    """Records of one calibrated collection described by ``spec``: ``{"format": F, "path": P,
    ...}`` with ``F`` one of :data:`DATASET_FORMATS` and the reader's options
    (:func:`read_manifest`, :func:`read_colmap`, :func:`read_kitti`, :func:`read_table`), e.g.
    ``{"format": "colmap", "path": "scene/sparse/0"}`` or ``{"format": "table", "path": "k.csv"}``.
    ``include_distorted`` goes to the readers that can keep distorted images.

    Raises:
        ValueError: an unknown format or option, a missing path, a reader that fails, or no
            usable image (the message names the spec's path).
    """
    if not isinstance(spec, dict) or "format" not in spec or "path" not in spec:
        raise ValueError(f"a dataset is an object with 'format' and 'path', got {spec!r}")
    kind, path = spec["format"], Path(str(spec["path"]))
    if kind not in DATASET_FORMATS:
        raise ValueError(f"dataset {path}: format must be one of {sorted(DATASET_FORMATS)}, got {kind!r}")
    reader = DATASET_FORMATS[kind]
    options = {k: v for k, v in spec.items() if k not in ("format", "path")}
    unknown = sorted(set(options) - set(reader.options))
    if unknown:
        raise ValueError(f"dataset {path}: {kind} takes {list(reader.options)}, not {unknown}")
    if not path.exists():
        raise ValueError(f"dataset {path}: no such file or folder")
    if reader.keeps_distorted:
        options["include_distorted"] = include_distorted
    try:
        records = reader.read(path, **options)
    except (OSError, KeyError, ValueError, IndexError, StopIteration) as exc:
        raise ValueError(f"dataset {path}: cannot read it as {kind} ({type(exc).__name__}: {exc})") from None
    if not records:
        raise ValueError(f"dataset {path}: no usable images in it" + ("" if include_distorted else
                         " (distorted ones are left out unless undistorted)"))
    return records


#: Shared folders whose images come from several cameras, and the manifest key naming the camera.
SHARED_SPLITS = {"slambook_mixed": "dataset", "exif_consumer": "camera"}


def load_shared_sources(root: str | Path, *, include_distorted: bool = False,
                        splits: dict[str, str] | None = None) -> dict[str, list[ImageRecord]]:
    """Records of every ``root/*/manifest.json``, one source per folder.

    Folders in ``splits`` (default :data:`SHARED_SPLITS`: ``slambook_mixed`` by ``dataset``,
    ``exif_consumer`` by ``camera``) are split per camera into ``"folder/camera_slug"`` sources,
    so a trainer can hold out whole cameras. Sources left empty (all distorted) are omitted.
    """
    splits = SHARED_SPLITS if splits is None else splits
    sources: dict[str, list[ImageRecord]] = {}
    for manifest in sorted(Path(root).glob("*/manifest.json")):
        folder = manifest.parent.name
        for record in read_manifest(manifest, include_distorted=include_distorted, split_by=splits.get(folder)):
            sources.setdefault(record.source, []).append(record)
    return sources


# ---------------------------------------------------------------------------------------- dataset
def load_image(path: str | Path, *, exif_transpose: bool = True) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of an image file, EXIF orientation applied by default (so the
    array is the image as displayed; grey images get three equal channels). Uses the one image
    loader of :mod:`wildcam.io` (errors are :class:`wildcam.io.ImageLoadError`)."""
    if exif_transpose:
        return read_image(path).pixels
    with Image.open(path) as im:
        return np.array(im.convert("RGB"))


class CalibratedImages(Dataset):
    """Calibrated images resized (aspect kept) to ``long_side``, then augmented with
    :func:`~wildcam.data.augment.augment_image` when ``augmentation`` is given (its ``long_side`` is
    replaced by this one).

    Item ``i`` is ``(image (H, W, 3) uint8, Intrinsics, source)`` for record ``i % n``; the
    augmentation draws from ``np.random.default_rng([seed, i])``, so items are deterministic and
    ``num_samples = epochs * n`` gives fresh augmentations each epoch.

    EXIF orientation: images are loaded as displayed (``ImageOps.exif_transpose``) and the
    record's K is assumed to be for the displayed image. If the loaded size differs from the
    record's (e.g. K was given for the stored pixels of a rotated photo) a ValueError is raised
    rather than guessing; a 180-degree orientation cannot be detected this way.

    With ``cache_images`` each record's resized image (the first step of the augmentation, so
    nothing is lost) is kept in memory after its first load: about ``long_side**2 * 2.25`` bytes
    per 4:3 image (~0.23 MB at 320), per DataLoader worker.
    """

    def __init__(self, records: Sequence[ImageRecord], *, long_side: int = 320,
                 augmentation: AugmentConfig | None = None, seed: int = 0, num_samples: int | None = None,
                 exif_transpose: bool = True, cache_images: bool = True) -> None:
        if not records:
            raise ValueError("need at least one record")
        self.records = list(records)
        self.long_side = int(long_side)
        self.augmentation = None if augmentation is None else replace(augmentation, long_side=self.long_side)
        self.seed = int(seed)
        self.num_samples = len(self.records) if num_samples is None else int(num_samples)
        self.exif_transpose = exif_transpose
        self.cache_images = cache_images
        self._cache: dict[int, tuple[np.ndarray, Intrinsics]] = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_cache"] = {}  # do not ship decoded images to worker processes
        return state

    def __len__(self) -> int:
        return self.num_samples

    def load(self, index: int) -> tuple[np.ndarray, Intrinsics]:
        """Record ``index``'s full-size image and intrinsics, checked against each other."""
        record = self.records[index]
        image = load_image(record.path, exif_transpose=self.exif_transpose)
        if image.shape[:2] != (record.intr.height, record.intr.width):
            raise ValueError(f"{record.path}: loaded {image.shape[1]}x{image.shape[0]} (EXIF orientation "
                             f"applied={self.exif_transpose}) but K is for {record.intr.width}x{record.intr.height}")
        return image, record.intr

    def __getitem__(self, index: int) -> tuple[np.ndarray, Intrinsics, str]:
        if not 0 <= index < self.num_samples:
            raise IndexError(index)
        k = index % len(self.records)
        base = self._cache.get(k)
        if base is None:
            base = resize_long_side(*self.load(k), self.long_side)[:2]
            if self.cache_images:
                self._cache[k] = base
        image, intr = base
        if self.augmentation is not None:
            rng = np.random.default_rng([self.seed, index])
            image, intr, _ = augment_image(image, intr, rng, self.augmentation)  # its resize is a no-op
        else:
            image = image.copy()
        return image, intr, self.records[k].source
