"""Incidence field: K <-> rays round trips and the crop/resize invariance (paper Eq. 9)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.camera import Intrinsics
from wildcam.incidence import field_tangents, incidence_field, pixel_grid, rays_to_pixels


def test_rays_are_unit_and_forward():
    cam = Intrinsics(300, 320, 100.0, 80.0, 210, 170)
    field = incidence_field(cam)
    assert field.shape == (170, 210, 3) and field.dtype == np.float32
    assert np.allclose(np.linalg.norm(field, axis=-1), 1.0, atol=1e-6)
    assert (field[..., 2] > 0).all()


def test_principal_point_ray_is_the_optical_axis():
    cam = Intrinsics(300, 300, 20.0, 10.0, 41, 21)
    assert np.allclose(incidence_field(cam)[10, 20], [0, 0, 1])


@given(
    st.floats(50, 3000),
    st.floats(50, 3000),
    st.floats(-100, 700),
    st.floats(-100, 500),
    st.integers(4, 80),
    st.integers(4, 60),
)
@settings(max_examples=40)
def test_field_projects_back_to_every_pixel(fx, fy, cx, cy, w, h):
    cam = Intrinsics(fx, fy, cx, cy, w, h)
    pixels = rays_to_pixels(cam, incidence_field(cam, dtype=np.float64))
    xs, ys = pixel_grid(w, h)
    assert np.allclose(pixels[..., 0], xs, atol=1e-6 * max(w, abs(cx)))
    assert np.allclose(pixels[..., 1], ys, atol=1e-6 * max(h, abs(cy)))


def test_tangents_of_unnormalised_field():
    cam = Intrinsics(200, 250, 10.0, 5.0, 20, 12)
    t = field_tangents(incidence_field(cam) * 7.0)
    xs, ys = pixel_grid(20, 12)
    assert np.allclose(t[..., 0], (xs - 10.0) / 200, atol=1e-6)
    assert np.allclose(t[..., 1], (ys - 5.0) / 250, atol=1e-6)
    assert np.isnan(field_tangents(-incidence_field(cam))).all()


@given(
    st.floats(0.3, 3.0),
    st.floats(0.3, 3.0),
    st.integers(0, 40),
    st.integers(0, 40),
)
@settings(max_examples=40)
def test_field_invariant_under_resize_and_crop(sx, sy, x0, y0):
    """V'(x') = V(dK^-1 x'): the edited camera's ray at x' is the original ray of the same
    scene point, read at the pre-image of x' (sampled analytically)."""
    cam = Intrinsics(420.0, 400.0, 150.0, 110.0, 300, 220)
    resized = cam.scaled(sx, sy)
    edited = resized.cropped(x0, y0, 64, 48)
    delta = edited.K @ cam.K_inv
    field_edit = incidence_field(edited, dtype=np.float64)
    xs, ys = pixel_grid(64, 48)
    pre = np.linalg.inv(delta) @ np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    original_rays = cam.K_inv @ pre
    original_rays /= np.linalg.norm(original_rays, axis=0)
    assert np.allclose(field_edit.reshape(-1, 3), original_rays.T, atol=1e-9)


def test_integer_crop_equals_slicing_the_field():
    cam = Intrinsics(500, 520, 330.0, 250.0, 640, 480)
    full = incidence_field(cam)
    cropped = incidence_field(cam.cropped(100, 37, 200, 150))
    assert np.array_equal(cropped, full[37:187, 100:300])


def test_factor_two_resize_equals_averaging_pixel_pairs():
    """Halving the image: new pixel j covers old pixels 2j, 2j+1; its ray is their midpoint's."""
    cam = Intrinsics(500, 500, 320.0, 240.0, 640, 480)
    half = cam.resized(320, 240)
    xs, ys = pixel_grid(320, 240)
    mid_x, mid_y = 2 * xs + 0.5, 2 * ys + 0.5
    expected_tx = (mid_x - cam.cx) / cam.fx
    t = field_tangents(incidence_field(half, dtype=np.float64))
    assert np.allclose(t[..., 0], expected_tx, atol=1e-12)
    assert np.allclose(t[..., 1], (mid_y - cam.cy) / cam.fy, atol=1e-12)


def test_field_tangents_rejects_bad_shape():
    with pytest.raises(ValueError):
        field_tangents(np.zeros((4, 4)))
