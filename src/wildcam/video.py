"""Frames of a video file, for calibrating the camera that filmed it (``wildcam calibrate --shared``).

A video's frames share one camera, so they are calibrated jointly
(:meth:`~wildcam.calibrator.Calibrator.calibrate_shared`). :func:`video_frames` decodes
``count`` frames spread evenly over the video with OpenCV's FFmpeg backend (bundled with the
``opencv-python-headless`` wheels), as displayed: FFmpeg applies the stream's rotation, as
viewers do, so K is for the frames as they are shown.

Files are recognised by their first bytes (:func:`wildcam.io.is_video`), whatever their name: ISO-BMFF
(MP4, MOV, M4V, 3GP; not HEIF/AVIF still images), AVI and Matroska/WebM.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .io import DEFAULT_MAX_PIXELS, ImageLoadError, LoadedImage, is_video, readable_file

__all__ = ["DEFAULT_FRAMES", "video_frames"]

#: frames sampled from a video by default: enough to average the field's and the vanishing
#: points' noise, few enough to decode and run quickly
DEFAULT_FRAMES = 16


def video_frames(path: str | Path, count: int = DEFAULT_FRAMES, *,
                 max_pixels: int = DEFAULT_MAX_PIXELS) -> list[LoadedImage]:
    """``count`` frames spread evenly over the video at ``path`` (all of them when it has fewer),
    as ``(H, W, 3)`` uint8 RGB :class:`~wildcam.io.LoadedImage`, each named ``path#frameN``
    (``N`` its index from 0). A stream that does not tell its length gives its first ``count``.

    Raises:
        ValueError: ``count`` under 1.
        wildcam.io.ImageLoadError: missing, not a regular file, empty, not a video, frames of
            more than ``max_pixels``, or no frame decodes. The message starts with the path.
    """
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    path = readable_file(path)
    if not is_video(path):
        raise ImageLoadError(f"{path}: not a video file (MP4, MOV, AVI, MKV or WebM)")
    quiet = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # a file it cannot open is our error to report
    try:
        capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    finally:
        cv2.utils.logging.setLogLevel(quiet)
    try:
        if not capture.isOpened():
            raise ImageLoadError(f"{path}: cannot open the video")
        capture.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1)  # frames as displayed (OpenCV's default, made sure of)
        width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if width * height > max_pixels:
            raise ImageLoadError(f"{path}: {width}x{height} frames are over the limit of {max_pixels / 1e6:.0f} MP")
        length = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        wanted = (np.unique(np.linspace(0, length - 1, min(count, length)).round().astype(int)).tolist()
                  if length > 0 else list(range(count)))
        frames = []
        for index in wanted:
            if length > 0 and index != int(capture.get(cv2.CAP_PROP_POS_FRAMES)):
                capture.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, bgr = capture.read()
            if not ok or bgr is None or bgr.ndim != 3 or bgr.size == 0:
                break  # the stream ends early (a length from the header that overstates it)
            rgb = np.ascontiguousarray(bgr[:, :, ::-1])
            frames.append(LoadedImage(pixels=rgb, path=Path(f"{path}#frame{index}"), stored_size=(width, height)))
    finally:
        capture.release()
    if not frames:
        raise ImageLoadError(f"{path}: no frame of the video decodes")
    return frames
