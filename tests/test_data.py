"""Tests of wildcam.data: panorama rendering, view sampling, augmentation, dataset readers."""

from __future__ import annotations

import json
import math
import pickle
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from wildcam.camera import RESIZE_CONVENTIONS, Intrinsics
from wildcam.data import augment as aug
from wildcam.data.datasets import (
    CalibratedImages,
    load_shared_sources,
    read_colmap,
    read_kitti,
    read_manifest,
    read_table,
)
from wildcam.data.panorama import (
    Equirect,
    equirect_to_rays,
    load_equirect,
    rays_to_equirect,
    render_view,
    render_view_float,
    rotation_from_ypr,
)
from wildcam.data.panorama_views import PanoramaViews, ViewConfig, sample_view_params
from wildcam.incidence import incidence_field

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"  # as in conftest.py


# ---------------------------------------------------------------------------------------- helpers
def _coded_panorama(width: int, height: int) -> np.ndarray:
    """Float panorama ``(H, W, 3)``: 100 cos(lon), 100 sin(lon) of each column's centre, and the
    row index (linear in latitude)."""
    lon = ((np.arange(width) + 0.5) / width - 0.5) * 2 * math.pi
    pano = np.empty((height, width, 3), np.float32)
    pano[..., 0] = 100 * np.cos(lon)[None]
    pano[..., 1] = 100 * np.sin(lon)[None]
    pano[..., 2] = np.arange(height, dtype=np.float32)[:, None]
    return pano


def _expected_uv(intr: Intrinsics, R: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    pix = np.stack([xs, ys, np.ones_like(xs)], axis=-1)
    rays = pix @ intr.K_inv.T @ np.asarray(R).T
    return rays_to_equirect(rays, width, height)


def _random_pano_uint8(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    return rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8)


# ---------------------------------------------------------------------------------------- equirect map
def test_equirect_pixel_centres_and_round_trip():
    w, h = 64, 32
    i, j = np.meshgrid(np.arange(w), np.arange(h))
    rays = equirect_to_rays(i, j, w, h)
    lon = np.degrees(np.arctan2(rays[..., 0], rays[..., 2]))
    lat = np.degrees(np.arcsin(-rays[..., 1]))
    np.testing.assert_allclose(lon, ((i + 0.5) / w) * 360 - 180, atol=1e-9)
    np.testing.assert_allclose(lat, 90 - ((j + 0.5) / h) * 180, atol=1e-9)
    u, v = rays_to_equirect(rays * 3.0, w, h)  # scale does not matter
    np.testing.assert_allclose(u, i, atol=1e-9)
    np.testing.assert_allclose(v, j, atol=1e-9)


def test_rotation_conventions():
    R = rotation_from_ypr(30.0, 20.0, 5.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    axis = R @ [0.0, 0.0, 1.0]
    assert math.degrees(math.atan2(axis[0], axis[2])) == pytest.approx(30.0)  # yaw = longitude
    assert math.degrees(math.asin(-axis[1])) == pytest.approx(20.0)  # pitch up = latitude


@pytest.mark.parametrize("seed", range(6))
def test_render_samples_the_ray_of_each_pixel(seed):
    """View pixel (x, y) holds the panorama value at the equirect point of R K^-1 [x, y, 1]."""
    rng = np.random.default_rng(seed)
    wp, hp = 512, 256
    pano = Equirect.from_array(_coded_panorama(wp, hp), pyramid=False)
    cfg = ViewConfig(long_side=96, min_long_side=96, p_stretch=0.5, p_offcentre=0.5, p_wide_pitch=1.0)
    spec = sample_view_params(rng, 10**6, cfg)
    if seed == 0:  # look straight up: the view contains the pole and the seam
        spec = type(spec)(spec.intr, rotation_from_ypr(170.0, 80.0, 3.0))
    out = render_view_float(pano, spec.intr, spec.R).numpy()
    u, v = _expected_uv(spec.intr, spec.R, wp, hp)
    lon_expected = ((u + 0.5) / wp - 0.5) * 2 * math.pi
    lon_got = np.arctan2(out[1], out[0])
    dlon = np.remainder(lon_got - lon_expected + math.pi, 2 * math.pi) - math.pi
    away_from_poles = (v > 1) & (v < hp - 2)  # longitude is undefined at the poles themselves
    assert np.abs(dlon[away_from_poles]).max() * wp / (2 * math.pi) < 2e-3  # pano pixels
    inside = (v >= 0) & (v <= hp - 1)  # the row code is linear away from the pole rows
    assert inside.mean() > 0.5
    assert np.abs(out[2][inside] - v[inside]).max() < 2e-3


def test_render_view_uint8_matches_float_and_wraps_columns():
    rng = np.random.default_rng(3)
    pano = _random_pano_uint8(rng, 256, 128)
    intr = Intrinsics(60.0, 62.0, 40.0, 27.0, 80, 60)
    R = rotation_from_ypr(178.0, -20.0, 4.0)  # straddles the +-180 degree seam
    out = render_view(pano, intr, R)
    ref = render_view_float(torch.from_numpy(pano).permute(2, 0, 1), intr, R)
    assert out.shape == (60, 80, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out, ref.round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy())


@pytest.mark.parametrize("k", [1, 5, -37, 128])
def test_yaw_by_whole_columns_equals_rolling_the_panorama(k):
    rng = np.random.default_rng(k % 7)
    wp, hp = 256, 128
    pano = _random_pano_uint8(rng, wp, hp)
    intr = Intrinsics(70.0, 70.0, 50.0, 30.0, 96, 64)
    base = rotation_from_ypr(0.0, 12.0, -6.0)
    yawed = render_view(pano, intr, rotation_from_ypr(k * 360.0 / wp, 0.0, 0.0) @ base)
    rolled = render_view(np.roll(pano, -k, axis=1), intr, base)
    diff = np.abs(yawed.astype(int) - rolled.astype(int))
    assert diff.max() <= 1 and diff.mean() < 0.01


def test_pyramid_level_choice_and_antialias():
    pano = Equirect.from_array(np.zeros((512, 1024, 3), np.uint8))
    assert [t.shape[2] for t in pano.levels] == [1024, 512, 256]
    assert pano.width == 1024 and pano.height == 512
    wide = Intrinsics.from_fov(120.0, 64, 48)  # f ~ 18 px: a coarse level suffices
    out = render_view(pano, wide, np.eye(3))
    assert out.shape == (48, 64, 3)


def test_load_equirect_halves_large_panoramas(tmp_path):
    path = tmp_path / "pano.jpg"
    Image.fromarray(np.full((256, 512, 3), 128, np.uint8)).save(path, quality=95)
    pano = load_equirect(path, max_width=200)
    assert (pano.width, pano.height) == (128, 64)
    assert abs(int(pano.to_image().astype(int).mean()) - 128) <= 1


# ---------------------------------------------------------------------------------------- view sampler
def _long_axis_focal(intr: Intrinsics) -> float:
    return (intr.fx if intr.width >= intr.height else intr.fy) / max(intr.width, intr.height)


def test_sampler_is_deterministic():
    a = sample_view_params(np.random.default_rng(11), 2048)
    b = sample_view_params(np.random.default_rng(11), 2048)
    c = sample_view_params(np.random.default_rng(12), 2048)
    assert a.intr == b.intr and np.array_equal(a.R, b.R)
    assert a.intr != c.intr


def test_sampler_statistics():
    rng = np.random.default_rng(0)
    specs = [sample_view_params(rng, 100_000) for _ in range(3000)]  # a fine panorama: no limit
    intrs = [s.intr for s in specs]
    fn = np.array([_long_axis_focal(i) for i in intrs])
    fov = np.degrees(2 * np.arctan(0.5 / fn))
    assert fov.min() >= 25 - 0.5 and fov.max() <= 120 + 0.5
    # log-uniform in focal: equal quarters of log(fn)
    lo, hi = math.log(0.5 / math.tan(math.radians(60))), math.log(0.5 / math.tan(math.radians(12.5)))
    q = np.histogram((np.log(fn) - lo) / (hi - lo), bins=4, range=(0, 1))[0] / len(fn)
    assert np.all(np.abs(q - 0.25) < 0.04), q
    assert 0.2 < np.mean((fov >= 80) & (fov <= 110)) < 0.33
    aspect = np.array([i.width / i.height for i in intrs])
    assert aspect.min() > 0.54 and aspect.max() < 3.35
    assert np.mean(aspect < 0.6) > 0.08 and np.mean(aspect > 3.2) > 0.03 and np.mean(np.isclose(aspect, 4 / 3)) > 0.2
    assert all(max(i.width, i.height) == 320 for i in intrs)
    ratio = np.array([i.fy / i.fx for i in intrs])
    assert 0.8 < np.mean(np.isclose(ratio, 1.0)) < 0.9
    assert ratio.min() >= 0.8 - 1e-9 and ratio.max() <= 1.25 + 1e-9
    dx = np.array([(i.cx - (i.width - 1) / 2) / i.width for i in intrs])
    dy = np.array([(i.cy - (i.height - 1) / 2) / i.height for i in intrs])
    assert np.abs(dx).max() <= 0.25 and np.abs(dy).max() <= 0.25
    assert 0.6 < np.mean((dx == 0) & (dy == 0)) < 0.8
    yaw, pitch, roll = np.array([s.ypr for s in specs]).T
    assert np.abs(roll).max() <= 10 and np.abs(pitch).max() <= 30 and np.mean(np.abs(roll) < 3) > 0.6
    assert yaw.min() < -170 and yaw.max() > 170


@pytest.mark.parametrize("pano_width", [512, 1024, 2048])
def test_sampler_respects_panorama_resolution(pano_width):
    rng = np.random.default_rng(pano_width)
    specs = [sample_view_params(rng, pano_width) for _ in range(500)]
    for s in specs:
        view_pixel = 1.0 / max(s.intr.fx, s.intr.fy)  # radians, at the principal point
        assert view_pixel >= 2 * math.pi / pano_width * (1 - 1e-9)
        assert _long_axis_focal(s.intr) >= 0.5 / math.tan(math.radians(60)) - 1e-9  # FoV <= 120
    long_sides = np.array([max(s.intr.width, s.intr.height) for s in specs])
    assert long_sides.min() >= (16 if pano_width < 1024 else 160)
    if pano_width == 2048:
        assert np.mean(long_sides == 320) > 0.5


def test_panorama_views_deterministic_and_picklable(tmp_path):
    rng = np.random.default_rng(0)
    paths = []
    for k in range(3):
        paths.append(tmp_path / f"pano{k}.png")
        Image.fromarray(_random_pano_uint8(rng, 512, 256)).save(paths[-1])
    ds = PanoramaViews(paths, num_views=7, seed=5, config=ViewConfig(long_side=64, min_long_side=32))
    items = [ds[i] for i in range(7)]
    assert sorted(ds.panorama_index(i) for i in range(3)) == [0, 1, 2]  # each once per epoch
    other = pickle.loads(pickle.dumps(PanoramaViews(paths, num_views=7, seed=5,
                                                    config=ViewConfig(long_side=64, min_long_side=32))))
    for i in (6, 2, 0):
        image, intr, source = other[i]
        assert np.array_equal(image, items[i][0]) and intr == items[i][1] and source == items[i][2]
        assert image.shape == (intr.height, intr.width, 3) and source.startswith("pano")
    assert PanoramaViews(paths, 7, seed=6).view_spec(0)[1].intr != ds.view_spec(0)[1].intr


@pytest.mark.skipif(not (SHARED / "panoramas" / "manifest.json").exists(), reason="shared panoramas absent")
def test_panorama_views_on_shared_panoramas():
    from wildcam.data.panorama_views import panorama_paths

    paths = panorama_paths(SHARED / "panoramas")
    assert len(paths) == 154 and all(p.exists() for p in paths)
    ds = PanoramaViews(paths[:3], num_views=3, seed=0)
    for image, intr, _ in (ds[i] for i in range(3)):
        assert image.shape == (intr.height, intr.width, 3) and image.std() > 1


# ---------------------------------------------------------------------------------------- augmentation
def _scene_points(rng: np.random.Generator, n: int = 20) -> np.ndarray:
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(1, 3, n)])


def _project(intr: Intrinsics, X: np.ndarray) -> np.ndarray:
    p = X @ intr.K.T
    return p / p[:, 2:]


def _ramp(width: int, height: int) -> np.ndarray:
    """Float image whose channels are x, y and x + y (linear, so bilinear resizes are exact)."""
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    return np.stack([xs, ys, xs + ys], axis=-1)


cameras = st.builds(
    lambda w, h, f, r, dx, dy: Intrinsics(f * w, f * w * r, (w - 1) / 2 + dx * w, (h - 1) / 2 + dy * h, w, h),
    st.integers(16, 90), st.integers(16, 90), st.floats(0.3, 3.0), st.floats(0.7, 1.4),
    st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
)


@settings(max_examples=60, deadline=None)
@given(intr=cameras, seed=st.integers(0, 2**32 - 1), convention=st.sampled_from(sorted(RESIZE_CONVENTIONS)))
def test_random_resize_crop_keeps_geometry(intr, seed, convention):
    """Under every resize convention: K' = T K, and the pixels moved by T."""
    rng = np.random.default_rng(seed)
    image = _ramp(intr.width, intr.height)
    out, out_intr, T = aug.random_resize_crop(image, intr, rng, convention=convention)
    assert out.shape == image.shape and out_intr.size == intr.size
    np.testing.assert_allclose(out_intr.K, T @ intr.K, atol=1e-9)
    assert out_intr.fx >= intr.fx - 1e-9 and out_intr.fy >= intr.fy - 1e-9  # only narrows the FoV
    # a scene point's pixel moves by T
    X = _scene_points(rng)
    np.testing.assert_allclose(_project(out_intr, X), _project(intr, X) @ T.T, atol=1e-7)
    # the incidence field at x' is the original one at T^-1 x'
    field = incidence_field(out_intr, dtype=np.float64)
    ys, xs = rng.integers(0, intr.height, 10), rng.integers(0, intr.width, 10)
    src = np.column_stack([xs, ys, np.ones(10)]) @ np.linalg.inv(T).T
    rays = src @ intr.K_inv.T
    np.testing.assert_allclose(field[ys, xs], rays / np.linalg.norm(rays, axis=1, keepdims=True), atol=1e-9)
    # the pixels moved by T as well (ramp content = source coordinates, away from the borders)
    src_all = np.stack([*np.meshgrid(np.arange(intr.width), np.arange(intr.height)), np.ones(image.shape[:2])], -1)
    src_all = src_all @ np.linalg.inv(T).T
    ok = (src_all[..., 0] >= 0) & (src_all[..., 0] <= intr.width - 1)
    ok &= (src_all[..., 1] >= 0) & (src_all[..., 1] <= intr.height - 1)
    np.testing.assert_allclose(out[..., 0][ok], src_all[..., 0][ok], atol=2e-3)
    np.testing.assert_allclose(out[..., 1][ok], src_all[..., 1][ok], atol=2e-3)


def test_the_conventions_draw_the_same_edit_and_differ_by_a_fraction_of_a_pixel():
    intr = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)
    image = _ramp(320, 240)
    edits = {c: aug.random_resize_crop(image, intr, np.random.default_rng(3), convention=c) for c in RESIZE_CONVENTIONS}
    half = edits["half_pixel"][1]
    for _, out_intr, _ in edits.values():
        assert out_intr.fx / half.fx == pytest.approx(1.0, abs=3 / 320)  # one enlarged pixel at most
        assert abs(out_intr.cx - half.cx) < 3.0
    with pytest.raises(ValueError, match="unknown resize convention"):
        aug.random_resize_crop(image, intr, np.random.default_rng(3), convention="nearest_corner")
    with pytest.raises(ValueError, match="bilinear"):
        aug.random_resize_crop(image, intr, np.random.default_rng(3), enlarge=cv2.INTER_CUBIC, convention="paper_code")


@settings(max_examples=25, deadline=None)
@given(intr=cameras, seed=st.integers(0, 2**32 - 1), long_side=st.integers(24, 120))
def test_train_resize_crop_composes_transforms(intr, seed, long_side):
    rng = np.random.default_rng(seed)
    image = _ramp(intr.width, intr.height)
    out, out_intr, T = aug.train_resize_crop(image, intr, rng, long_side=long_side)
    assert max(out.shape[:2]) == long_side and out.shape[:2] == (out_intr.height, out_intr.width)
    np.testing.assert_allclose(out_intr.K, T @ intr.K, rtol=1e-9, atol=1e-9)
    s = long_side / max(intr.size)
    assert out_intr.size == (round(intr.width * s), round(intr.height * s))  # aspect kept up to rounding


@settings(max_examples=30, deadline=None)
@given(intr=cameras, seed=st.integers(0, 2**32 - 1), long_side=st.integers(12, 60))
def test_zoom_crop_is_an_exact_resize_crop_at_full_resolution(intr, seed, long_side):
    rng = np.random.default_rng(seed)
    image = _ramp(intr.width, intr.height)
    out, out_intr, T = aug.zoom_crop(image, intr, rng, long_side=long_side)
    s = long_side / max(intr.size)
    assert out_intr.size == (round(intr.width * s), round(intr.height * s)) and out.shape[:2] == out_intr.size[::-1]
    np.testing.assert_allclose(out_intr.K, T @ intr.K, rtol=1e-9, atol=1e-9)
    # the focal grows by 1..2x relative to a plain resize to the same size (only narrows the FoV)
    plain = intr.resized(*out_intr.size)
    assert out_intr.fx >= plain.fx * (1 - 1e-9) and out_intr.fy >= plain.fy * (1 - 1e-9)
    assert out_intr.fx <= plain.fx * 2.0 * intr.width / (intr.width - 1) + 1e-9
    X = _scene_points(rng)
    np.testing.assert_allclose(_project(out_intr, X), _project(intr, X) @ T.T, atol=1e-7)


def test_soften_loses_detail_but_keeps_the_frame():
    noise = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    soft = aug.soften(noise, 2.0)
    assert soft.shape == noise.shape and soft.dtype == np.uint8
    assert soft.astype(float).std() < 0.7 * noise.astype(float).std()
    assert abs(soft.astype(float).mean() - noise.astype(float).mean()) < 3.0
    assert np.array_equal(aug.soften(noise, 1.0), noise)
    ramp = np.tile(np.arange(80, dtype=np.uint8), (60, 1))  # linear content survives in place
    assert np.abs(aug.soften(ramp, 2.0)[:, 2:-2].astype(int) - ramp[:, 2:-2]).max() <= 1
    with pytest.raises(ValueError, match="factor"):
        aug.soften(noise, 0.5)


def test_undistort_straightens_and_keeps_square_pixels():
    intr = Intrinsics(300.0, 300.0, 160.5, 119.0, 320, 240)
    dist = (-0.25, 0.08, 0.001, -0.0005, 0.0)
    image = np.full((240, 320, 3), 200, np.uint8)
    out, new = aug.undistort(image, intr, dist)
    assert out.shape == image.shape and new.fx == new.fy and new.size == intr.size
    assert (out[2:-2, 2:-2] > 0).all()  # alpha = 0: every pixel shows image content
    # a distorted image point maps through the new pinhole K to the point's true ray
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-0.3, 0.3, (20, 2)), np.ones(20)])  # inside the frame
    distorted, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), intr.K, np.asarray(dist))
    ideal = cv2.undistortPoints(distorted, intr.K, np.asarray(dist), P=new.K).reshape(-1, 2)
    np.testing.assert_allclose(ideal, _project(new, X)[:, :2], atol=1e-3)
    same, same_intr = aug.undistort(image, intr, (0.0, 0.0, 0.0, 0.0))
    assert same_intr == intr and np.array_equal(same, image)


@settings(max_examples=25, deadline=None)
@given(intr=cameras, seed=st.integers(0, 2**32 - 1))
def test_hflip_mirrors_rays(intr, seed):
    rng = np.random.default_rng(seed)
    image = _ramp(intr.width, intr.height)
    out, out_intr, T = aug.hflip(image, intr)
    M = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(out_intr.K, T @ intr.K @ M, atol=1e-9)
    np.testing.assert_array_equal(out[:, ::-1], image)
    X = _scene_points(rng)  # the mirrored scene point lands where T sends the original pixel
    np.testing.assert_allclose(_project(out_intr, X @ M), _project(intr, X) @ T.T, atol=1e-7)
    field, orig = incidence_field(out_intr), incidence_field(intr)
    np.testing.assert_allclose(field, orig[:, ::-1] @ M, atol=1e-6)


def test_augment_pipeline_is_deterministic_and_consistent():
    rng_img = np.random.default_rng(0)
    image = rng_img.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    intr = Intrinsics(150.0, 155.0, 101.0, 58.0, 200, 120)
    cfg = aug.AugmentConfig(long_side=64, p_flip=0.0)
    a = aug.augment_image(image, intr, np.random.default_rng(4), cfg)
    b = aug.augment_image(image, intr, np.random.default_rng(4), cfg)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert a[0].shape == (a[1].height, a[1].width, 3) and a[0].dtype == np.uint8
    np.testing.assert_allclose(a[1].K, a[2] @ intr.K, atol=1e-9)
    flipped = aug.augment_image(image, intr, np.random.default_rng(4), aug.AugmentConfig(long_side=64, p_flip=1.0))
    np.testing.assert_allclose(flipped[1].K, flipped[2] @ intr.K @ np.diag([-1.0, 1, 1]), atol=1e-9)


def test_photometric_jitter_and_no_shrink():
    image = np.random.default_rng(1).integers(0, 256, (40, 50, 3), dtype=np.uint8)
    cfg = aug.PhotometricConfig(p_gray=0.5, p_blur=0.5, p_noise=0.5, p_jpeg=0.5)
    for seed in range(5):
        out = aug.photometric_jitter(image, np.random.default_rng(seed), cfg)
        assert out.shape == image.shape and out.dtype == np.uint8
        assert np.array_equal(out, aug.photometric_jitter(image, np.random.default_rng(seed), cfg))
    with pytest.raises(ValueError, match="panorama"):
        aug.random_resize_crop(image, Intrinsics.from_fov(60, 50, 40), np.random.default_rng(0), (0.5, 1.0))


# ---------------------------------------------------------------------------------------- readers
def _write_image(path: Path, width: int, height: int, orientation: int | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = Image.fromarray(np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8))
    if orientation is None:
        img.save(path)
    else:
        exif = Image.Exif()
        exif[0x0112] = orientation
        img.save(path, exif=exif)
    return path


def test_read_manifest(tmp_path):
    for name in ("a.png", "b.png", "c.png"):
        _write_image(tmp_path / name, 40, 30)
    cam = {"width": 40, "height": 30, "fx": 35.0, "fy": 36.0, "cx": 19.5, "cy": 14.0}
    manifest = {"images": {
        "a.png": {**cam, "camera": "Cam One"},
        "b.png": {**cam, "dist": [0.0, 0.0, 0.0, 0.0], "camera": "Cam Two\x00"},
        "c.png": {**cam, "dist": [0.1, 0.0, 0.0, 0.0]},
    }}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    recs = read_manifest(tmp_path)
    assert [r.path.name for r in recs] == ["a.png", "b.png"]
    assert recs[0].intr == Intrinsics(35.0, 36.0, 19.5, 14.0, 40, 30) and recs[0].source == tmp_path.name
    assert not recs[1].distorted and recs[0].meta["camera"] == "Cam One"
    recs = read_manifest(tmp_path / "manifest.json", include_distorted=True, split_by="camera", source="m")
    assert [r.source for r in recs] == ["m/cam_one", "m/cam_two", "m/unknown"]
    assert recs[2].dist == (0.1, 0.0, 0.0, 0.0)


def test_read_colmap_converts_principal_point(tmp_path):
    model = tmp_path / "scene" / "sparse" / "0"
    model.mkdir(parents=True)
    (model / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "1 PINHOLE 640 480 500.0 510.0 320.0 240.0\n"
        "2 SIMPLE_PINHOLE 320 200 300.0 160.0 100.0\n"
        "3 SIMPLE_RADIAL 640 480 500.0 320.0 240.0 0.05\n"
        "4 OPENCV 640 480 500.0 501.0 321.0 241.0 0 0 0 0\n"
        "5 OPENCV_FISHEYE 640 480 300.0 300.0 320.0 240.0 0.1 0 0 0\n"
    )
    (model / "images.txt").write_text(
        "# Image list with two lines of data per image:\n"
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        "1 1 0 0 0 0 0 0 1 img1.jpg\n"
        "100.0 200.0 -1 300.5 10.0 7\n"
        "2 1 0 0 0 0 0 1 2 sub/img2.jpg\n"
        "\n"
        "3 1 0 0 0 0 0 0 3 img3.jpg\n"
        "\n"
        "4 1 0 0 0 0 0 0 4 img4.jpg\n"
        "\n"
        "5 1 0 0 0 0 0 0 5 img5.jpg\n"
        "\n"
    )
    (tmp_path / "scene" / "images").mkdir()
    recs = {r.path.name: r for r in read_colmap(model)}
    assert set(recs) == {"img1.jpg", "img2.jpg", "img4.jpg"}
    assert recs["img1.jpg"].intr == Intrinsics(500.0, 510.0, 319.5, 239.5, 640, 480)
    assert recs["img2.jpg"].intr == Intrinsics(300.0, 300.0, 159.5, 99.5, 320, 200)
    assert recs["img4.jpg"].intr.cx == 320.5 and not recs["img4.jpg"].distorted
    assert recs["img1.jpg"].path == tmp_path / "scene" / "images" / "img1.jpg"
    assert recs["img1.jpg"].source == "scene" and recs["img1.jpg"].meta["tvec"] == [0.0, 0.0, 0.0]
    # the inverse of Intrinsics.to_colmap
    assert recs["img1.jpg"].intr.to_colmap(1).split()[4:] == ["500.0", "510.0", "320.0", "240.0"]
    everything = {r.path.name: r for r in read_colmap(model, include_distorted=True)}
    assert everything["img3.jpg"].dist == (0.05, 0.0, 0.0, 0.0)
    assert everything["img5.jpg"].distorted and everything["img5.jpg"].meta["model"] == "OPENCV_FISHEYE"


def test_colmap_cameras_text_reads_back_exactly(tmp_path):
    from wildcam.camera import colmap_cameras_text
    from wildcam.data import read_colmap_cameras

    square = Intrinsics(523.3244956461826, 523.3244956461826, 319.5, 239.5, 640, 480)
    stretched = Intrinsics(700.125, 650.5, 301.25, 260.75, 640, 480)
    path = tmp_path / "cameras.txt"
    path.write_text(colmap_cameras_text([(square, "a b.jpg"), (stretched, "line\nbreak.png")]))
    cameras = read_colmap_cameras(path)
    assert cameras == {1: ("SIMPLE_PINHOLE", square, None), 2: ("PINHOLE", stretched, None)}
    text = path.read_text()
    assert "# camera 1: a b.jpg\n" in text and "# camera 2: line break.png\n" in text  # one comment line each


def test_read_kitti_odometry_and_raw(tmp_path):
    seq = tmp_path / "sequences" / "00"
    p0 = [718.856, 0, 607.1928, 0, 0, 718.856, 185.2157, 0, 0, 0, 1, 0]
    p2 = [718.856, 0, 607.1928, 45.38225, 0, 718.856, 185.2157, -0.1130887, 0, 0, 1, 0.003779761]
    (seq).mkdir(parents=True)
    (seq / "calib.txt").write_text("\n".join(f"P{k}: " + " ".join(map(str, p)) for k, p in
                                              [(0, p0), (1, p0), (2, p2), (3, p2)]) + "\nTr: " + "0 " * 12 + "\n")
    for k in range(2):
        _write_image(seq / "image_0" / f"{k:06d}.png", 124, 38)
    recs = read_kitti(seq / "image_0")
    assert len(recs) == 2 and recs[0].source == "kitti_cam0"
    assert recs[0].intr == Intrinsics(718.856, 718.856, 607.1928, 185.2157, 124, 38)

    day = tmp_path / "2011_09_26"
    (day).mkdir()
    (day / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
        "S_rect_02: 1.242000e+03 3.750000e+02\n"
        "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 "
        "1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n"
    )
    _write_image(day / "2011_09_26_drive_0001_sync" / "image_02" / "data" / "0000000000.png", 60, 20)
    recs = read_kitti(day / "2011_09_26_drive_0001_sync" / "image_02" / "data", source="raw")
    assert len(recs) == 1 and recs[0].meta["key"] == "P_rect_02"
    assert recs[0].intr == Intrinsics(721.5377, 721.5377, 609.5593, 172.854, 60, 20)


def test_read_table_csv_and_json(tmp_path):
    _write_image(tmp_path / "imgs" / "x.png", 50, 40)
    (tmp_path / "k.csv").write_text("file,fx,fy,cx,cy,width,height\nimgs/x.png,40,41,24.5,19.5,50,40\n")
    (tmp_path / "k2.csv").write_text("file, fx, fy, cx, cy\nimgs/x.png,40,41,25,20\n")
    (tmp_path / "k.json").write_text(json.dumps([{"file": "imgs/x.png", "fx": 40, "fy": 41, "cx": 24.5, "cy": 19.5}]))
    (tmp_path / "k2.json").write_text(json.dumps({"x.png": {"fx": 40, "fy": 41, "cx": 24.5, "cy": 19.5}}))
    expected = Intrinsics(40.0, 41.0, 24.5, 19.5, 50, 40)
    assert read_table(tmp_path / "k.csv")[0].intr == expected
    assert read_table(tmp_path / "k2.csv", convention="colmap")[0].intr == expected  # size from the header
    assert read_table(tmp_path / "k.json")[0].intr == expected
    rec = read_table(tmp_path / "k2.json", image_root=tmp_path / "imgs", source="table")[0]
    assert rec.intr == expected and rec.source == "table" and rec.path == tmp_path / "imgs" / "x.png"


def test_read_dataset_reads_each_layout_as_its_reader_does(tmp_path):
    from wildcam.data import read_dataset

    _write_image(tmp_path / "imgs" / "x.png", 50, 40)
    (tmp_path / "k.csv").write_text("file,fx,fy,cx,cy\nimgs/x.png,40,41,24.5,19.5\n")
    model = tmp_path / "sparse"
    model.mkdir()
    (model / "cameras.txt").write_text("1 PINHOLE 50 40 40 41 25 20\n")
    (model / "images.txt").write_text("1 1 0 0 0 0 0 0 1 x.png\n\n")
    table = read_dataset({"format": "table", "path": str(tmp_path / "k.csv"), "source": "mine"})
    colmap = read_dataset({"format": "colmap", "path": str(model), "images_dir": str(tmp_path / "imgs")})
    assert table == read_table(tmp_path / "k.csv", source="mine")
    assert colmap == read_colmap(model, images_dir=tmp_path / "imgs")
    assert table[0].intr == colmap[0].intr == Intrinsics(40.0, 41.0, 24.5, 19.5, 50, 40)


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ({"path": "k.csv"}, "an object with 'format' and 'path'"),
        ({"format": "xml", "path": "k.csv"}, "format must be one of"),
        ({"format": "table", "path": "k.csv", "images_dir": "x"}, "table takes"),
        ({"format": "colmap", "path": "none"}, "no such file or folder"),
        ({"format": "kitti", "path": "imgs"}, "cannot read it as kitti"),
        ({"format": "table", "path": "empty.csv"}, "no usable images in it"),
    ],
)
def test_read_dataset_says_what_is_wrong_with_a_spec(tmp_path, spec, says):
    from wildcam.data import read_dataset

    (tmp_path / "imgs").mkdir()
    (tmp_path / "empty.csv").write_text("file,fx,fy,cx,cy\n")
    spec = {k: (str(tmp_path / v) if k == "path" else v) for k, v in spec.items()}
    with pytest.raises(ValueError, match=re.escape(says)):
        read_dataset(spec)


def test_calibrated_images_resize_augment_and_exif(tmp_path):
    _write_image(tmp_path / "a.png", 80, 60)
    _write_image(tmp_path / "rot.jpg", 80, 60, orientation=6)  # stored 80x60, displayed 60x80
    cam = {"fx": 70.0, "fy": 70.0, "cx": 39.5, "cy": 29.5}
    displayed = {"fx": 70.0, "fy": 70.0, "cx": 29.5, "cy": 39.5}
    (tmp_path / "manifest.json").write_text(json.dumps({"images": {
        "a.png": {"width": 80, "height": 60, **cam},
        "rot.jpg": {"width": 60, "height": 80, **displayed},
    }}))
    recs = read_manifest(tmp_path)
    plain = CalibratedImages(recs, long_side=40)
    image, intr, source = plain[1]
    assert image.shape == (40, 30, 3) and intr == Intrinsics(35.0, 35.0, 14.5, 19.5, 30, 40)
    assert source == tmp_path.name
    ds = CalibratedImages(recs, long_side=40, augmentation=aug.AugmentConfig(), seed=3, num_samples=4)
    items = [ds[i] for i in range(4)]
    assert all(im.shape == (k.height, k.width, 3) and max(im.shape[:2]) == 40 for im, k, _ in items)
    assert items[0][1] != items[2][1]  # same record, another epoch, another augmentation
    again = CalibratedImages(recs, long_side=40, augmentation=aug.AugmentConfig(), seed=3, num_samples=4)[2]
    assert np.array_equal(again[0], items[2][0]) and again[1] == items[2][1]
    # K given for the stored (not displayed) orientation is refused rather than guessed
    bad = [type(recs[1])(recs[1].path, Intrinsics(70.0, 70.0, 39.5, 29.5, 80, 60), "s")]
    with pytest.raises(ValueError, match="EXIF"):
        CalibratedImages(bad)[0]
    with pytest.raises(IndexError):
        ds[4]


@pytest.mark.skipif(not (SHARED / "calibrated").is_dir(), reason="shared calibrated data absent")
def test_load_shared_sources():
    sources = load_shared_sources(SHARED / "calibrated")
    assert "tum_fr3_long_office" in sources and "kitti_odometry_gray" in sources
    assert "tum_fr2_desk" not in sources and "phone_fox" not in sources  # distorted throughout
    assert len([s for s in sources if s.startswith("exif_consumer/")]) >= 5
    slam = {s for s in sources if s.startswith("slambook_mixed/")}
    assert len(slam) >= 2 and "slambook_mixed" not in sources
    for name, records in sources.items():
        assert records and all(r.source == name and not r.distorted for r in records)
        for r in records[:3]:
            with Image.open(r.path) as im:
                assert im.size == r.intr.size, r.path
    everything = load_shared_sources(SHARED / "calibrated", include_distorted=True)
    assert "tum_fr2_desk" in everything and all(r.distorted for r in everything["tum_fr2_desk"])
