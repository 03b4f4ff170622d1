"""Calibrating many photos: the network in batches, everything else in worker processes.

:meth:`Calibrator.calibrate_batch` does its work in one process, one photo after another, except
the network. For a folder of photos (a video's frames, a dataset) :func:`calibrate_many` splits
each photo's calibration into its steps and runs them where they go fastest:

1. in a worker process: decode the file, look for an enlargement's trace and undo it
   (:func:`~wildcam.staging.stage_photo`), resize for the network
   (:func:`~wildcam.model.preprocess.resize_for_network`), find the vanishing points;
2. in this process: the network, on batches of up to ``batch_size`` photos (on the
   calibrator's device, e.g. a GPU, where the uint8 pixels are also normalised:
   :meth:`~wildcam.calibrator.Calibrator.predict_resized`);
3. in a worker process: the solvers and the fusion (:func:`~wildcam.staging.finish_photo`).
   A portrait-shaped photo whose field is judged stretched by its aspect alone needs the field
   of the photo turned by 90 degrees (the quarter-turn check of
   :func:`~wildcam.camera_choice.quarter_turned_choice`): step 3 then asks for it, this process
   runs the network on the photo's input turned, and step 3 runs again with it.

The answers are the ones :meth:`Calibrator.calibrate` gives, photo by photo (the same seed for
every photo), and come back in input order. A photo that cannot be read or calibrated gives its
error message instead; the others go on. With ``workers=0`` the steps run in this process (still
with the network batched).

Workers are started with ``spawn`` (a fork of a process that has run torch's thread pools can
hang) and each uses one thread; they get the calibrator's settings
(:class:`~wildcam.field_calibration.CalibrationSettings`), never the network, and exchange only the
resized photo (uint8), the field and the answer with this process. At most
``2 * batch_size + workers`` photos are in flight, so memory stays bounded however long the
input.

>>> for outcome in calibrate_many(paths, Calibrator(device="cuda"), workers=8):  # doctest: +SKIP
...     print(outcome.index, outcome.result.intrinsics if outcome.result else outcome.error)
"""

from __future__ import annotations

import collections
import multiprocessing
from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from .calibration import Calibration
from .calibrator import Calibrator, _as_loaded
from .cues.vanishing import VanishingPointResult, estimate_from_vanishing_points
from .field_calibration import CAMERA_MODELS, METHODS, CalibrationSettings
from .model.preprocess import ImageLayout, resize_for_network
from .solvers import CalibrationError
from .staging import PhotoWork, finish_photo, stage_photo

__all__ = ["PhotoOutcome", "calibrate_many"]


@dataclass(frozen=True)
class PhotoOutcome:
    """One photo's answer from :func:`calibrate_many`.

    Attributes:
        index: its position in the input.
        path: the file it was read from (None for an array or a loaded image without one).
        orientation: the EXIF orientation applied when it was decoded (1: none).
        result: the calibration, or None when it failed.
        error: why it failed (the message names the file), or None.
    """

    index: int
    path: Path | None
    orientation: int
    result: Calibration | None
    error: str | None = None


@dataclass(frozen=True)
class _Options:
    """What every step needs to know, besides the photo (picklable)."""

    settings: CalibrationSettings
    camera: str
    method: str
    use_exif: bool
    seed: int
    undo_resampling: bool
    long_side: int
    trim_borders: bool = True


@dataclass(frozen=True)
class _Staged:
    """A photo after step 1: its work record, the network's input (resized, uint8) and its
    vanishing points (None with ``method="field"``)."""

    work: PhotoWork
    layout: ImageLayout | None
    resized: np.ndarray | None
    vanishing_points: VanishingPointResult | None
    path: Path | None
    orientation: int


@dataclass(frozen=True)
class _Failed:
    path: Path | None
    orientation: int
    error: str


def _start_worker() -> None:
    """Each worker process computes on one thread: the processes are the parallelism."""
    torch.set_num_threads(1)
    cv2.setNumThreads(1)


def _message(path: Path | None, exc: Exception) -> str:
    text = str(exc)
    return text if path is None or text.startswith(str(path)) else f"{path}: {text}"


def _stage(image: Any, options: _Options) -> _Staged | _Failed:
    """Step 1 for one photo (a path, a :class:`LoadedImage` or an RGB uint8 array)."""
    path = Path(image) if isinstance(image, (str, Path)) else getattr(image, "path", None)
    try:
        item = _as_loaded(image)
    except ValueError as exc:  # ImageLoadError included: unreadable file, or not an RGB array
        return _Failed(path, 1, _message(path, exc))
    work, pixels = stage_photo(item, options.camera, method=options.method, undo_resampling=options.undo_resampling,
                               use_exif=options.use_exif, seed=options.seed, trim_borders=options.trim_borders)
    layout, resized = resize_for_network(pixels, options.long_side) if options.method != "vp" else (None, None)
    vp = estimate_from_vanishing_points(pixels, seed=options.seed) if options.method != "field" else None
    return _Staged(work, layout, resized, vp, path, item.orientation)


def _no_vanishing_points() -> VanishingPointResult:
    raise AssertionError("the vanishing points were not staged for this method")


class _TurnedFieldNeeded(Exception):
    """Step 3 needs the field of the photo turned by 90 degrees (the quarter-turn check of
    :func:`~wildcam.field_calibration.calibrate_from_field`), which only this process's network gives."""


@dataclass(frozen=True)
class _NeedsTurnedField:
    """Step 3's answer when it needs the turned photo's field: run it again with that field."""


def _turned_field_needed() -> tuple[np.ndarray, np.ndarray]:
    raise _TurnedFieldNeeded


def _finish(
    staged: _Staged,
    field: np.ndarray | None,
    cell_to_pixel: np.ndarray | None,
    options: _Options,
    turned: tuple[np.ndarray, np.ndarray] | None = None,
) -> Calibration | _Failed | _NeedsTurnedField:
    """Step 3 for one staged photo and its field (and, on a second call, its turned field)."""
    try:
        return finish_photo(
            options.settings, staged.work, field, cell_to_pixel, options.camera, method=options.method,
            use_exif=options.use_exif, seed=options.seed,
            vanishing_points=staged.vanishing_points if staged.vanishing_points is not None else _no_vanishing_points,
            turned_field=_turned_field_needed if turned is None else lambda: turned,
        )
    except _TurnedFieldNeeded:
        return _NeedsTurnedField()
    except CalibrationError as exc:
        return _Failed(staged.path, staged.orientation, _message(staged.path, exc))


class _InProcess(Executor):
    """An executor that runs each call at once, here (``workers=0``)."""

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            future.set_exception(exc)
        return future


def calibrate_many(
    images: Iterable[Any],
    calibrator: Calibrator,
    camera: str = "auto",
    *,
    method: str = "fused",
    use_exif: bool = True,
    seed: int = 0,
    undo_resampling: bool = True,
    trim_borders: bool = True,
    batch_size: int = 16,
    workers: int = 0,
) -> Iterator[PhotoOutcome]:
    """Calibrate many photos (see the module), yielding one :class:`PhotoOutcome` per photo in
    input order.

    Args:
        images: paths, :class:`~wildcam.io.LoadedImage` or ``(H, W, 3)`` uint8 RGB arrays; read
            lazily, so a generator of any length works.
        calibrator: gives the network (on its device) and the settings.
        camera, method, use_exif, seed, undo_resampling, trim_borders: as in
            :meth:`Calibrator.calibrate`.
        batch_size: photos per network batch (photos of one padded input size share a pass).
        workers: worker processes for the steps besides the network; 0 runs them here.

    Raises:
        ValueError: a bad option.
    """
    if camera not in CAMERA_MODELS:
        raise ValueError(f"camera must be one of {CAMERA_MODELS}, got {camera!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if batch_size < 1 or workers < 0:
        raise ValueError(f"batch_size must be >= 1 and workers >= 0, got {batch_size} and {workers}")
    options = _Options(calibrator.settings(), camera, method, use_exif, seed, undo_resampling, calibrator.long_side,
                       trim_borders)
    if workers == 0:
        yield from _run(images, calibrator, options, _InProcess(), batch_size, in_flight=batch_size)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker) as pool:
        yield from _run(images, calibrator, options, pool, batch_size, in_flight=2 * batch_size + workers)


def _run(
    images: Iterable[Any], calibrator: Calibrator, options: _Options, pool: Executor, batch_size: int, in_flight: int
) -> Iterator[PhotoOutcome]:
    """The three steps, pipelined: staging runs ahead while a batch is in the network and the
    previous batches are being finished."""
    source = enumerate(images)
    staging: collections.deque[tuple[int, Future]] = collections.deque()
    # (index, future, path, orientation, retry): retry holds what step 3 needs again when it asks
    # for the turned photo's field: (lean staged photo, field, cell_to_pixel, layout, resized)
    finishing: collections.deque[tuple[int, Future, Path | None, int, tuple | None]] = collections.deque()

    def top_up() -> None:
        while len(staging) + len(finishing) < in_flight:
            try:
                index, image = next(source)
            except StopIteration:
                return
            staging.append((index, pool.submit(_stage, image, options)))

    def outcome(index: int, done: Any, path: Path | None, orientation: int) -> PhotoOutcome:
        if isinstance(done, _Failed):
            return PhotoOutcome(index, done.path, done.orientation, None, done.error)
        return PhotoOutcome(index, path, orientation, done)

    top_up()
    while staging or finishing:
        batch: list[tuple[int, Any]] = []
        while staging and len(batch) < batch_size:
            index, future = staging.popleft()
            batch.append((index, future.result()))
        ready = [(index, staged) for index, staged in batch if isinstance(staged, _Staged)]
        fields: list[tuple[Any, Any]] = [(None, None)] * len(ready)
        if options.method != "vp" and ready:
            fields = calibrator.predict_resized([(s.layout, s.resized) for _, s in ready])  # type: ignore[misc]
        by_index = {index: field for (index, _), field in zip(ready, fields, strict=True)}
        for index, staged in batch:
            if isinstance(staged, _Failed):
                finishing.append((index, _done(staged), staged.path, staged.orientation, None))
                continue
            field, cell_to_pixel = by_index[index]
            lean = _Staged(staged.work, None, None, staged.vanishing_points, staged.path, staged.orientation)
            future = pool.submit(_finish, lean, field, cell_to_pixel, options)
            retry = (lean, field, cell_to_pixel, staged.layout, staged.resized)
            finishing.append((index, future, staged.path, staged.orientation, retry))
        top_up()
        # hand back what is finished, in order; wait only when nothing is left to stage
        while finishing and (finishing[0][1].done() or not staging):
            index, future, path, orientation, retry = finishing[0]
            done = future.result()
            if isinstance(done, _NeedsTurnedField):  # rare: the turned photo's field, then step 3 again
                assert retry is not None
                lean, field, cell_to_pixel, layout, resized = retry
                turned = calibrator.predict_turned([(layout, resized)])[0]
                finishing[0] = (index, pool.submit(_finish, lean, field, cell_to_pixel, options, turned), path,
                                orientation, None)
                continue
            finishing.popleft()
            yield outcome(index, done, path, orientation)
            top_up()


def _done(value: Any) -> Future:
    future: Future = Future()
    future.set_result(value)
    return future
