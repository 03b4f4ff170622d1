"""Tests of wildcam.model: weights, network shapes and rays, and the output-grid geometry."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.camera import Intrinsics
from wildcam.incidence import incidence_field
from wildcam.model import (
    EfficientNetLite0,
    ImageLayout,
    IncidenceNet,
    image_layout,
    imagenet_state_dict,
    intrinsics_to_original,
    load_imagenet_weights,
    output_grid_intrinsics,
    output_size,
    prepare_image,
    stack_prepared,
    valid_output_size,
)
from wildcam.model.efficientnet_lite import zero_pad
from wildcam.model.preprocess import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    MIN_RESIZED_SIDE,
    output_grid_transform,
    resize_for_network,
    turned_for_network,
)

ROOT = Path(__file__).resolve().parents[1]
DATA_DIRS = [ROOT / "shared" / "data" / "calibrated", ROOT.parent / "shared" / "data" / "calibrated"]

SIZES = [(1241, 376), (900, 1600), (640, 480)]  # KITTI-like, portrait phone, VGA


def _random_image(width: int, height: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def nets() -> dict[int, IncidenceNet]:
    return {s: IncidenceNet(pretrained=False, stride=s).eval() for s in (4, 8)}


# ---------------------------------------------------------------------------------- weights
def test_imagenet_weights_load_strictly() -> None:
    full = EfficientNetLite0(classifier=True)
    assert set(full.state_dict()) == set(imagenet_state_dict())  # same names, nothing extra
    load_imagenet_weights(full)
    encoder_only = EfficientNetLite0(head=False)
    load_imagenet_weights(encoder_only)  # drops _fc and the head by name, strict otherwise
    net = IncidenceNet(pretrained=True)
    ref = imagenet_state_dict()
    for name in ("_conv_stem.weight", "_blocks.15._project_conv.weight", "_bn1.running_var"):
        assert torch.equal(net.encoder.state_dict()[name], ref[name])
    assert not any(k.startswith("_fc.") for k in net.encoder.state_dict())


def test_strict_loading_rejects_mismatch() -> None:
    model = EfficientNetLite0()
    state = {k: v for k, v in imagenet_state_dict().items() if not k.startswith("_fc.")}
    state.pop("_blocks.3._bn1.running_mean")
    with pytest.raises(RuntimeError, match="Missing key"):
        model.load_state_dict(state, strict=True)


@pytest.mark.parametrize("head", [True, False])
def test_encoder_features(head: bool) -> None:
    enc = EfficientNetLite0(head=head).eval()
    with torch.no_grad():
        feats = enc(torch.zeros(1, 3, 96, 160))
    last = 1280 if head else 320
    assert [tuple(f.shape[1:]) for f in feats] == [(24, 24, 40), (40, 12, 20), (112, 6, 10), (last, 3, 5)]
    assert enc.channels == (24, 40, 112, last) and enc.strides == (4, 8, 16, 32)


def _real_photo() -> Path | None:
    for d in DATA_DIRS:
        path = d / "cubefaces" / "buluterol-threejs-textures__Bridge2_posz.jpg"
        if path.exists():
            return path
    return None


@pytest.mark.skipif(_real_photo() is None, reason="shared/data/calibrated not available")
def test_pretrained_classifier_on_real_photo() -> None:
    bgr = cv2.imread(str(_real_photo()))
    rgb = cv2.cvtColor(cv2.resize(bgr, (224, 224), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
    x = prepare_image(rgb, long_side=224).tensor[None]
    model = EfficientNetLite0(classifier=True)
    load_imagenet_weights(model)
    with torch.no_grad():
        probs = model.eval().classify(x).softmax(-1)[0]
    assert int(probs.argmax()) == 839  # ImageNet "suspension bridge": a footbridge on a lake
    assert float(probs.max()) > 0.5


# ---------------------------------------------------------------------------------- network
@pytest.mark.parametrize("stride", [4, 8])
@pytest.mark.parametrize("size", SIZES[:2])
def test_forward_shapes_and_unit_rays(nets: dict[int, IncidenceNet], stride: int, size: tuple[int, int]) -> None:
    prepared = [prepare_image(_random_image(*size, seed=i)) for i in range(2)]
    batch = stack_prepared(prepared)
    with torch.no_grad():
        rays = nets[stride](batch)
    wo, ho = output_size(prepared[0], stride)
    assert rays.shape == (2, 3, ho, wo)
    assert torch.allclose(rays.norm(dim=1), torch.ones(()), atol=1e-6)
    assert bool((rays[:, 2] > 0).all())


def test_forward_rejects_bad_input(nets: dict[int, IncidenceNet]) -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        nets[4](torch.zeros(1, 3, 100, 128))


def test_channels_last_matches_contiguous(nets: dict[int, IncidenceNet]) -> None:
    net = nets[4]
    x = stack_prepared([prepare_image(_random_image(640, 480), long_side=160)])
    with torch.no_grad():
        ref = net(x)
        net_cl = IncidenceNet.from_config(net.config).eval()
        net_cl.load_state_dict(net.state_dict(), strict=True)
        net_cl = net_cl.to(memory_format=torch.channels_last)
        out = net_cl(x.contiguous(memory_format=torch.channels_last))
    assert torch.allclose(out, ref, atol=1e-5)


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("pads", [(0, 1, 0, 1), (1, 2, 1, 2), (2, 0, 0, 3), (0, 0, 0, 0)])
def test_zero_pad_is_f_pad_in_the_inputs_memory_format(channels_last: bool, pads: tuple[int, int, int, int]) -> None:
    """The encoder's border-only zero padding gives F.pad's values and gradients, and keeps the
    input's memory format (a channels_last activation stays channels_last)."""
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(2, 5, 7, 6, generator=gen)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    a, b = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    ours, ref = zero_pad(a, *pads), torch.nn.functional.pad(b, pads)
    assert torch.equal(ours, ref)
    assert ours.is_contiguous(memory_format=torch.channels_last) == channels_last
    weight = torch.randn(ref.shape, generator=gen)
    (ours * weight).sum().backward()
    (ref * weight).sum().backward()
    assert torch.equal(a.grad, b.grad)


@pytest.mark.parametrize("stride", [4, 8])
def test_folded_batchnorm_computes_the_same_field(stride: int) -> None:
    """Every batch norm is folded away, the field is the same at several input sizes (with
    running statistics and affine parameters far from the identity), and the original network
    keeps its batch norms and its mode."""
    from wildcam.model import fold_batchnorm

    gen = torch.Generator().manual_seed(stride)
    net = IncidenceNet(pretrained=False, stride=stride).train()
    norms = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(norms) > 40
    with torch.no_grad():
        for m in norms:
            m.running_mean.copy_(torch.randn(m.num_features, generator=gen) * 0.5)
            m.running_var.copy_(torch.rand(m.num_features, generator=gen) * 2 + 0.2)
            m.weight.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
            m.bias.copy_(torch.randn(m.num_features, generator=gen) * 0.2)
    folded = fold_batchnorm(net)
    assert net.training and sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules()) == len(norms)
    assert not folded.training and not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    net.eval()
    for width, height in ((640, 480), (376, 1241)):
        x = stack_prepared([prepare_image(_random_image(width, height, seed=width), long_side=192)])
        with torch.no_grad():
            ref = net.forward_tangents(x)
            out = folded.forward_tangents(x.contiguous(memory_format=torch.channels_last))
        assert out.shape == ref.shape and torch.allclose(out, ref, rtol=1e-4, atol=1e-4 * float(ref.abs().max()))


def test_the_calibrators_network_is_folded_and_matches_the_loaded_one() -> None:
    from wildcam.calibrator import Calibrator
    from wildcam.model.weights import DEFAULT_WEIGHTS, load_network

    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("the shipped model is not built yet")
    cal = Calibrator()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in cal.network.modules())
    loaded, _ = load_network()
    image = cv2.cvtColor(cv2.imread(str(ROOT / "assets" / "sample.jpg")), cv2.COLOR_BGR2RGB)
    field, _ = cal.predict_fields([image])[0]
    x = stack_prepared([prepare_image(image, cal.long_side)])
    with torch.no_grad():
        ref = loaded(x.contiguous(memory_format=torch.channels_last)).permute(0, 2, 3, 1)[0].numpy()
    np.testing.assert_allclose(field, ref[: field.shape[0], : field.shape[1]], atol=1e-5)
    trained = IncidenceNet(pretrained=False)
    assert Calibrator(network=trained).network is trained  # a network being trained is used as it is


def test_training_step_runs() -> None:
    net = IncidenceNet(pretrained=False, stride=8, drop_path=0.1).train()
    x = torch.randn(2, 3, 64, 96)
    loss = net.forward_tangents(x).square().mean()
    loss.backward()
    grads = [p.grad for p in net.parameters() if p.requires_grad]
    assert all(g is not None for g in grads)


def test_config_rebuilds_and_size_budget(nets: dict[int, IncidenceNet]) -> None:
    net = nets[8]
    assert net.config["stride"] == 8 and json.loads(json.dumps(net.config)) == net.config  # plain python
    twin = IncidenceNet.from_config(dict(net.config))
    twin.load_state_dict(net.state_dict(), strict=True)
    fp16_bytes = sum(2 * t.numel() for t in nets[4].state_dict().values() if t.is_floating_point())
    assert fp16_bytes <= 10e6
    with pytest.raises(ValueError, match="unknown IncidenceNet option"):
        IncidenceNet(pretrained=False, decoder_width=64)
    with pytest.raises(ValueError, match="stride"):
        IncidenceNet(pretrained=False, stride=16)


# ---------------------------------------------------------------------------------- preprocessing
def test_prepare_image_layout_and_content() -> None:
    image = _random_image(1241, 376)
    prep = prepare_image(image)
    assert prep.original_size == (1241, 376)
    assert prep.resized_size == (320, 97) and prep.padded_size == (320, 128)
    assert prep.tensor.shape == (3, 128, 320) and prep.tensor.dtype == torch.float32
    resized = cv2.resize(image, (320, 97), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    expected = (resized - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)
    np.testing.assert_allclose(prep.tensor[:, :97].permute(1, 2, 0).numpy(), expected, atol=1e-6)
    assert bool((prep.tensor[:, 97:] == 0).all())
    assert prep.scale == (320 / 1241, 97 / 376)
    assert prep.layout == image_layout(1241, 376)
    portrait = prepare_image(_random_image(900, 1600), long_side=384)
    assert portrait.resized_size == (216, 384) and portrait.padded_size == (224, 384)
    with pytest.raises(ValueError, match="uint8"):
        prepare_image(image.astype(np.float32))
    with pytest.raises(ValueError, match="padded size"):
        stack_prepared([prep, portrait])


@pytest.mark.parametrize("size", [*SIZES, (333, 517), (8000, 16)])
def test_turned_input_is_the_turned_photos_layout(size: tuple[int, int]) -> None:
    """The photo's network input turned by 90 degrees has the turned photo's layout, and its
    cell-to-pixel map sends each cell to the turned photo's pixel that the photo's map sends
    the same (turned) cell to."""
    w, h = size
    layout, resized = resize_for_network(_random_image(w, h))
    turned_layout, turned = turned_for_network(layout, resized)
    assert turned_layout == image_layout(h, w)
    np.testing.assert_array_equal(turned, np.rot90(resized))
    stride = 4
    to_photo = np.linalg.inv(output_grid_transform(layout, stride))
    to_turned = np.linalg.inv(output_grid_transform(turned_layout, stride))
    wo, ho = (side / stride for side in layout.resized_size)
    for u, v in ((0.0, 0.0), (wo - 1, 0.0), (1.5, ho - 1)):
        x, y, _ = to_photo @ np.array([u, v, 1.0])
        # np.rot90 sends photo pixel (x, y) to (y, w - 1 - x), and grid cell (u, v) to (v, wo - 1 - u)
        xt, yt, _ = to_turned @ np.array([v, wo - 1 - u, 1.0])
        assert (xt, yt) == pytest.approx((y, w - 1 - x), abs=1e-9)
    with pytest.raises(ValueError, match="layout says"):
        turned_for_network(layout, turned)


def test_a_strip_keeps_a_short_side_the_network_can_see() -> None:
    # A 500:1 strip would shrink to 1 px across; its short side stays at MIN_RESIZED_SIDE (or the
    # photo's own side), with the per-axis scales recorded, so the output grid has cells on both axes.
    strip = image_layout(8000, 40)
    assert strip.resized_size == (320, MIN_RESIZED_SIDE) and strip.scale == (320 / 8000, MIN_RESIZED_SIDE / 40)
    assert min(valid_output_size(strip, 4)) >= 2
    assert image_layout(8000, 16).resized_size == (320, 16)
    assert image_layout(1241, 376).resized_size == (320, 97)  # ordinary aspects are unchanged
    cam = Intrinsics(9000.0, 9000.0, 3999.5, 19.5, 8000, 40)
    back = intrinsics_to_original(strip, output_grid_intrinsics(strip, cam, 4), 4)
    np.testing.assert_allclose(back.K, cam.K, rtol=0, atol=1e-9)


layouts = st.builds(
    image_layout,
    width=st.integers(8, 5000),
    height=st.integers(8, 5000),
    long_side=st.integers(64, 1024),
    multiple=st.sampled_from([8, 16, 32, 64]),
)


def _random_intrinsics(layout: ImageLayout, u: tuple[float, float, float, float]) -> Intrinsics:
    w, h = layout.original_size
    scale = max(w, h)
    return Intrinsics(
        fx=scale * (0.2 + 4.8 * u[0]),
        fy=scale * (0.2 + 4.8 * u[1]),
        cx=w * (-0.5 + 2 * u[2]),
        cy=h * (-0.5 + 2 * u[3]),
        width=w,
        height=h,
    )


unit = st.floats(0, 1, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(layout=layouts, stride=st.sampled_from([4, 8]), u=st.tuples(unit, unit, unit, unit))
def test_output_grid_round_trip(layout: ImageLayout, stride: int, u: tuple[float, float, float, float]) -> None:
    if layout.padded_size[0] % stride or layout.padded_size[1] % stride:
        with pytest.raises(ValueError, match="stride"):
            output_size(layout, stride)
        return
    cam = _random_intrinsics(layout, u)
    grid = output_grid_intrinsics(layout, cam, stride)
    assert grid.size == output_size(layout, stride)
    back = intrinsics_to_original(layout, grid, stride)
    assert back.size == cam.size
    np.testing.assert_allclose(back.K, cam.K, rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(layout=layouts, stride=st.sampled_from([4, 8]))
def test_valid_output_size_brute_force(layout: ImageLayout, stride: int) -> None:
    if layout.padded_size[0] % stride or layout.padded_size[1] % stride:
        return
    wo, ho = output_size(layout, stride)
    wr, hr = layout.resized_size
    centres_x = (np.arange(wo) + 0.5) * stride - 0.5
    centres_y = (np.arange(ho) + 0.5) * stride - 0.5
    assert valid_output_size(layout, stride) == (int((centres_x < wr - 0.5).sum()), int((centres_y < hr - 0.5).sum()))


def _bilinear(field: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Sample an ``(H, W, C)`` field at pixel positions; linear extrapolation past the edge."""
    h, w = field.shape[:2]
    x0 = np.clip(np.floor(xs).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(ys).astype(int), 0, h - 2)
    ax, ay = (xs - x0)[..., None], (ys - y0)[..., None]
    top = field[y0, x0] * (1 - ax) + field[y0, x0 + 1] * ax
    bottom = field[y0 + 1, x0] * (1 - ax) + field[y0 + 1, x0 + 1] * ax
    return top * (1 - ay) + bottom * ay


@pytest.mark.parametrize("stride", [4, 8])
@pytest.mark.parametrize("size", [*SIZES, (97, 61)])
def test_output_grid_field_is_original_field_at_cell_centres(stride: int, size: tuple[int, int]) -> None:
    width, height = size
    layout = image_layout(width, height, long_side=320)
    rng = np.random.default_rng(width)
    cam = _random_intrinsics(layout, tuple(rng.uniform(0, 1, 4)))
    grid = output_grid_intrinsics(layout, cam, stride)
    wo, ho = valid_output_size(layout, stride)
    predicted = incidence_field(grid, dtype=np.float64)[:ho, :wo]

    # Cell (j, i) -> canvas/resized pixel (j + 0.5) * stride - 0.5 -> original (u + 0.5) W / w_r - 0.5.
    (wr, hr) = layout.resized_size
    u = (np.arange(wo) + 0.5) * stride - 0.5
    v = (np.arange(ho) + 0.5) * stride - 0.5
    xs, ys = np.meshgrid((u + 0.5) * width / wr - 0.5, (v + 0.5) * height / hr - 0.5)
    original = incidence_field(cam, normalize=False, dtype=np.float64)  # linear in pixels: bilinear is exact
    sampled = _bilinear(original, xs, ys)
    sampled /= np.linalg.norm(sampled, axis=-1, keepdims=True)
    np.testing.assert_allclose(predicted, sampled, rtol=0, atol=1e-6)

    # The test has teeth: a grid whose cells sit at j * stride (no half-cell offset) fails it.
    shifted = _bilinear(
        original, *np.meshgrid(np.arange(wo) * stride * width / wr, np.arange(ho) * stride * height / hr)
    )
    shifted /= np.linalg.norm(shifted, axis=-1, keepdims=True)
    assert np.abs(shifted - predicted).max() > 1e-5


def test_a_batch_normalised_on_the_device_is_the_prepared_one():
    """``normalised_batch`` (uint8 to the device, normalised there) gives the very values of
    ``normalise_resized`` + ``stack_prepared``, padding zeros included, in channels-last memory;
    the calibrator's two ways to the network agree to the bit."""
    from wildcam.calibrator import Calibrator
    from wildcam.model.preprocess import normalise_resized, normalised_batch, resize_for_network

    pairs = [resize_for_network(_random_image(w, h, seed=w), 160) for w, h in ((640, 480), (630, 470), (500, 377))]
    layouts = [layout for layout, _ in pairs]
    assert len({layout.padded_size for layout in layouts}) == 1 and layouts[1].resized_size != layouts[0].resized_size
    batch = normalised_batch(pairs)
    expected = np.zeros((len(pairs), *batch.shape[2:], 3), np.float32)  # the NumPy formula, written out
    mean, std = np.float32(IMAGENET_MEAN), np.float32(IMAGENET_STD)
    for i, (layout, pixels) in enumerate(pairs):
        wr, hr = layout.resized_size
        expected[i, :hr, :wr] = (pixels.astype(np.float32) / 255.0 - mean) / std
    assert torch.equal(batch, torch.from_numpy(expected).permute(0, 3, 1, 2))
    assert torch.equal(batch, stack_prepared([normalise_resized(*pair) for pair in pairs]))
    assert batch.is_contiguous(memory_format=torch.channels_last) and batch.dtype == torch.float32
    with pytest.raises(ValueError, match="one padded size"):
        normalised_batch([pairs[0], resize_for_network(_random_image(480, 640), 160)])
    with pytest.raises(ValueError, match="the layout says"):
        normalised_batch([(pairs[0][0], pairs[0][1][:-1])])
    calibrator = Calibrator(network=IncidenceNet(pretrained=False).eval(), long_side=160)
    for (a, ka), (b, kb) in zip(calibrator.predict_resized(pairs),
                                calibrator.predict_prepared([normalise_resized(*pair) for pair in pairs]), strict=True):
        assert np.array_equal(a, b) and np.array_equal(ka, kb)
