"""Two-view pose: synthetic geometry, error conventions, the AUC, SIFT matching and ``wildcam pose``."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA
from PIL import Image

from wildcam.apps.two_view import (
    MIN_MATCHES,
    POSE_METHODS,
    PoseError,
    detect_features,
    match_features,
    pose_auc,
    pose_error,
    relative_pose,
    rotation_angle_deg,
    shared_intrinsics,
)
from wildcam.camera import Intrinsics, resize_transform
from wildcam.cli import main
from wildcam.model.weights import DEFAULT_WEIGHTS

STRECHA = SHARED_DATA / "calibrated" / "strecha_mvs"
STRECHA_PAIR = (
    "Benchmarking_Camera_Calibration_2008__fountain-P11__images__0003.jpg",
    "Benchmarking_Camera_Calibration_2008__fountain-P11__images__0004.jpg",
)


def rotation(axis_angle) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis_angle, dtype=np.float64))[0]


def project(K: Intrinsics, X: np.ndarray) -> np.ndarray:
    x = X @ K.K.T
    return x[:, :2] / x[:, 2:]


def synthetic_pair(rng, n=300, noise_px=0.3, outliers=0.0):
    """Two different cameras looking at a box of points; returns pixels, K1, K2, R, t (x2 = R x1 + t)."""
    K1 = Intrinsics(800.0, 800.0, 319.5, 239.5, 640, 480)
    K2 = Intrinsics(1700.0, 1650.0, 540.0, 350.0, 1024, 768)
    R = rotation([0.04, -0.15, 0.02])
    t = -R @ np.array([0.8, 0.05, 0.1])
    X = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(5, 12, n)]
    p1 = project(K1, X) + rng.normal(0, noise_px, (n, 2))
    p2 = project(K2, X @ R.T + t) + rng.normal(0, noise_px, (n, 2))
    bad = rng.random(n) < outliers
    p2[bad] = rng.uniform((0, 0), K2.size, (int(bad.sum()), 2))
    return p1, p2, K1, K2, R, t, bad


def textured_image(rng, width=480, height=360) -> np.ndarray:
    """(H, W, 3) uint8 smooth random texture with blobs: plenty of SIFT keypoints."""
    noise = rng.random((height // 8, width // 8)).astype(np.float32)
    base = cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), 2.0)
    grey = np.clip((0.6 * base + 0.8 * fine) * 200, 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


# ------------------------------------------------------------------------- relative_pose
def test_relative_pose_recovers_synthetic_pose_with_different_cameras(rng):
    p1, p2, K1, K2, R, t, _ = synthetic_pair(rng)
    pose = relative_pose(p1, p2, K1, K2)
    err_R, err_t = pose_error(pose.R, pose.t, R, t)
    assert err_R < 0.2 and err_t < 1.0
    assert np.dot(pose.t, t / np.linalg.norm(t)) > 0.99  # the sign of t comes from cheirality
    assert pose.t.shape == (3,) and np.isclose(np.linalg.norm(pose.t), 1.0)
    assert pose.R.shape == (3, 3) and np.allclose(pose.R @ pose.R.T, np.eye(3), atol=1e-9)
    assert pose.n_matches == len(p1) and pose.n_inliers == int(pose.inliers.sum()) > 0.8 * len(p1)
    assert pose.K1 == K1 and pose.K2 == K2


def test_relative_pose_rejects_outliers(rng):
    p1, p2, K1, K2, R, t, bad = synthetic_pair(rng, n=400, outliers=0.3)
    pose = relative_pose(p1, p2, K1, K2)
    err_R, err_t = pose_error(pose.R, pose.t, R, t)
    assert err_R < 0.3 and err_t < 1.5
    assert pose.inliers[bad].mean() < 0.05 and pose.inliers[~bad].mean() > 0.8


def test_relative_pose_with_swapped_intrinsics_is_wrong(rng):
    """The pose needs each image's own K: swapping K1 and K2 must visibly hurt."""
    p1, p2, K1, K2, R, t, _ = synthetic_pair(rng)
    pose = relative_pose(p1, p2, K2, K1)
    assert max(pose_error(pose.R, pose.t, R, t)) > 5.0


@pytest.mark.parametrize("method", POSE_METHODS)
def test_relative_pose_is_deterministic_and_seeded(rng, method):
    p1, p2, K1, K2, R, t, _ = synthetic_pair(rng, outliers=0.2)
    a, b = (relative_pose(p1, p2, K1, K2, seed=3, method=method) for _ in range(2))
    assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t) and np.array_equal(a.inliers, b.inliers)
    for seed in (0, 1, 2):  # other seeds: other samples, the same answer within the noise
        pose = relative_pose(p1, p2, K1, K2, seed=seed, method=method)
        assert max(pose_error(pose.R, pose.t, R, t)) < (1.0 if method == "usac" else 3.0)


def test_default_estimator_refines_on_the_inliers():
    """The default (USAC with a least-squares polish) beats the unrefined classic RANSAC model."""
    errors = {method: [] for method in POSE_METHODS}
    for trial in range(10):
        p1, p2, K1, K2, R, t, _ = synthetic_pair(np.random.default_rng(trial), outliers=0.3)
        for method in POSE_METHODS:
            pose = relative_pose(p1, p2, K1, K2, method=method)
            errors[method].append(max(pose_error(pose.R, pose.t, R, t)))
    assert np.median(errors["usac"]) < 0.3 and max(errors["usac"]) < 0.6
    assert np.median(errors["usac"]) < 0.5 * np.median(errors["ransac"])


def test_relative_pose_errors(rng):
    p1, p2, K1, K2, *_ = synthetic_pair(rng, n=MIN_MATCHES - 1)
    with pytest.raises(PoseError, match="too few matches"):
        relative_pose(p1, p2, K1, K2)
    with pytest.raises(PoseError, match="too few matches"):
        relative_pose(np.zeros((0, 2)), np.zeros((0, 2)), K1, K2)
    with pytest.raises(ValueError, match="differ in shape"):
        relative_pose(np.zeros((10, 2)), np.zeros((9, 2)), K1, K2)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        relative_pose(np.zeros((10, 3)), np.zeros((10, 3)), K1, K2)
    with pytest.raises(ValueError, match="method"):
        relative_pose(p1, p2, K1, K2, method="lmeds")
    q1, *_ = synthetic_pair(rng, n=50)
    with pytest.raises(PoseError, match="50 of the 50 matches do not move"):
        relative_pose(q1, q1 + 0.1, K1, K1)


def test_shared_intrinsics():
    a = Intrinsics(1000.0, 1010.0, 300.0, 200.0, 640, 480)
    b = Intrinsics(1210.0, 1010.0, 340.0, 240.0, 640, 480)
    shared = shared_intrinsics(a, b)
    assert (shared.fx, shared.fy, shared.cx, shared.cy) == pytest.approx((1100.0, 1010.0, 320.0, 220.0))
    assert shared.size == (640, 480)
    with pytest.raises(ValueError, match="one size"):
        shared_intrinsics(a, Intrinsics(1000.0, 1000.0, 300.0, 200.0, 480, 640))


def test_focal_mismatch_hurts_more_than_a_shared_focal_error(rng):
    """Why --same-camera exists: 5 % on both views costs less than 5 % on one of them."""
    p1, p2, K1, K2, R, t, _ = synthetic_pair(rng, n=400, noise_px=0.2)
    both = relative_pose(p1, p2, K1, K2, threshold_px=3.0)
    bigger = Intrinsics(K2.fx * 1.05, K2.fy * 1.05, K2.cx, K2.cy, *K2.size)
    common = relative_pose(
        p1, p2, Intrinsics(K1.fx * 1.05, K1.fy * 1.05, K1.cx, K1.cy, *K1.size), bigger, threshold_px=3.0
    )
    mismatch = relative_pose(p1, p2, K1, bigger, threshold_px=3.0)
    assert max(pose_error(both.R, both.t, R, t)) < 0.5
    assert max(pose_error(mismatch.R, mismatch.t, R, t)) > 2 * max(pose_error(common.R, common.t, R, t))


# ------------------------------------------------------------------------- pose_error / AUC
def test_pose_error_conventions():
    R = rotation([0.0, 0.0, math.radians(30)])
    t = np.array([1.0, 0.0, 0.0])
    assert pose_error(np.eye(3), t, np.eye(3), t) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert pose_error(R, t, np.eye(3), t)[0] == pytest.approx(30.0)
    assert rotation_angle_deg(rotation([math.radians(170), 0, 0])) == pytest.approx(170.0)
    # the translation angle ignores the length and folds the sign: 180 deg -> 0, 120 deg -> 60
    assert pose_error(np.eye(3), -5 * t, np.eye(3), t)[1] == pytest.approx(0.0, abs=1e-6)
    t120 = np.array([math.cos(math.radians(120)), math.sin(math.radians(120)), 0.0])
    assert pose_error(np.eye(3), t120, np.eye(3), t)[1] == pytest.approx(60.0)
    assert pose_error(np.eye(3), [0, 1, 0], np.eye(3), t)[1] == pytest.approx(90.0)
    with pytest.raises(ValueError, match="zero length"):
        pose_error(np.eye(3), np.zeros(3), np.eye(3), t)


def test_pose_auc_hand_computed():
    """Errors 1, 3, 30, failed: recall 1/4 at 1, 2/4 at 3; at 5 deg the trapezoids give
    (0.5 * 1 * 0.25 + 0.5 * 2 * 0.75 + 2 * 0.5) / 5 = 1.875 / 5."""
    auc = pose_auc([3.0, float("inf"), 1.0, 30.0], thresholds=(5, 40))
    assert auc[5] == pytest.approx(1.875 / 5)
    # at 40: up to 30 as before plus 0.5 * 27 * (0.5 + 0.75), then 0.75 flat over 10 deg
    assert auc[40] == pytest.approx((0.125 + 0.75 + 0.5 * 27 * 1.25 + 7.5) / 40)
    assert pose_auc([0.0, 0.0]) == {5.0: 1.0, 10.0: 1.0, 20.0: 1.0}
    assert pose_auc([float("nan")])[20.0] == 0.0
    with pytest.raises(ValueError):
        pose_auc([])


# ------------------------------------------------------------------------- features
def test_keypoints_follow_the_pixel_centre_convention():
    """A blob centred on pixel (100, 80) is found there, not 0.25 px off (OpenCV's SIFT default)."""
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float64)
    image = (40 + 180 * np.exp(-((xx - 100.0) ** 2 + (yy - 80.0) ** 2) / 32.0)).astype(np.uint8)
    features = detect_features(image, max_side=None)
    nearest = features.keypoints[np.argmin(np.linalg.norm(features.keypoints - [100.0, 80.0], axis=1))]
    assert np.allclose(nearest, [100.0, 80.0], atol=0.02)


def test_downscaled_detection_maps_back_to_original_pixels(rng):
    """Detecting with max_side equals detecting on the pre-resized image and mapping its pixels
    back with the inverse of camera.resize_transform."""
    image = textured_image(rng, 480, 360)
    small = cv2.resize(image, (320, 240), interpolation=cv2.INTER_AREA)
    direct = detect_features(image, max_side=320)
    reference = detect_features(small, max_side=None)
    assert len(direct) > 50 and direct.image_size == (480, 360)
    back = np.linalg.inv(resize_transform(320 / 480, 240 / 360))
    assert np.allclose(direct.keypoints, reference.keypoints @ back[:2, :2].T + back[:2, 2])
    assert np.array_equal(direct.descriptors, reference.descriptors)


def test_matches_follow_a_known_shift(rng):
    image = textured_image(rng, 520, 400)
    a, b = image[10:370, 20:500], image[30:390, 5:485]  # b's pixel (x, y) is image's (x + 5, y + 30)
    pts1, pts2 = match_features(a, b)
    assert len(pts1) > 50 and pts1.shape == pts2.shape and pts1.shape[1] == 2
    residual = np.abs(pts2 - (pts1 + [15.0, -20.0]))
    assert np.median(residual) < 0.05 and np.mean(residual.max(axis=1) < 1.0) > 0.95


def test_match_features_rejects_bad_input():
    with pytest.raises(ValueError, match="uint8"):
        match_features(np.zeros((20, 20), np.float32), np.zeros((20, 20), np.uint8))
    pts1, pts2 = match_features(np.zeros((64, 64), np.uint8), np.zeros((64, 64, 3), np.uint8))
    assert pts1.shape == (0, 2) and pts2.shape == (0, 2)


# ------------------------------------------------------------------------- real pair
def strecha_pair():
    if not all((STRECHA / name).is_file() for name in STRECHA_PAIR) or not (STRECHA / "manifest.json").is_file():
        pytest.skip("strecha_mvs data not available")
    manifest = json.loads((STRECHA / "manifest.json").read_text())["images"]
    entries = [manifest[name] for name in STRECHA_PAIR]
    Ks = [Intrinsics(*(e[k] for k in ("fx", "fy", "cx", "cy", "width", "height"))) for e in entries]
    # Strecha: x_cam = R^T (X - C)  =>  x2 = R2^T R1 x1 + R2^T (C1 - C2)
    (R1, C1), (R2, C2) = ((np.array(e["R"]), np.array(e["C"])) for e in entries)
    return [STRECHA / name for name in STRECHA_PAIR], Ks, R2.T @ R1, R2.T @ (C1 - C2)


def test_real_pair_matches_and_pose():
    paths, (K1, K2), R, t = strecha_pair()
    pts1, pts2 = match_features(*paths)
    assert len(pts1) > 300
    assert pts1[:, 0].max() > 1024 and pts1.max(axis=0)[0] < K1.width  # original pixels, not the 1024 copy
    pose = relative_pose(pts1, pts2, K1, K2)
    assert pose.n_inliers > 0.7 * len(pts1)
    assert max(pose_error(pose.R, pose.t, R, t)) < 2.0


def test_cli_pose_with_given_intrinsics(capsys):
    paths, (K1, K2), R, t = strecha_pair()
    k = lambda K: f"{K.fx},{K.fy},{K.cx},{K.cy}"  # noqa: E731
    assert main(["pose", str(paths[0]), str(paths[1]), "--K1", k(K1), "--K2", k(K2), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["matcher"] == "sift" and record["matches"] >= record["inliers"] > 300
    assert record["K1"]["source"] == "given" and record["K1"]["fx"] == pytest.approx(K1.fx)
    assert record["K2"]["width"] == K2.width and record["K2"]["height"] == K2.height
    assert np.isclose(np.linalg.norm(record["t"]), 1.0)
    assert max(pose_error(np.array(record["R"]), np.array(record["t"]), R, t)) < 2.0
    assert main(["pose", str(paths[0]), str(paths[1]), "--K1", k(K1), "--K2", k(K2)]) == 0
    out = capsys.readouterr().out
    assert "rotation" in out and "inliers" in out and "K2 (given)" in out


def test_cli_pose_calibrates_and_refines_a_real_pair(capsys):
    """Without K: each photo is calibrated by the shipped model, the focals are refined with the
    matches, and the pose comes out close to the ground truth."""
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("the shipped model is not built yet")
    paths, (K1, K2), R, t = strecha_pair()
    assert main(["pose", str(paths[0]), str(paths[1]), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    refinement = record["focal_refinement"]
    assert refinement is not None and refinement["skipped"] is None and refinement["inliers"] > 300
    assert record["K1"]["source"] == "estimated, refined with matches"
    for key, truth in (("K1", K1), ("K2", K2)):
        assert abs(record[key]["fx"] / truth.fx - 1) < 0.15
    assert max(pose_error(np.array(record["R"]), np.array(record["t"]), R, t)) < 5.0


def _save_with_exif(source: Path, target: Path, focal_mm: float, width: int = 768) -> None:
    """``source`` downscaled to ``width`` and saved as JPEG with a camera's EXIF."""
    image = Image.open(source).convert("RGB")
    image = image.resize((width, round(image.height * width / image.width)))
    exif = Image.Exif()
    exif[0x010F], exif[0x0110] = "Canon", "EOS D60"
    exif.get_ifd(0x8769)[0x920A] = focal_mm
    image.save(target, exif=exif, quality=92)


def test_cli_pose_reads_one_camera_from_exif(tmp_path, capsys):
    """Two photos of one size whose EXIF names one camera and focal length get one K; a
    different focal length keeps them apart."""
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("the shipped model is not built yet")
    paths, *_ = strecha_pair()
    a, b, c = tmp_path / "a.jpg", tmp_path / "b.jpg", tmp_path / "c.jpg"
    _save_with_exif(paths[0], a, 20.0)
    _save_with_exif(paths[1], b, 20.0)
    _save_with_exif(paths[1], c, 28.0)
    assert main(["pose", str(a), str(b), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["same_camera"] == "EXIF: Canon EOS D60 at 20 mm, one image size"
    assert record["K1"]["source"].startswith("estimated, shared")
    assert record["K1"]["fx"] == pytest.approx(record["K2"]["fx"])
    assert record["focal_refinement"]["skipped"].startswith("one camera")  # its combined K is kept
    assert main(["pose", str(a), str(c), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["same_camera"] is None and record["K1"]["source"].startswith("estimated")
    assert "shared" not in record["K1"]["source"]


# ------------------------------------------------------------------------- CLI errors
@pytest.fixture
def two_images(tmp_path, rng):
    image = textured_image(rng, 400, 300)
    paths = [tmp_path / "a.png", tmp_path / "b.png"]
    Image.fromarray(image[:, :360]).save(paths[0])
    Image.fromarray(image[:, 40:]).save(paths[1])
    return [str(p) for p in paths]


K_TEXT = "300,300,179.5,149.5"


def test_cli_pose_error_paths(tmp_path, two_images, capsys):
    a, b = two_images
    assert main(["pose", a, str(tmp_path / "missing.jpg"), "--K1", K_TEXT, "--K2", K_TEXT]) == 1
    assert "missing.jpg: no such file" in capsys.readouterr().err
    for bad in ("1,2,3", "a,b,c,d", "300,300,nan,1", "0,300,1,1"):
        assert main(["pose", a, b, "--K1", bad, "--K2", K_TEXT]) == 2
        err = capsys.readouterr().err
        assert err.startswith("wildcam: error: --K1") and "Traceback" not in err
    blank = tmp_path / "blank.png"
    Image.fromarray(np.full((300, 360, 3), 128, np.uint8)).save(blank)
    assert main(["pose", a, str(blank), "--K1", K_TEXT, "--K2", K_TEXT]) == 1
    assert "too few matches" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["pose", a, b, "--matcher", "orb"])
    assert exit_info.value.code == 2


def test_cli_pose_same_camera(tmp_path, two_images, capsys):
    a, b = two_images
    assert main(["pose", a, b, "--same-camera", "--K1", K_TEXT, "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["K2"] == record["K1"] and record["K2"]["source"] == "given" and record["K2"]["fx"] == 300.0
    assert main(["pose", a, b, "--same-camera", "--K1", K_TEXT, "--K2", K_TEXT]) == 2
    assert "at most one" in capsys.readouterr().err
    other = tmp_path / "other.png"
    Image.fromarray(np.zeros((200, 360, 3), np.uint8)).save(other)
    assert main(["pose", a, str(other), "--same-camera", "--K2", K_TEXT]) == 2
    assert "one size" in capsys.readouterr().err


class StubCalibrator:
    """Stands in for the network: image i (in call order) gets focal 290 + 20 i, centred."""

    def __init__(self, weights=None, **kwargs):
        self.calls = 0

    def calibrate(self, image, camera="auto", *, seed=0):
        from types import SimpleNamespace

        w, h = image.size
        self.calls += 1
        f = 290.0 + 20.0 * (self.calls - 1)
        return SimpleNamespace(
            intrinsics=Intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h), camera_model=camera, focal_sigma=0.2
        )


def test_cli_pose_calibrates_each_image_on_its_own(two_images, capsys, monkeypatch):
    import wildcam.calibrator

    monkeypatch.setattr(wildcam.calibrator, "Calibrator", StubCalibrator)
    a, b = two_images
    assert main(["pose", a, b, "--json", "--no-refine"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert (record["K1"]["fx"], record["K2"]["fx"]) == (290.0, 310.0) and record["focal_refinement"] is None
    assert record["K1"]["source"] == record["K2"]["source"] == "estimated" and record["K1"]["camera"] == "simple"
    assert record["same_camera"] is None  # each photo its own camera, however close the estimates
    assert main(["pose", a, b, "--json", "--same-camera"]) == 0  # one camera's combined K: not refined
    record = json.loads(capsys.readouterr().out)
    assert record["focal_refinement"]["skipped"].startswith("one camera")
    assert record["K1"]["fx"] == record["K2"]["fx"] == pytest.approx(math.sqrt(290.0 * 310.0))
    # the two crops of one flat texture are related by a homography: the refinement says so and keeps K
    assert main(["pose", a, b, "--json"]) == 0
    captured = capsys.readouterr()
    record = json.loads(captured.out)
    assert "homography" in record["focal_refinement"]["skipped"] and "not refined" in captured.err
    assert (record["K1"]["fx"], record["K2"]["fx"]) == (290.0, 310.0)
    assert main(["pose", a, b, "--json", "--no-refine", "--K2", K_TEXT, "--camera", "full"]) == 0  # IMG1 calibrated
    record = json.loads(capsys.readouterr().out)
    assert record["K1"]["fx"] == 290.0 and record["K1"]["camera"] == "full" and record["K2"]["source"] == "given"
    assert main(["pose", a, b, "--json", "--same-camera", "--no-refine"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["K1"] == record["K2"] and record["K1"]["fx"] == pytest.approx(math.sqrt(290.0 * 310.0))
    assert record["K1"]["source"] == "estimated, shared"


def test_cli_pose_missing_weights_is_one_line(tmp_path, two_images, capsys):
    a, b = two_images
    assert main(["pose", a, b, "--K1", K_TEXT, "--weights", str(tmp_path / "none.pt")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wildcam: error:") and err.count("\n") == 1


def test_cli_pose_with_shipped_network(two_images, capsys):
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("the shipped model is not built yet")
    a, b = two_images
    code = main(["pose", a, b, "--json"])
    captured = capsys.readouterr()
    if code == 0:
        record = json.loads(captured.out)
        assert record["K1"]["source"] == "estimated" and record["K1"]["camera"] == "simple"
        assert record["K1"]["width"] == 360 and record["K2"]["height"] == 300
    else:  # a texture may not calibrate: the failure must still be one clear line
        assert code == 1 and captured.err.startswith("wildcam: error:") and captured.err.count("\n") == 1


def test_uncalibrated_pose_api(two_images):
    from types import SimpleNamespace

    from wildcam.apps.uncalibrated_pose import ONE_CAMERA_HINT, ONE_CAMERA_NOT_REFINED, uncalibrated_pose
    from wildcam.io import load_image
    from wildcam.solvers import CalibrationError

    a, b = (load_image(p) for p in two_images)
    focals = iter([290.0, 310.0] * 3)

    def calibrate(image):
        w, h = image.size
        f = next(focals)
        return SimpleNamespace(intrinsics=Intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h), camera_model="simple",
                               focal_sigma=0.2)

    pooled = uncalibrated_pose(a, b, calibrate=calibrate, same_camera=True)  # one camera: combined, not refined
    assert pooled.same_camera == "--same-camera" and pooled.refinement == {"skipped": ONE_CAMERA_NOT_REFINED}
    assert pooled.cameras[0].intrinsics == pooled.cameras[1].intrinsics
    assert pooled.cameras[0].sigma == pytest.approx(0.2 / math.sqrt(2))
    assert ONE_CAMERA_HINT not in pooled.notes
    apart = uncalibrated_pose(a, b, calibrate=calibrate, refine=False)  # by default each photo its own camera
    assert apart.same_camera is None and (apart.cameras[0].intrinsics.fx, apart.cameras[1].intrinsics.fx) == (290, 310)
    assert ONE_CAMERA_HINT in apart.notes  # one size, nothing naming one camera: the user is told
    narrower = dataclasses.replace(b, pixels=np.ascontiguousarray(b.pixels[:, :300]))
    assert ONE_CAMERA_HINT not in uncalibrated_pose(a, narrower, calibrate=calibrate, refine=False).notes
    known = Intrinsics(300.0, 300.0, 179.5, 149.5, 360, 300)
    given = uncalibrated_pose(a, b, K1=known, same_camera=True)  # the known K serves both; nothing calibrated
    assert [c.source for c in given.cameras] == ["given", "given"] and given.cameras[1].intrinsics == known
    assert given.refinement is None and np.isfinite(given.pose.rotation_deg)
    with pytest.raises(ValueError, match="at most one known K"):
        uncalibrated_pose(a, b, K1=known, K2=known, same_camera=True)
    with pytest.raises(ValueError, match="no known K"):
        uncalibrated_pose(a, b, K1=known)

    def broken(image):
        raise CalibrationError("no consistent camera")

    with pytest.raises(CalibrationError, match=r"a\.png: cannot calibrate \(no consistent camera\)"):
        uncalibrated_pose(a, b, calibrate=broken, K2=known)


def test_pose_refuses_a_photo_decoded_smaller_than_its_file():
    """The matches would be in the decoded pixels and an estimated K in the file's."""
    from wildcam.apps.uncalibrated_pose import uncalibrated_pose
    from wildcam.io import LoadedImage

    plain = LoadedImage(np.zeros((64, 80, 3), np.uint8), Path("a.jpg"))
    reduced = dataclasses.replace(plain, path=Path("b.jpg"), stored_size=(160, 128), decode_scale=2)
    with pytest.raises(ValueError, match="b.jpg: pose needs the photo at its full size"):
        uncalibrated_pose(plain, reduced, calibrate=lambda im: None)
