"""The command line end to end on real images, and every error path (one line, no traceback)."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from wildcam.cli import main

DATA = Path(__file__).parent / "data"
TUM = DATA / "tum_office.jpg"
HOLOLENS = DATA / "hololens.jpg"


def run_cli(capsys, *argv: str) -> tuple[int, list[dict], str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    records = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return code, records, err


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_calibrate_json_on_a_real_photo(capsys):
    code, records, err = run_cli(capsys, "calibrate", TUM, "--json")
    assert code == 0, err
    (record,) = records
    truth = json.loads((DATA / "manifest.json").read_text())["images"]["tum_office.jpg"]
    assert (record["width"], record["height"]) == (truth["width"], truth["height"])
    for key in ("fx", "fy", "cx", "cy", "camera", "inlier_ratio", "method", "evidence", "k_for"):
        assert key in record
    assert record["K"] == [[record["fx"], 0.0, record["cx"]], [0.0, record["fy"], record["cy"]], [0.0, 0.0, 1.0]]
    assert record["camera"] in ("simple", "full")
    assert 0.4 < record["fx"] / truth["fx"] < 2.5  # a sane focal: FoV between ~25 and ~100 degrees


@pytest.mark.parametrize("method", ["field", "vp"])
def test_calibrate_methods(capsys, method):
    code, records, err = run_cli(capsys, "calibrate", HOLOLENS, "--json", "--method", method, "--camera", "simple")
    if method == "field" and code == 1:
        assert "no consistent" in err  # the field may be rejected; the error must say why
        return
    assert code == 0, err
    assert records[0]["method"] == method and records[0]["fx"] == records[0]["fy"]


def test_text_output_and_save_field(capsys, tmp_path):
    target = tmp_path / "field.png"
    code, _, err = run_cli(capsys, "calibrate", TUM, "--save-field", target, "--method", "fused")
    assert code == 0, err
    with Image.open(target) as im:
        assert im.size == (640, 480)


def test_text_line_gives_the_focal_spread_from_the_json_sigma(capsys):
    code, records, err = run_cli(capsys, "calibrate", TUM, "--json")
    assert code == 0, err
    assert main(["calibrate", str(TUM)]) == 0
    line = capsys.readouterr().out
    spread = round(100 * (np.exp(records[0]["focal_sigma"]) - 1))
    assert f"focal +-{spread} % (90% of held-out errors are smaller)" in line and "inliers" not in line


def test_colmap_cameras_match_the_json_and_skip_failed_photos(capsys, tmp_path):
    from wildcam.data import read_colmap_cameras

    target = tmp_path / "cameras.txt"
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(TUM.read_bytes()[:3000])
    code, records, err = run_cli(capsys, "calibrate", TUM, broken, HOLOLENS, "--camera", "full", "--json",
                                 "--colmap", target)
    assert code == 1 and "broken.jpg" in err and "Traceback" not in err
    cameras = read_colmap_cameras(target)
    assert [r["colmap_camera_id"] for r in records] == [1, 2] and sorted(cameras) == [1, 2]
    for record in records:
        _, intrinsics, dist = cameras[record["colmap_camera_id"]]
        assert dist is None
        got = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, intrinsics.width, intrinsics.height)
        want = tuple(record[key] for key in ("fx", "fy", "cx", "cy", "width", "height"))
        assert np.allclose(got, want, rtol=0, atol=1e-9)
    assert f"# camera 2: {HOLOLENS}" in target.read_text()
    # nothing calibrated: the file already there is kept
    code, _, err = run_cli(capsys, "calibrate", broken, "--colmap", target)
    assert code == 1 and "nothing written" in err and sorted(read_colmap_cameras(target)) == [1, 2]
    # one camera for frames calibrated together
    code, records, err = run_cli(capsys, "calibrate", "--shared", TUM, TUM, "--json", "--colmap", target)
    assert code == 0, err
    (model, intrinsics, _), = read_colmap_cameras(target).values()
    assert model == "SIMPLE_PINHOLE" and np.isclose(intrinsics.fx, records[0]["fx"], rtol=0, atol=1e-9)


def test_a_colmap_file_that_cannot_be_written_fails_before_any_work(capsys, tmp_path):
    for target, message in ((tmp_path, "is a directory"), (tmp_path / "nowhere" / "c.txt", "does not exist")):
        code, records, err = run_cli(capsys, "calibrate", TUM, "--colmap", target, "--json")
        assert code == 2 and records == [] and message in err and "Traceback" not in err, err


def test_a_field_drawing_that_cannot_be_written_fails_before_any_work(capsys, tmp_path):
    for target, message in ((tmp_path / "field.txt", "cannot write images with suffix '.txt'"),
                            (tmp_path / "nowhere" / "field.png", "does not exist")):
        code, records, err = run_cli(capsys, "calibrate", TUM, "--save-field", target, "--json")
        assert code == 2 and records == [] and message in err and "Traceback" not in err, err


def test_bad_files_each_get_one_error_line_and_the_good_one_is_still_done(capsys, tmp_path):
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    text = tmp_path / "notes.jpg"
    text.write_text("not an image")
    truncated = tmp_path / "cut.jpg"
    truncated.write_bytes(TUM.read_bytes()[:5000])
    no_photos = tmp_path / "folder"
    no_photos.mkdir()
    code, records, err = run_cli(
        capsys, "calibrate", tmp_path / "missing.jpg", empty, text, truncated, no_photos, TUM, "--json"
    )
    assert code == 1
    assert len(records) == 1 and records[0]["image"] == str(TUM)
    lines = err.strip().splitlines()
    assert len(lines) == 5 and all(line.startswith("wildcam: error: ") for line in lines)
    assert f"{no_photos}: the folder holds no photo" in err and "Traceback" not in err


def test_images_too_small_to_calibrate_fail_one_by_one(capsys, tmp_path):
    # a 1x1 image once stopped the whole run with a misleading shape error
    tiny, thin = tmp_path / "tiny.png", tmp_path / "thin.png"
    Image.fromarray(np.full((1, 1, 3), 90, np.uint8)).save(tiny)
    Image.fromarray(np.full((200, 9, 3), 90, np.uint8)).save(thin)
    code, records, err = run_cli(capsys, "calibrate", tiny, thin, TUM, "--json")
    assert code == 1 and [r["image"] for r in records] == [str(TUM)]
    assert err.count("calibration needs at least 16 px on each side") == 2 and "Traceback" not in err
    code, records, err = run_cli(capsys, "calibrate", "--shared", tiny, TUM, TUM, "--json")
    assert code == 1 and records[0]["frames"] == 2 and "tiny.png: the image is 1x1 px" in err
    for command in (("restore", tiny), ("pose", tiny, TUM)):
        code, _, err = run_cli(capsys, *command, "--json")
        assert code == 2 and err.strip() == f"wildcam: error: {tiny}: the image is 1x1 px; calibration needs " \
                                            "at least 16 px on each side"


def test_an_extreme_strip_is_calibrated_without_a_traceback(capsys, tmp_path):
    # a 500:1 strip once shrank to a 0-row field ("field must be at least 2x2") and exited 2
    strip = tmp_path / "strip.png"
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (16, 8000, 3), dtype=np.uint8)).save(strip)
    for method in ("fused", "field"):
        code, records, err = run_cli(capsys, "calibrate", strip, "--method", method, "--json")
        assert code == 0 and "Traceback" not in err, err
        assert (records[0]["width"], records[0]["height"]) == (8000, 16)
        assert all(np.isfinite(records[0][k]) and records[0][k] > 0 for k in ("fx", "fy"))
    code, _, err = run_cli(capsys, "restore", strip, "--json")
    assert code == 0 and "Traceback" not in err, err


def test_exif_rotated_photo_reports_the_displayed_size(capsys, tmp_path):
    image = Image.open(TUM)
    exif = image.getexif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    rotated = tmp_path / "rotated.jpg"
    image.save(rotated, exif=exif.tobytes())
    code, records, err = run_cli(capsys, "calibrate", rotated, "--json")
    assert code == 0, err
    assert (records[0]["width"], records[0]["height"]) == (480, 640)
    assert records[0]["exif_orientation"] == 6


def test_huge_image_is_refused(capsys, tmp_path):
    big = tmp_path / "big.png"
    Image.new("L", (10000, 9000)).save(big)  # 90 MP, over the 80 MP limit
    code, _, err = run_cli(capsys, "calibrate", big)
    assert code == 1 and ("over the limit" in err or "too large" in err)


def test_a_108_mp_class_jpeg_is_decoded_smaller_and_gets_k_for_its_own_pixels(capsys, tmp_path):
    """A 94 MP JPEG (over the 80 MP limit, and over Pillow's own 89 MP) is decoded at 1/2 and
    calibrated: K is for its 11200x8400 pixels, about 17.5 times the 640x480 photo's it was
    enlarged from; the field drawing is of the decoded photo."""
    import cv2

    small = np.asarray(Image.open(TUM).convert("RGB"))
    big = tmp_path / "big.jpg"
    cv2.imwrite(str(big), cv2.resize(small[:, :, ::-1], (11200, 8400), interpolation=cv2.INTER_LINEAR),
                [cv2.IMWRITE_JPEG_QUALITY, 85])
    drawing = tmp_path / "field.png"
    code, records, err = run_cli(capsys, "calibrate", big, TUM, "--json", "--save-field", drawing)
    assert code == 0 and "Traceback" not in err, err
    large, original = records
    assert (large["width"], large["height"]) == (11200, 8400)
    assert large["evidence"]["decoded"]["scale"] == 2
    assert large["fx"] / original["fx"] == pytest.approx(17.5, rel=0.1)
    assert large["cx"] == pytest.approx(5599.5, abs=1.0) if large["camera"] == "simple" else 0 < large["cx"] < 11200
    assert Image.open(large["field_image"]).size == (5600, 4200)


def test_shared_camera_frames(capsys, tmp_path):
    frames = []
    for k, shift in enumerate((0, 8)):
        pixels = np.asarray(Image.open(HOLOLENS))
        frame = tmp_path / f"frame{k}.png"
        Image.fromarray(np.roll(pixels, shift, axis=1)).save(frame)
        frames.append(frame)
    code, records, err = run_cli(capsys, "calibrate", "--shared", *frames, "--json")
    if code == 1:
        assert "shared calibration failed" in err
        return
    assert code == 0 and records[0]["frames"] == 2


def test_shared_camera_needs_one_size(capsys):
    code, _, err = run_cli(capsys, "calibrate", "--shared", TUM, HOLOLENS)
    assert code == 1 and "one size" in err


def test_missing_weights_is_a_clear_error(capsys, tmp_path):
    code, _, err = run_cli(capsys, "calibrate", TUM, "--weights", tmp_path / "nope.pt")
    assert code == 2 and "weights file not found" in err


def test_corrupted_weights_are_refused(capsys, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    bad.with_suffix(".json").write_text(json.dumps({"sha256": "0" * 64}))
    code, _, err = run_cli(capsys, "calibrate", TUM, "--weights", bad)
    assert code == 2 and "sha256" in err


def _with_its_card(path: Path) -> Path:
    """Write ``path``'s card with its true sha256, so that only what the file holds is wrong."""
    path.with_suffix(".json").write_text(json.dumps({"sha256": hashlib.sha256(path.read_bytes()).hexdigest()}))
    return path


def test_a_file_beside_a_card_without_a_checksum_is_not_taken_for_weights(capsys, tmp_path):
    photo = tmp_path / "photo.jpg"
    photo.write_bytes(TUM.read_bytes())
    photo.with_suffix(".json").write_text(json.dumps({"fx": 500.0}))
    code, _, err = run_cli(capsys, "calibrate", TUM, "--weights", photo)
    assert code == 2 and "records no sha256" in err and "None" not in err


def test_files_that_hold_no_wildcam_network_are_refused_in_one_line(capsys, tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"garbage")
    tensor = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), tensor)
    listed = tmp_path / "listed.pt"
    torch.save({"config": [1], "state_dict": {}}, listed)
    cases = [(garbage, "not a PyTorch file"), (tensor, "not a wildcam weights file"), (listed, "not a wildcam")]
    for path, says in cases:
        code, _, err = run_cli(capsys, "calibrate", TUM, "--weights", _with_its_card(path))
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("device", ["tpu", "cuda:x", "cpu:0", "gpu"])
def test_an_unknown_device_is_a_usage_error(capsys, device):
    with pytest.raises(SystemExit) as stop:
        main(["calibrate", str(TUM), "--device", device])
    assert stop.value.code == 2 and "expects cpu, cuda or cuda:N" in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
def test_cuda_without_a_gpu_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["pose", str(TUM), str(HOLOLENS), "--device", "cuda"])
    assert stop.value.code == 2 and "sees no CUDA device" in capsys.readouterr().err


@pytest.mark.parametrize("seed", ["-3", "1.5", "x"])
def test_a_seed_must_be_a_non_negative_integer(capsys, seed):
    with pytest.raises(SystemExit) as stop:
        main(["restore", str(TUM), "--seed", seed])
    assert stop.value.code == 2 and "--seed: expects a non-negative integer" in capsys.readouterr().err


def test_train_without_config_file(capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "--config", tmp_path / "none.json")
    assert code == 2 and "no such config" in err


def test_train_override_of_the_wrong_type_is_one_error_line(capsys, tmp_path):
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"out_dir": str(tmp_path)}))
    code, _, err = run_cli(capsys, "train", "--config", config, "--set", "steps=abc")
    assert code == 2 and "config field steps must be int, got 'abc'" in err
    assert not (tmp_path / "lite0").exists()


def test_console_script_end_to_end_in_a_subprocess():
    done = subprocess.run([sys.executable, "-m", "wildcam", "calibrate", str(TUM), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[0])["width"] == 640


def test_exif_focal_is_used_as_evidence_and_checked(capsys, tmp_path):
    image = Image.open(TUM)
    exif = image.getexif()
    exif.get_ifd(0x8769)[0xA405] = 33  # FocalLengthIn35mmFilm: 33 mm -> f = 33 * 800 / 43.27 = 610 px
    tagged = tmp_path / "tagged.jpg"
    image.save(tagged, exif=exif.tobytes())
    code, records, err = run_cli(capsys, "calibrate", tagged, "--exif", "--json", "--camera", "simple")
    assert code == 0, err
    evidence = records[0]["evidence"]["exif"]
    assert evidence["focal"] == pytest.approx(33 * 800 / 43.2666, rel=1e-3)
    assert records[0]["exif_check"]["available"] is True
    assert isinstance(records[0]["exif_check"]["agrees"], bool)
    # EXIF is used by default; --no-exif ignores it
    code, default, err = run_cli(capsys, "calibrate", tagged, "--json", "--camera", "simple")
    assert code == 0, err
    assert default[0]["evidence"]["exif"]["focal"] == pytest.approx(evidence["focal"])
    code, ignored, err = run_cli(capsys, "calibrate", tagged, "--no-exif", "--json", "--camera", "simple")
    assert code == 0, err
    assert "exif" not in ignored[0]["evidence"] and "exif_check" not in ignored[0]
    assert evidence["full_frame"] is False  # no pixel dimensions recorded
    # with the camera's pixel dimensions recorded (the photo's own), the frame is the camera's
    exif.get_ifd(0x8769)[0xA002], exif.get_ifd(0x8769)[0xA003] = 640, 480
    image.save(tagged, exif=exif.tobytes())
    code, framed, err = run_cli(capsys, "calibrate", tagged, "--json", "--camera", "simple")
    assert code == 0, err
    assert framed[0]["evidence"]["exif"]["full_frame"] is True
    assert framed[0]["evidence"]["exif"]["trust"] > evidence["trust"]


def test_calibrate_reports_an_enlargement(capsys, tmp_path):
    image = np.asarray(Image.open(HOLOLENS).convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.6), round(h * 1.45)), Image.BILINEAR))
    Image.fromarray(big[10 : 10 + h, 40 : 40 + w]).save(tmp_path / "enlarged.png")
    code, records, err = run_cli(capsys, "calibrate", tmp_path / "enlarged.png", "--json")
    assert code == 0, err
    (record,) = records
    assert record["evidence"]["resampling"]["detected"] and record["camera"] == "full"
    assert record["fy"] / record["fx"] == pytest.approx(1.45 / 1.6, rel=0.02)
    code, records, err = run_cli(capsys, "calibrate", tmp_path / "enlarged.png", "--json", "--no-resampling")
    assert code == 0 and "resampling" not in records[0]["evidence"]


def test_a_heic_photo_is_calibrated_like_its_jpeg(capsys, tmp_path):
    """The iPhone's format end to end: the TUM photo saved as HEIC, turned by its EXIF orientation
    and carrying a 35 mm focal, reports the displayed size, the orientation and the EXIF focal,
    and gets the focal the same photo gets as JPEG."""
    pillow_heif = pytest.importorskip("pillow_heif")
    image = Image.open(TUM)
    exif = image.getexif()
    exif[0x0112] = 6
    exif.get_ifd(0x8769)[0xA405] = 33  # 33 mm -> f = 33 * 800 / 43.27 = 610 px
    heic, jpeg = tmp_path / "photo.heic", tmp_path / "photo.jpg"
    # from the pixels alone: given the opened JPEG, pillow-heif reads its (edited) EXIF orientation
    # as already applied and writes a file that displays unturned
    pillow_heif.from_pillow(Image.fromarray(np.asarray(image))).save(heic, quality=95, exif=exif.tobytes())
    image.save(jpeg, exif=exif.tobytes(), quality=95)
    code, records, err = run_cli(capsys, "calibrate", heic, jpeg, "--json")
    assert code == 0, err
    from_heic, from_jpeg = records
    assert (from_heic["width"], from_heic["height"], from_heic["exif_orientation"]) == (480, 640, 6)
    assert from_heic["evidence"]["exif"]["focal"] == pytest.approx(33 * 800 / 43.2666, rel=1e-3)
    assert from_heic["fx"] == pytest.approx(from_jpeg["fx"], rel=0.03)


def test_a_folder_stands_for_the_photos_in_it(capsys, tmp_path):
    import shutil

    folder, empty = tmp_path / "photos", tmp_path / "empty"
    folder.mkdir()
    empty.mkdir()
    for source in (TUM, HOLOLENS):
        shutil.copy(source, folder / source.name)
    (folder / "notes.txt").write_text("not a photo")
    (folder / ".hidden.jpg").write_bytes(TUM.read_bytes())
    code, records, err = run_cli(capsys, "calibrate", folder, "--json")
    assert code == 0, err
    assert [Path(r["image"]).name for r in records] == ["hololens.jpg", "tum_office.jpg"]  # sorted by name
    code, records, err = run_cli(capsys, "calibrate", empty, TUM, "--json")
    assert code == 1 and [r["image"] for r in records] == [str(TUM)]
    assert f"{empty}: the folder holds no photo" in err and "Traceback" not in err


def test_restore_says_when_a_strong_jpeg_may_hide_a_resize(capsys, tmp_path):
    """No trace in a quality-75 JPEG is weak evidence of no resize: the verdict says so, a
    quality-95 one and a PNG do not get the caveat, and the JSON carries the quality."""
    pixels = np.asarray(Image.open(TUM).convert("RGB"))
    for name, options in (("q75.jpg", {"quality": 75}), ("q95.jpg", {"quality": 95}), ("a.png", {})):
        Image.fromarray(pixels).save(tmp_path / name, **options)
    code, records, err = run_cli(capsys, "restore", tmp_path / "q75.jpg", "--json")
    assert code == 0, err
    (record,) = records
    assert record["resampling"]["jpeg_quality"] == 75
    assert not record["edited"] and record["resampling"]["may_hide_trace"]
    assert main(["restore", str(tmp_path / "q75.jpg")]) == 0
    assert "a JPEG of quality 75: a resize may have left no trace" in capsys.readouterr().out
    for name, quality in (("q95.jpg", 95), ("a.png", None)):
        code, records, err = run_cli(capsys, "restore", tmp_path / name, "--json")
        assert code == 0, err
        assert records[0]["resampling"].get("jpeg_quality") == quality
        assert "may_hide_trace" not in records[0]["resampling"]
    code, records, err = run_cli(capsys, "calibrate", tmp_path / "q75.jpg", "--json")
    assert code == 0, err
    assert records[0]["evidence"]["resampling"]["jpeg_quality"] == 75
