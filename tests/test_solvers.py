"""Solvers: exact recovery on clean fields, tolerance under noise and outliers, degenerate input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wildcam.camera import Intrinsics
from wildcam.incidence import incidence_field
from wildcam.metrics import e_b, e_f
from wildcam.solvers import CalibrationError, solve_1dof, solve_4dof, solve_from_depth_normal
from wildcam.synthetic import corrupt_field, plane_scene, random_camera


@pytest.mark.parametrize("size", [(640, 480), (1241, 376), (97, 161), (2000, 1500)])
def test_4dof_exact_on_clean_fields(rng, size):
    for _ in range(3):
        cam = random_camera(rng, *size)
        est = solve_4dof(incidence_field(cam, dtype=np.float64)).intrinsics
        assert est.K == pytest.approx(cam.K, rel=1e-6)
        assert est.size == cam.size


@given(
    fov=st.floats(20, 120),
    aspect=st.floats(0.6, 1.6),
    dx=st.floats(-0.3, 0.3),
    dy=st.floats(-0.3, 0.3),
    w=st.integers(16, 700),
    h=st.integers(16, 700),
    seed=st.integers(0, 2**31),
)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_4dof_property_recovers_any_camera(fov, aspect, dx, dy, w, h, seed):
    fx = 0.5 * w / math.tan(math.radians(fov) / 2)
    cam = Intrinsics(fx, fx * aspect, (w - 1) / 2 + dx * w, (h - 1) / 2 + dy * h, w, h)
    est = solve_4dof(incidence_field(cam, dtype=np.float64), seed=seed).intrinsics
    assert e_f(est, cam) < 1e-6 and e_b(est, cam) < 1e-6


@given(fov=st.floats(15, 150), w=st.integers(16, 900), h=st.integers(16, 900), seed=st.integers(0, 2**31))
@settings(max_examples=40, deadline=None)
def test_1dof_property_recovers_simple_cameras(fov, w, h, seed):
    cam = Intrinsics.from_fov(fov, w, h)
    est = solve_1dof(incidence_field(cam, dtype=np.float64), seed=seed).intrinsics
    assert e_f(est, cam) < 1e-6
    assert (est.cx, est.cy) == ((w - 1) / 2, (h - 1) / 2)


def test_4dof_tolerates_noise_and_outliers(rng):
    errors_f, errors_b = [], []
    for _ in range(10):
        cam = random_camera(rng)
        field = corrupt_field(incidence_field(cam), rng, sigma=0.01, outlier_ratio=0.3)
        result = solve_4dof(field, seed=int(rng.integers(1 << 30)))
        errors_f.append(e_f(result.intrinsics, cam))
        errors_b.append(e_b(result.intrinsics, cam))
        assert 0.5 < result.inlier_ratio < 0.8
        assert result.residual_std_x == pytest.approx(0.01, rel=0.3)
    assert np.median(errors_f) < 2e-3 and np.median(errors_b) < 2e-3
    assert max(errors_f) < 1e-2


def test_1dof_tolerates_noise_and_outliers(rng):
    errors = []
    for _ in range(10):
        cam = Intrinsics.from_fov(rng.uniform(25, 110), 640, 480)
        field = corrupt_field(incidence_field(cam), rng, sigma=0.01, outlier_ratio=0.3)
        errors.append(e_f(solve_1dof(field, seed=3).intrinsics, cam))
    assert np.median(errors) < 1e-3


def test_refinement_beats_the_best_two_point_hypothesis(rng):
    """With no refinement the estimate is the raw RANSAC winner; refinement must improve it."""
    raw, refined = [], []
    for k in range(8):
        cam = random_camera(rng)
        field = corrupt_field(incidence_field(cam), rng, sigma=0.01, outlier_ratio=0.3)
        raw.append(e_f(solve_4dof(field, seed=k, refine_iterations=0).intrinsics, cam))
        refined.append(e_f(solve_4dof(field, seed=k).intrinsics, cam))
    assert np.median(refined) < 0.5 * np.median(raw)


def test_seeded_and_deterministic(rng):
    cam = random_camera(rng)
    field = corrupt_field(incidence_field(cam), rng, sigma=0.02, outlier_ratio=0.2)
    a = solve_4dof(field, seed=7)
    b = solve_4dof(field, seed=7)
    c = solve_4dof(field, seed=8)
    assert a.intrinsics == b.intrinsics
    assert a.intrinsics != c.intrinsics


def test_torch_input_matches_numpy(rng):
    cam = random_camera(rng)
    field = corrupt_field(incidence_field(cam), rng, sigma=0.01, outlier_ratio=0.1)
    from_numpy = solve_4dof(field, seed=2).intrinsics
    from_torch = solve_4dof(torch.from_numpy(field), seed=2).intrinsics
    assert from_torch.K == pytest.approx(from_numpy.K, rel=1e-9)
    simple = incidence_field(Intrinsics.from_fov(50.0, 320, 240))
    assert solve_1dof(torch.from_numpy(simple)).intrinsics.fx == pytest.approx(solve_1dof(simple).intrinsics.fx)


def test_1dof_rejects_a_strongly_off_centre_camera():
    cam = Intrinsics(500, 700, 100.0, 400.0, 640, 480)
    with pytest.raises(CalibrationError, match="simple"):
        solve_1dof(incidence_field(cam))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu(rng):
    cam = random_camera(rng)
    field = corrupt_field(incidence_field(cam), rng, sigma=0.01, outlier_ratio=0.1)
    cpu = solve_4dof(field, seed=2).intrinsics
    gpu = solve_4dof(torch.from_numpy(field).cuda(), seed=2).intrinsics
    assert gpu.K == pytest.approx(cpu.K, rel=1e-5)


def test_reduced_resolution_field_maps_to_image_pixels():
    """A field predicted on a 1/4 grid (cell centres at 4j + 1.5) gives K in image pixels."""
    cam = Intrinsics(500, 505, 330.0, 230.0, 640, 480)
    grid = cam.resized(160, 120)
    to_pixels = np.linalg.inv(grid.K @ cam.K_inv)
    est = solve_4dof(incidence_field(grid), cell_to_pixel=to_pixels, image_size=(640, 480)).intrinsics
    assert est.K == pytest.approx(cam.K, rel=1e-6)
    simple = Intrinsics.from_fov(66.0, 640, 480)
    grid = simple.resized(160, 120)
    to_pixels = np.linalg.inv(grid.K @ simple.K_inv)
    est1 = solve_1dof(incidence_field(grid), cell_to_pixel=to_pixels, image_size=(640, 480)).intrinsics
    assert est1.fx == pytest.approx(simple.fx, rel=1e-6)


def test_mask_excludes_corrupted_region(rng):
    cam = random_camera(rng)
    field = incidence_field(cam).copy()
    field[:, :320] = rng.normal(size=(480, 320, 3)).astype(np.float32)
    mask = np.zeros((480, 640), bool)
    mask[:, 320:] = True
    est = solve_4dof(field, mask=mask).intrinsics
    assert est.K == pytest.approx(cam.K, rel=1e-5)


@pytest.mark.parametrize("solver", [solve_4dof, solve_1dof])
@pytest.mark.parametrize(
    "make",
    [
        lambda: np.tile(np.array([0, 0, 1], np.float32), (48, 64, 1)),  # constant
        lambda: np.full((48, 64, 3), np.nan, np.float32),  # NaN
        lambda: np.tile(np.array([0, 0, -1], np.float32), (48, 64, 1)),  # backwards
        lambda: np.random.default_rng(0).normal(size=(48, 64, 3)).astype(np.float32),  # all outliers
    ],
    ids=["constant", "nan", "backwards", "random"],
)
def test_degenerate_fields_fail_clearly(solver, make):
    with pytest.raises(CalibrationError):
        solver(make())


@pytest.mark.parametrize("bad", [np.zeros((4, 4)), np.zeros((4, 4, 3), np.int64), [[1, 2, 3]], np.zeros((1, 5, 3))])
def test_wrong_inputs_raise(bad):
    with pytest.raises((TypeError, ValueError)):
        solve_4dof(bad)


def test_depth_normal_exact_on_planes(rng):
    for _ in range(3):
        cam = random_camera(rng, 320, 240)
        depth, normal = plane_scene(cam)
        est = solve_from_depth_normal(depth * 3.7, -normal, seed=1).intrinsics
        assert e_f(est, cam) < 1e-6 and e_b(est, cam) < 1e-6


def test_depth_normal_rejects_a_single_frontal_plane():
    depth = np.ones((40, 50))
    normal = np.tile([0.0, 0.0, 1.0], (40, 50, 1))
    with pytest.raises(CalibrationError):
        solve_from_depth_normal(depth, normal)


@pytest.mark.parametrize("solver", [solve_4dof, solve_1dof])
def test_nearly_constant_field_fails_instead_of_a_huge_focal(solver):
    """An untrained network's field (rays almost parallel) must not yield a 'calibration'."""
    cam = Intrinsics.from_fov(0.1, 64, 48)
    with pytest.raises(CalibrationError):
        solver(incidence_field(cam))


def test_pooled_fields_of_one_camera_beat_single_frames(rng):
    """Shared-camera calibration: pooling noisy frames of one camera reduces the error."""
    cam = Intrinsics.from_fov(65.0, 320, 240)
    frames = [corrupt_field(incidence_field(cam), rng, sigma=0.05, outlier_ratio=0.3) for _ in range(8)]
    single = [e_f(solve_1dof(f, seed=1, refine_samples=2048).intrinsics, cam) for f in frames]
    pooled = e_f(solve_1dof(frames, seed=1, refine_samples=8 * 2048).intrinsics, cam)
    assert pooled < 0.7 * np.mean(single)
    assert solve_4dof(frames).intrinsics.K == pytest.approx(cam.K, rel=0.02)


def test_pooled_fields_must_share_a_shape():
    cam = Intrinsics.from_fov(65.0, 32, 24)
    with pytest.raises(ValueError, match="shape"):
        solve_4dof([incidence_field(cam), incidence_field(cam.scaled(2))])
