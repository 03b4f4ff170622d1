"""Video files: frames decoded evenly spread, RGB, named; bad files fail clearly; the CLI calibrates a
video as one camera with --shared."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from test_cli import HOLOLENS, TUM, run_cli

from wildcam.io import ImageLoadError, is_video, load_image
from wildcam.video import video_frames


def write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB ``frames`` (one size) as a Motion-JPEG AVI, which every OpenCV build can write."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    assert writer.isOpened()
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    writer.release()
    return path


def _numbered(count: int, height: int = 96, width: int = 128) -> list[np.ndarray]:
    """Frames whose red level tells their index (20 per frame), blue and green dark."""
    frames = []
    for index in range(count):
        frame = np.zeros((height, width, 3), np.uint8)
        frame[..., 0] = 20 * index + 10
        frames.append(frame)
    return frames


def test_frames_are_spread_evenly_in_rgb_and_named_by_index(tmp_path):
    video = write_video(tmp_path / "clip.avi", _numbered(12))
    assert is_video(video) and not is_video(TUM)
    frames = video_frames(video, 4)
    indices = [int(str(f.path).rsplit("#frame", 1)[1]) for f in frames]
    assert indices == [0, 4, 7, 11] and all(str(f.path).startswith(str(video)) for f in frames)
    for index, frame in zip(indices, frames, strict=True):
        red, green, blue = frame.pixels[..., 0].mean(), frame.pixels[..., 1].mean(), frame.pixels[..., 2].mean()
        assert abs(red - (20 * index + 10)) < 4 and green < 4 and blue < 4  # RGB, not OpenCV's BGR
        assert frame.size == (128, 96) and frame.pixels.dtype == np.uint8
    assert len(video_frames(video, 50)) == 12  # all of a shorter video, once each


def test_bad_videos_fail_with_the_files_name(tmp_path):
    empty = tmp_path / "empty.mp4"
    empty.touch()
    text = tmp_path / "notes.mp4"
    text.write_text("not a video")
    good = write_video(tmp_path / "clip.avi", _numbered(3))
    cut = tmp_path / "cut.avi"
    cut.write_bytes(good.read_bytes()[:40])
    for path, message in ((tmp_path / "missing.avi", "no such file"), (tmp_path, "not a regular file"),
                          (empty, "the file is empty"), (text, "not a video file"), (TUM, "not a video file")):
        with pytest.raises(ImageLoadError, match=message):
            video_frames(path)
    with pytest.raises(ImageLoadError, match=f"^{cut}: "):
        video_frames(cut)
    with pytest.raises(ImageLoadError, match="over the limit"):
        video_frames(good, max_pixels=100)
    with pytest.raises(ValueError, match="at least 1"):
        video_frames(good, 0)
    with pytest.raises(ImageLoadError, match="a video, not an image.*--shared"):
        load_image(good)


def test_cli_calibrates_a_video_as_one_camera(capsys, tmp_path):
    photo = load_image(TUM).pixels
    clip = write_video(tmp_path / "clip.avi", [np.roll(photo, 4 * k, axis=1) for k in range(6)])
    code, records, err = run_cli(capsys, "calibrate", "--shared", clip, "--frames", "3", "--json")
    assert code == 0, err
    (record,) = records
    assert record["frames"] == 3 and record["images"] == [f"{clip}#frame{k}" for k in (0, 2, 5)]
    assert (record["width"], record["height"]) == (640, 480) and record["camera"] in ("simple", "full")
    code, records, err = run_cli(capsys, "calibrate", "--shared", clip, TUM, "--frames", "2", "--json")
    assert code == 0 and records[0]["frames"] == 3
    # without --shared: a video is one line of error, the photos are still calibrated
    code, records, err = run_cli(capsys, "calibrate", clip, HOLOLENS, "--json")
    assert code == 1 and [r["image"] for r in records] == [str(HOLOLENS)]
    assert "a video, not an image" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, "calibrate", clip, "--frames", "3")
    assert code == 2 and "--frames needs --shared" in err


def test_a_folder_gives_its_videos_to_shared_only(capsys, tmp_path):
    photo = load_image(TUM).pixels
    folder = tmp_path / "footage"
    folder.mkdir()
    write_video(folder / "a.avi", [np.roll(photo, 4 * k, axis=1) for k in range(4)])
    code, records, err = run_cli(capsys, "calibrate", "--shared", folder, "--frames", "2", "--json")
    assert code == 0, err
    assert records[0]["images"] == [f"{folder / 'a.avi'}#frame{k}" for k in (0, 3)]
    code, records, err = run_cli(capsys, "calibrate", folder, "--json")  # without --shared: no photo in it
    assert code == 1 and not records and "the folder holds no photo" in err
