"""Blank photos (one colour, give or take the noise): found, and answered from what needs no pixels."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import faint_noise
from PIL import Image
from test_calibrator import PerfectNet
from test_cli import TUM, run_cli

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.content import BLANK_MAX_SPREAD, blank_reason, grey_spread
from wildcam.exif import focal_from_exif
from wildcam.io import LoadedImage, load_image
from wildcam.solvers import CalibrationError

DATA = Path(__file__).parent / "data"
#: a camera the auto choice reads as edited (stretched, off centre): what a blank frame must not get
EDITED = Intrinsics.from_fov(60.0, 640, 480).scaled(1.6, 1.1).cropped(150, 20, 640, 480)


def _jpeg_round_trip(pixels: np.ndarray, quality: int = 75) -> np.ndarray:
    ok, data = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


@pytest.mark.parametrize("value", [0, 1, 128, 254, 255])
def test_one_colour_frames_are_blank_even_after_jpeg(value):
    frame = np.full((480, 640, 3), value, np.uint8)
    assert blank_reason(frame) is not None
    assert blank_reason(_jpeg_round_trip(frame)) is not None
    assert grey_spread(frame) == 0.0


def test_photos_and_small_objects_on_a_blank_frame_are_not_blank():
    for name in ("tum_office.jpg", "hololens.jpg"):
        assert grey_spread(load_image(DATA / name).pixels) > 5 * BLANK_MAX_SPREAD
    lamp = np.zeros((480, 640, 3), np.uint8)
    lamp[200:220, 300:320] = 250  # 0.13 % of the frame: a street lamp at night
    assert blank_reason(lamp) is None
    speck = np.zeros((480, 640, 3), np.uint8)
    speck[10, 10] = speck[400, 600] = 255  # a few hot pixels are not content
    assert blank_reason(speck) is not None
    assert blank_reason(faint_noise(480, 640)) is None  # the tests' stand-in photo


def test_grey_spread_rejects_what_is_not_an_image():
    with pytest.raises(ValueError, match="non-empty"):
        grey_spread(np.zeros((0, 5, 3), np.uint8))
    with pytest.raises(ValueError, match="non-empty"):
        grey_spread(np.zeros(7, np.uint8))


def test_a_blank_photo_gets_the_fov_prior_not_the_networks_bias():
    cal = Calibrator(network=PerfectNet(EDITED))
    assert cal.calibrate(faint_noise(480, 640), "auto", method="field").camera_model == "full"  # the net's field
    result = cal.calibrate(np.zeros((480, 640, 3), np.uint8), "auto")
    k = result.intrinsics
    assert result.camera_model == "simple" and (k.cx, k.cy) == (319.5, 239.5)
    assert k.fov_x == pytest.approx(60.0)
    assert "no detail" in result.evidence["field"]["reason"] and not result.evidence["field"]["used"]
    assert not result.evidence["vanishing_points"]["used"] and result.evidence["prior"]["used"]
    assert result.field is None and math.isnan(result.inlier_ratio)
    with pytest.raises(CalibrationError, match="nothing to read the camera from"):
        cal.calibrate(np.zeros((480, 640, 3), np.uint8), "auto", method="field")


def test_a_blank_photo_with_an_exif_focal_gets_that_focal():
    exif = {"focal_length_35mm": 50.0}
    photo = LoadedImage(pixels=np.zeros((480, 640, 3), np.uint8), path=Path("cap.jpg"), exif=exif)
    result = Calibrator(network=PerfectNet(EDITED)).calibrate(photo)
    expected, _ = focal_from_exif(exif, 640, 480)
    # the EXIF focal (sigma 0.08) against the FoV-60 prior 0.51 log units away (sigma 0.35)
    assert abs(math.log(result.intrinsics.fx / expected)) < 0.04 and result.evidence["exif"]["used"]
    assert Calibrator(network=PerfectNet(EDITED)).calibrate(photo, use_exif=False).intrinsics.fov_x == \
        pytest.approx(60.0)


def test_shared_frames_leave_blank_ones_out():
    genuine = Intrinsics.from_fov(50.0, 640, 480)
    cal = Calibrator(network=PerfectNet(genuine))
    frames = [faint_noise(480, 640, seed=s) for s in range(2)]
    alone = cal.calibrate_shared(frames, method="field")
    faded = cal.calibrate_shared([*frames, np.zeros((480, 640, 3), np.uint8)], method="field")
    assert faded.intrinsics.K == pytest.approx(alone.intrinsics.K)
    assert faded.evidence["blank_frames"] == 1 and "blank_frames" not in alone.evidence
    dark = cal.calibrate_shared([np.zeros((480, 640, 3), np.uint8)] * 2)
    assert dark.intrinsics.fov_x == pytest.approx(60.0) and dark.evidence["blank_frames"] == 2


def test_cli_answers_a_blank_photo_and_keeps_going(capsys, tmp_path):
    cap = tmp_path / "cap.png"
    Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(cap)
    code, records, err = run_cli(capsys, "calibrate", cap, TUM, "--json")
    assert code == 0, err
    blank, photo = records
    assert blank["camera"] == "simple" and blank["fov_x"] == pytest.approx(60.0)
    assert "no detail" in blank["evidence"]["field"]["reason"] and photo["image"] == str(TUM)
    json.dumps(blank, allow_nan=False)  # NaN inlier ratio written as null
    code, records, err = run_cli(capsys, "calibrate", cap, TUM, "--method", "field", "--json")
    assert code == 1 and [r["image"] for r in records] == [str(TUM)]
    assert f"{cap}: the image shows no detail" in err and "Traceback" not in err
    code, records, err = run_cli(capsys, "calibrate", cap, "--save-field", tmp_path / "field.png", "--json")
    assert code == 0 and "no field to draw for --save-field (the image shows no detail" in err
    assert not (tmp_path / "field.png").exists() and "field_image" not in records[0]
    code, records, err = run_cli(capsys, "restore", cap, "--json")
    assert code == 1 and not records and "no content to show an edit" in err


def test_a_known_camera_class_moves_the_prior():
    blank = np.zeros((480, 640, 3), np.uint8)
    assert Calibrator(network=PerfectNet(EDITED), prior_fov=95.0).calibrate(blank).intrinsics.fov_x == \
        pytest.approx(95.0)
    wide = Intrinsics.from_fov(100.0, 640, 480)  # a driving camera, its field read exactly
    photo = faint_noise(480, 640)
    default = Calibrator(network=PerfectNet(wide)).calibrate(photo).intrinsics
    told = Calibrator(network=PerfectNet(wide), prior_fov=95.0).calibrate(photo).intrinsics
    assert abs(math.log(told.fx / wide.fx)) < 0.5 * abs(math.log(default.fx / wide.fx))
    with pytest.raises(ValueError, match="1-170 degrees"):
        Calibrator(network=PerfectNet(wide), prior_fov=200.0)


def test_cli_prior_fov(capsys, tmp_path):
    cap = tmp_path / "cap.png"
    Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(cap)
    code, records, err = run_cli(capsys, "calibrate", cap, "--prior-fov", "95", "--json")
    assert code == 0, err
    assert records[0]["fov_x"] == pytest.approx(95.0) and records[0]["evidence"]["prior"]["fov_deg"] == 95.0
    for bad in ("0", "171", "wide"):
        with pytest.raises(SystemExit) as stop:
            run_cli(capsys, "calibrate", cap, "--prior-fov", bad)
        assert stop.value.code == 2 and "--prior-fov" in capsys.readouterr().err
