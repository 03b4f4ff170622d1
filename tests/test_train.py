"""Training: exact targets on the output grid, a loss that is zero for a perfect field, and a
tiny run that checkpoints and resumes."""

from __future__ import annotations

import json
import math
import os
import re
import signal
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import faint_noise
from PIL import Image

import wildcam.train as training
import wildcam.training_data as training_data
from wildcam.camera import Intrinsics
from wildcam.incidence import incidence_field
from wildcam.model.preprocess import image_layout, output_grid_intrinsics
from wildcam.train import TrainConfig, field_loss, load_config, make_batch, stop_on_signal, train

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def test_targets_are_the_output_grid_field_and_padding_is_masked():
    a = Intrinsics(300.0, 310.0, 150.0, 100.0, 320, 200)
    b = Intrinsics(200.0, 200.0, 99.5, 149.5, 200, 300)
    samples = [(np.zeros((200, 320, 3), np.uint8), a), (np.zeros((300, 200, 3), np.uint8), b)]
    images, tangents, mask, grid_k = make_batch(samples, 256, 4)
    assert images.shape[-2:] == (256, 256)
    grid = output_grid_intrinsics(image_layout(320, 200, 256), a, 4)
    expected = incidence_field(grid, normalize=False)[..., :2]
    h, w = expected.shape[:2]
    assert np.allclose(tangents[0, :, :h, :w].permute(1, 2, 0).numpy(), expected, atol=1e-6)
    assert mask[0, 0, :40, :].all() and not mask[0, 0, 41:, :].any()  # 320x200 -> 256x160 -> 40 rows
    assert grid_k[0].tolist() == pytest.approx([grid.fx, grid.fy, grid.cx, grid.cy])


def test_loss_is_zero_for_the_true_field_and_grows_with_a_focal_error():
    intr = Intrinsics.from_fov(70.0, 320, 240)
    samples = [(np.zeros((240, 320, 3), np.uint8), intr)]
    _, tangents, mask, grid_k = make_batch(samples, 320, 4)
    cfg = TrainConfig()
    zero, parts = field_loss(tangents, tangents, mask, grid_k, cfg)
    assert float(zero) == pytest.approx(0.0, abs=1e-6)
    wrong, parts = field_loss(tangents * 1.1, tangents, mask, grid_k, cfg)
    assert parts["focal"] == pytest.approx(0.1, rel=1e-3)  # 10 % too-wide field: focal error 10 %
    assert float(wrong) > 0.1


def test_unknown_config_keys_are_rejected(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"steps": 3, "learning_rate": 1}))
    with pytest.raises(ValueError, match="learning_rate"):
        load_config(path)


@pytest.mark.parametrize(
    ("text", "suffix", "says"),
    [
        ('{"steps": "many"}', ".json", "config field steps must be int, got 'many'"),
        ('{"batch_size": 2.5}', ".json", "config field batch_size must be int"),
        ('{"freeze_encoder_bn": "yes"}', ".json", "config field freeze_encoder_bn must be bool"),
        ('{"lr": null}', ".json", "config field lr must be float"),
        ('{"train_sources": "cubefaces"}', ".json", "config field train_sources must be list[str]"),
        ('{"soften_range": [1, 2, 3]}', ".json", "config field soften_range must be tuple[float, float]"),
        ("[1, 2]", ".json", "one object of TrainConfig fields, got a list"),
        ('{"steps": 3', ".json", "not valid JSON at line 1"),
        ("steps: [", ".yaml", "not valid YAML at line 1"),
    ],
)
def test_a_config_of_the_wrong_shape_or_types_is_refused_in_one_line(tmp_path, text, suffix, says):
    path = tmp_path / f"c{suffix}"
    path.write_text(text)
    with pytest.raises(ValueError) as caught:
        load_config(path)
    assert says in str(caught.value) and "\n" not in str(caught.value)


def test_a_config_keeps_what_json_gives_for_its_optional_and_tuple_fields(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"steps": 3, "lr": 1, "max_minutes": None, "soften_range": [1.2, 1.8],
                                "network_options": {"global_slope": True}}))
    cfg = load_config(path)
    assert cfg.lr == 1 and cfg.max_minutes is None and cfg.soften_range == (1.2, 1.8)
    assert cfg.network_options == {"global_slope": True}


def test_training_refuses_a_config_built_in_python_with_a_wrong_type(tmp_path):
    with pytest.raises(ValueError, match="config field steps must be int"):
        train(TrainConfig(out_dir=str(tmp_path), steps="3"))  # type: ignore[arg-type]
    assert not (tmp_path / "lite0").exists()


def test_a_run_whose_data_or_device_is_missing_stops_before_making_its_folder(tmp_path):
    panoramas = tmp_path / "panoramas"
    panoramas.mkdir()

    def refused(says: str, **options: Any) -> None:
        cfg = TrainConfig(out_dir=str(tmp_path / "runs"), steps=1, **options)
        with pytest.raises(ValueError, match=re.escape(says)):
            train(cfg)
        assert not (tmp_path / "runs").exists()

    refused("no such folder", panorama_root=str(tmp_path / "none"))
    refused("no panoramas in it", panorama_root=str(panoramas))
    Image.fromarray(np.zeros((32, 64, 3), np.uint8)).save(panoramas / "p.jpg")
    refused("leaves none to train on", panorama_root=str(panoramas))
    Image.fromarray(np.zeros((32, 64, 3), np.uint8)).save(panoramas / "q.jpg")
    refused("train_sources ['cubefaces']: no source with usable photos", panorama_root=str(panoramas),
            calibrated_root=str(tmp_path), train_sources=["cubefaces"])
    if not torch.cuda.is_available():
        refused("sees no CUDA device", panorama_root=str(panoramas), train_sources=[], device="cuda")


def test_view_options_reach_the_rendered_views(tmp_path):
    from wildcam.train import TrainingStream, view_config

    path = tmp_path / "c.json"
    path.write_text(json.dumps({"view_options": {"p_stretch": 1.0, "stretch_range": [0.5, 0.5]}}))
    cfg = load_config(path)
    vc = TrainingStream(cfg, [], []).view_config
    assert vc.p_stretch == 1.0 and vc.stretch_range == (0.5, 0.5) and vc.p_offcentre == 0.3  # the rest default
    from wildcam.data.panorama_views import sample_view_params

    spec = sample_view_params(np.random.default_rng(0), 4096, vc)
    landscape = spec.intr.width >= spec.intr.height
    ratio = spec.intr.fy / spec.intr.fx if landscape else spec.intr.fx / spec.intr.fy
    assert ratio == pytest.approx(0.5)
    with pytest.raises(ValueError, match="unknown view_options"):
        view_config({"p_strech": 0.5})


@pytest.mark.skipif(not (SHARED / "panoramas").is_dir(), reason="shared panoramas not present")
def test_tiny_run_checkpoints_and_resumes(tmp_path):
    torch.set_num_threads(2)
    cfg = TrainConfig(
        name="tiny", out_dir=str(tmp_path), panorama_root=str(SHARED / "panoramas"),
        calibrated_root=str(SHARED / "calibrated"), steps=2, batch_size=2, long_sides=[128], val_every=10**6,
        val_images_per_source=1, val_views=2, pano_max_width=1024, inference_long_side=160,
    )
    checkpoint = train(cfg)
    state = torch.load(checkpoint, weights_only=True)
    assert state["step"] == 2 and state["images_seen"] == 4
    # the weights' card says which long side they are run at
    card = json.loads((tmp_path / "tiny" / "model.json").read_text())
    assert card["meta"]["long_side"] == 160
    train(replace(cfg, steps=3))
    assert torch.load(checkpoint, weights_only=True)["step"] == 3
    log = [json.loads(line) for line in (tmp_path / "tiny" / "log.jsonl").read_text().splitlines()]
    assert all("images_seen" in record for record in log)


def test_extra_datasets_are_trained_on_in_any_layout(tmp_path, monkeypatch):
    """A COLMAP model's photos join the training photos (and a run draws them); a source given
    by its camera (``folder/camera``) is trained on as validation leaves it out."""
    from wildcam.train import training_inputs

    panoramas = tmp_path / "panoramas"
    panoramas.mkdir()
    for name in ("p.jpg", "q.jpg"):
        Image.fromarray(np.zeros((32, 64, 3), np.uint8)).save(panoramas / name)
    model = tmp_path / "scene" / "sparse" / "0"
    model.mkdir(parents=True)
    (tmp_path / "scene" / "images").mkdir()
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)).save(
        tmp_path / "scene" / "images" / "a.png")
    (model / "cameras.txt").write_text("1 PINHOLE 80 60 70 70 40 30\n")
    (model / "images.txt").write_text("1 1 0 0 0 0 0 0 1 a.png\n\n")
    cfg = TrainConfig(out_dir=str(tmp_path / "runs"), panorama_root=str(panoramas), calibrated_root=str(tmp_path),
                      train_sources=[], extra_datasets=[{"format": "colmap", "path": str(model)}])
    _, _, calibrated = training_inputs(cfg)
    assert [(r.path.name, r.intr) for r in calibrated] == [("a.png", Intrinsics(70.0, 70.0, 39.5, 29.5, 80, 60))]
    loaded: list[str] = []
    load = training_data.load_image
    monkeypatch.setattr(training_data, "load_image", lambda path: loaded.append(Path(path).name) or load(path))
    checkpoint = train(replace(cfg, name="extra", steps=1, batch_size=2, long_sides=[64], p_calibrated=1.0,
                               val_every=10**6, val_views=1, inference_long_side=64, pano_max_width=64))
    assert torch.load(checkpoint, weights_only=True)["images_seen"] == 2 and loaded == ["a.png"]
    with pytest.raises(ValueError, match="dataset .*none: no such file or folder"):
        training_inputs(replace(cfg, extra_datasets=[{"format": "colmap", "path": str(tmp_path / "none")}]))
    if (SHARED / "calibrated" / "exif_consumer" / "manifest.json").is_file():
        shared = replace(cfg, calibrated_root=str(SHARED / "calibrated"), extra_datasets=[])
        iphone = ["exif_consumer/apple_iphone_6"]
        assert {r.source for r in training_inputs(replace(shared, train_sources=iphone))[2]} == set(iphone)


def test_a_signal_inside_stop_on_signal_is_a_request_and_the_handler_comes_back():
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signal() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested and stop.signal_name == "SIGTERM"
        # the first signal put the previous handler back: a second one would act at once
        assert signal.getsignal(signal.SIGTERM) is before
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.skipif(not (SHARED / "panoramas").is_dir(), reason="shared panoramas not present")
def test_a_terminated_run_saves_its_step_and_resumes_from_it(tmp_path, monkeypatch):
    torch.set_num_threads(2)
    cfg = TrainConfig(
        name="stopped", out_dir=str(tmp_path), panorama_root=str(SHARED / "panoramas"),
        calibrated_root=str(SHARED / "calibrated"), steps=50, batch_size=1, long_sides=[96], val_every=10**6,
        val_images_per_source=1, val_views=1, pano_max_width=512, inference_long_side=96,
    )
    loss = training.field_loss

    def loss_then_terminate(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives during the first step
        return loss(*args, **kwargs)

    monkeypatch.setattr(training, "field_loss", loss_then_terminate)
    checkpoint = train(cfg)
    state = torch.load(checkpoint, weights_only=True)
    assert state["step"] == 1 and state["images_seen"] == 1
    assert (tmp_path / "stopped" / "model.pt").exists()
    monkeypatch.setattr(training, "field_loss", loss)
    train(replace(cfg, steps=2))
    assert torch.load(checkpoint, weights_only=True)["step"] == 2


def test_wide_views_are_softened_and_keep_their_intrinsics():
    import cv2

    from wildcam.data.augment import PhotometricConfig
    from wildcam.data.panorama_views import panorama_paths
    from wildcam.train import TrainingStream

    root = SHARED / "panoramas"
    if not (root / "manifest.json").is_file():
        pytest.skip("shared panoramas are absent")
    cfg = TrainConfig(panorama_root=str(root), pano_max_width=1024, batch_size=1, long_sides=[160],
                      max_view_upsampling=1.15)
    identity = PhotometricConfig(brightness=0.0, contrast=0.0, saturation=0.0, gamma=(1.0, 1.0), p_gray=0.0,
                                 p_blur=0.0, p_noise=0.0, p_jpeg=0.0)
    streams = [TrainingStream(replace(cfg, soften_wide_views=p), panorama_paths(root)[:4], []) for p in (0.0, 1.0)]
    for stream in streams:
        stream.photometric = identity
    sharpness = lambda img: cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var()  # noqa: E731
    softened = 0
    for step in range(6):
        (_, [(plain, k0)]), (_, [(soft, k1)]) = (s.batch(step) for s in streams)
        assert k0 == k1 and plain.shape == soft.shape  # the same view, geometry untouched
        fov = np.degrees(2 * np.arctan(0.5 * max(k0.width, k0.height) / max(k0.fx, k0.fy)))
        if fov >= 90:
            assert sharpness(soft) < sharpness(plain)
            softened += 1
    assert softened > 0  # coarse panoramas only give wide views


def test_global_slope_starts_as_no_change_and_draws_a_centred_linear_field(tmp_path):
    from wildcam.model import IncidenceNet
    from wildcam.model.weights import save_network
    from wildcam.train import initial_network

    base = IncidenceNet(pretrained=False, stride=4).eval()
    path = save_network(base, tmp_path / "base.pt")
    net = initial_network(TrainConfig(init_weights=str(path), network_options={"global_slope": True})).eval()
    x = torch.randn(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.allclose(net.forward_tangents(x), base.forward_tangents(x), atol=1e-5)
        net.slope[-1].bias.copy_(torch.tensor([0.6, 0.3]))
        added = net.forward_tangents(x) - base.forward_tangents(x)
    # cell (i, j) stands for input pixel ((j + 0.5) 4 - 0.5, (i + 0.5) 4 - 0.5); centre (47.5, 31.5); half long side 48
    cols = ((torch.arange(24) + 0.5) * 4 - 0.5 - 47.5) / 48
    rows = ((torch.arange(16) + 0.5) * 4 - 0.5 - 31.5) / 48
    assert torch.allclose(added[0, 0], 0.6 * cols[None, :].expand(16, 24), atol=1e-5)
    assert torch.allclose(added[0, 1], 0.3 * rows[:, None].expand(16, 24), atol=1e-5)


def test_global_slope_centres_on_the_valid_image_not_the_padding():
    from wildcam.model import IncidenceNet

    net = IncidenceNet(pretrained=False, stride=4, global_slope=True).eval()
    with torch.no_grad():
        net.slope[-1].bias.copy_(torch.tensor([0.0, 1.0]))
        x = torch.randn(1, 3, 64, 96)
        plain = IncidenceNet(pretrained=False, stride=4).eval()
        plain.load_state_dict({k: v for k, v in net.state_dict().items() if not k.startswith("slope.")})
        added = net.forward_tangents(x, torch.tensor([[96.0, 40.0]])) - plain.forward_tangents(x)
    # a 96x40 image padded to 96x64: its centre row is y = 19.5, not the padded 31.5
    rows = ((torch.arange(16) + 0.5) * 4 - 0.5 - 19.5) / 48
    assert torch.allclose(added[0, 1], rows[:, None].expand(16, 24), atol=1e-5)


def test_coord_channels_start_as_no_change_and_then_see_the_valid_image(tmp_path):
    from wildcam.model import IncidenceNet
    from wildcam.model.weights import save_network
    from wildcam.train import initial_network

    base = IncidenceNet(pretrained=False, stride=4).eval()
    path = save_network(base, tmp_path / "base.pt")
    net = initial_network(TrainConfig(init_weights=str(path), network_options={"coord_channels": True})).eval()
    x = torch.randn(2, 3, 64, 96)
    valid = torch.tensor([[96.0, 64.0], [96.0, 40.0]])
    with torch.no_grad():
        assert torch.allclose(net.forward_tangents(x, valid), base.forward_tangents(x), atol=1e-5)
        for conv in net.coords:
            conv.weight.normal_()
        net.head[-1].weight.normal_(std=0.1)  # trained-size outputs (they start near zero)
        same_pixels = torch.cat([x[:1], x[:1]])
        out = net.forward_tangents(same_pixels, valid)
    # the same pixels with another valid size: the coordinates differ, so does the field
    assert not torch.allclose(out[0], out[1], atol=1e-4)


def test_cell_coordinates_are_zero_at_the_centre_and_one_at_the_long_side_ends():
    from wildcam.model.network import cell_coordinates

    uv = cell_coordinates(torch.tensor([[8.0, 4.0]]), (2, 8), 1)  # the top two rows of an 8x4 image
    assert uv.shape == (1, 2, 2, 8)
    assert torch.allclose(uv[0, 0, 0], (torch.arange(8) - 3.5) / 4)
    assert torch.allclose(uv[0, 1, :, 0], (torch.arange(2) - 1.5) / 4)


def test_network_options_may_only_add_modules(tmp_path):
    from wildcam.model import IncidenceNet
    from wildcam.model.weights import save_network
    from wildcam.train import initial_network

    path = save_network(IncidenceNet(pretrained=False, stride=4), tmp_path / "base.pt")
    with pytest.raises(ValueError, match="change modules"):
        initial_network(TrainConfig(init_weights=str(path), network_options={"head_channels": 32}))


def _write_panorama(path, width):
    from PIL import Image

    Image.new("RGB", (width, width // 2), (90, 120, 150)).save(path)
    return path


def _view_fovs(stream, n=3000, long_side=320):
    """``[(panorama index, FoV across the long side in degrees)]`` of ``n`` views at 4:3."""
    import math

    rng = np.random.default_rng(5)
    out = []
    for _ in range(n):
        k, spec = stream.view_spec(rng, long_side, 4 / 3)
        fov = math.degrees(2 * math.atan(0.5 * max(spec.intr.width, spec.intr.height) / spec.intr.fx))
        out.append((k, fov))
    return out


def test_view_fovs_say_what_the_panoramas_resolutions_allow(tmp_path):
    """A 1024-px panorama under ``max_view_upsampling`` 1.15 cannot give a 224-320 px view under
    60 degrees; a 4096-px one can (what ``scripts/pack_device_data.py`` checks of a pack)."""
    from wildcam.train import TrainingStream

    coarse, fine = _write_panorama(tmp_path / "coarse.png", 1024), _write_panorama(tmp_path / "fine.png", 4096)
    cfg = TrainConfig(max_view_upsampling=1.15)
    coarse_fovs = TrainingStream(cfg, [coarse], []).view_fovs(400)
    fine_fovs = TrainingStream(cfg, [fine], []).view_fovs(400)
    assert coarse_fovs.min() > 60.0
    assert np.mean(fine_fovs < 50.0) > 0.05
    np.testing.assert_array_equal(TrainingStream(cfg, [fine], []).view_fovs(400), fine_fovs)  # seeded


def test_a_rendered_view_is_the_one_view_spec_draws(tmp_path):
    """``_view`` renders what ``view_spec`` draws from the same generator (then flips it at random,
    which keeps the focal and the size)."""
    from wildcam.train import TrainingStream

    stream = TrainingStream(TrainConfig(max_view_upsampling=1.15), [_write_panorama(tmp_path / "p.png", 2048)], [])
    for seed in range(5):
        _, spec = stream.view_spec(np.random.default_rng(seed), 256, 1.5)
        image, intr = stream._view(np.random.default_rng(seed), 256, 1.5)
        assert image.shape[:2] == (spec.intr.height, spec.intr.width)
        assert (intr.fx, intr.fy, intr.cy) == (spec.intr.fx, spec.intr.fy, spec.intr.cy)
        assert intr.cx in (spec.intr.cx, spec.intr.width - 1 - spec.intr.cx)


def test_matching_panoramas_to_the_focal_keeps_narrow_views(tmp_path):
    """A coarse panorama redraws narrow views wider; drawing the focal first and rendering it from a
    panorama fine enough keeps the narrow end of ``fov_range`` (and only the fine panorama gives it)."""
    from wildcam.train import TrainingStream

    panoramas = [_write_panorama(tmp_path / "coarse.png", 1024), _write_panorama(tmp_path / "fine.png", 4096)]
    options = {"p_stretch": 0.0, "p_offcentre": 0.0}
    plain = TrainingStream(TrainConfig(max_view_upsampling=1.15, view_options=options), panoramas, [])
    matched = TrainingStream(
        TrainConfig(max_view_upsampling=1.15, match_panorama_to_fov=True, view_options=options), panoramas, []
    )
    assert matched.panorama_widths().tolist() == [1024.0, 4096.0]
    plain_fovs, matched_fovs = _view_fovs(plain), _view_fovs(matched)
    narrow = lambda views: np.mean([fov < 40 for _, fov in views])  # noqa: E731
    # log-uniform focal over 25-120 degrees: 24 % of the views under 40 degrees
    assert narrow(matched_fovs) > 0.2 > 0.15 > narrow(plain_fovs)
    assert all(k == 1 for k, fov in matched_fovs if fov < 60)  # 1024 px cannot render them at 279 px
    assert _view_fovs(matched, n=50) == matched_fovs[:50]  # deterministic given the seed


def test_a_predrawn_focal_is_used_as_drawn(tmp_path):
    from wildcam.data.panorama_views import ViewConfig, draw_focal_per_side, sample_view_params

    config = ViewConfig(p_stretch=0.0, p_offcentre=0.0)
    focal = draw_focal_per_side(np.random.default_rng(1), config)
    spec = sample_view_params(np.random.default_rng(2), 8192, config, focal=focal)
    side = spec.intr.width if spec.intr.width >= spec.intr.height else spec.intr.height
    assert spec.intr.fx == pytest.approx(focal * side)


def test_frozen_decoder_batch_norms_train_the_field_that_inference_computes():
    from wildcam.model import IncidenceNet
    from wildcam.train import _set_train_mode

    torch.manual_seed(0)
    net = IncidenceNet(pretrained=False, stride=4)
    with torch.no_grad():  # running statistics unlike any one batch's
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.normal_(std=0.5)
    x = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        inference = net.eval().forward_tangents(x)
        _set_train_mode(net, freeze_encoder_bn=True, freeze_decoder_bn=True)
        frozen = net.forward_tangents(x)
        _set_train_mode(net, freeze_encoder_bn=True)
        batch_statistics = net.forward_tangents(x)
    assert net.training
    assert torch.allclose(frozen, inference, atol=1e-6)
    assert not torch.allclose(batch_statistics, inference, atol=1e-3)


@pytest.mark.parametrize("balance", [False, True])
def test_balanced_sources_draw_each_camera_equally_often(tmp_path, monkeypatch, balance):
    """With ``balance_sources`` a source of one photo is drawn as often as a source of nine."""
    from wildcam.data.datasets import ImageRecord
    from wildcam.train import TrainingStream

    path = tmp_path / "grey.png"
    Image.fromarray(np.full((60, 80, 3), 128, np.uint8)).save(path)
    video = [ImageRecord(path, Intrinsics(100.0, 100.0, 39.5, 29.5, 80, 60), "video") for _ in range(9)]
    single = [ImageRecord(path, Intrinsics(200.0, 200.0, 39.5, 29.5, 80, 60), "exif/one")]
    drawn: list[float] = []

    def spy(image, intr, rng, config):
        drawn.append(intr.fx)
        return image, intr, None

    monkeypatch.setattr(training_data, "augment_image", spy)
    cfg = TrainConfig(p_calibrated=1.0, balance_sources=balance, batch_size=8, long_sides=[64])
    stream = TrainingStream(cfg, [], video + single)
    for step in range(50):
        stream.batch(step)
    share = drawn.count(200.0) / len(drawn)
    assert share == pytest.approx(0.5 if balance else 0.1, abs=0.07)


@pytest.mark.parametrize("p_edit", [0.0, 1.0])
def test_real_edit_probability_decides_whether_a_photo_keeps_its_camera(tmp_path, p_edit):
    """Unedited (``real_edit_probability`` 0), a photo keeps square pixels and its field of view
    (the batch's aspect crop aside); edited (1, the paper), every photo is stretched by U(1, 2)."""
    from wildcam.data.datasets import ImageRecord
    from wildcam.train import TrainingStream

    path = tmp_path / "photo.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)).save(path)
    camera = Intrinsics.from_fov(60.0, 320, 240)
    cfg = TrainConfig(p_calibrated=1.0, real_edit_probability=p_edit, batch_size=4, long_sides=[160])
    stream = TrainingStream(cfg, [], [ImageRecord(path, camera, "cam")])
    samples = [s for step in range(5) for s in stream.batch(step)[1]]
    aspects = [k.fy / k.fx for _, k in samples]
    if p_edit == 0.0:
        assert aspects == pytest.approx([1.0] * len(samples), abs=2e-3)  # rounding of the resize only
        assert all(k.fx == pytest.approx(camera.fx * 160 / 320, rel=5e-3) for _, k in samples)
    else:
        assert np.median([abs(math.log(a)) for a in aspects]) > 0.05  # log U(1, 2) / U(1, 2): median ~0.2


@pytest.mark.skipif(not (SHARED / "panoramas").is_dir(), reason="shared panoramas not present")
def test_batch_workers_make_the_same_batches_and_a_run_with_them_trains(tmp_path):
    """``data_workers`` changes who renders the batches, not what they are: batch ``step``
    depends only on the seed and the step (a worker's stream arrives without the caches)."""
    import pickle

    from wildcam.data.panorama_views import panorama_paths
    from wildcam.training_data import TrainingStream, training_batches

    cfg = TrainConfig(panorama_root=str(SHARED / "panoramas"), pano_max_width=256, batch_size=2,
                      long_sides=[64, 96], seed=5)
    stream = TrainingStream(cfg, panorama_paths(SHARED / "panoramas")[:3], [])
    here = list(training_batches(stream, 4, 2, 5))
    assert stream._pano_cache and not pickle.loads(pickle.dumps(stream))._pano_cache
    there = list(training_batches(stream, 4, 2, 5, workers=2))
    assert [b.step for b in here] == [b.step for b in there] == [2, 3, 4]
    for a, b in zip(here, there, strict=True):
        assert a.long_side == b.long_side and len(a) == len(b) == 2
        for name in ("images", "tangents", "mask", "grid_k", "valid_size"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name
    run = TrainConfig(
        name="workers", out_dir=str(tmp_path), panorama_root=str(SHARED / "panoramas"),
        calibrated_root=str(SHARED / "calibrated"), steps=1, batch_size=1, long_sides=[96], val_every=10**6,
        val_images_per_source=1, val_views=1, pano_max_width=512, inference_long_side=96, data_workers=1,
    )
    assert torch.load(train(run), weights_only=True)["step"] == 1
    with pytest.raises(ValueError, match="data_workers must be 0"):
        training.training_inputs(replace(run, data_workers=-1))


def test_the_weight_average_lives_on_the_trained_networks_device():
    """On a GPU the average must sit beside the network it follows (a resumed average comes from
    the CPU) and its eval copy, validated and shipped, too; the ``meta`` device stands in for CUDA."""
    from wildcam.model.network import IncidenceNet
    from wildcam.train import WeightAverage

    network = IncidenceNet.from_config({}).to("meta")
    resumed = {k: torch.zeros(v.shape, dtype=v.dtype) for k, v in network.state_dict().items()}
    for average in (WeightAverage(network, 0.9), WeightAverage(network, 0.9, resumed)):
        assert {v.device.type for v in average.state.values()} == {"meta"}
        average.update(network)  # a device mismatch would raise here
        copy = average.network()
        assert next(copy.parameters()).device.type == "meta" and not copy.training


@pytest.mark.skipif(not (SHARED / "panoramas").is_dir(), reason="shared panoramas not present")
def test_when_the_batch_workers_fail_the_batches_go_on_here(monkeypatch):
    """A worker killed, or shared memory full (the DataLoader raises RuntimeError): the remaining
    batches are made in this process, with a warning, and they are still the ones of their steps."""
    from wildcam.data.panorama_views import panorama_paths
    from wildcam.training_data import TrainingStream, training_batches

    class FailsAfterOne:
        def __init__(self, dataset: Any, **_: Any) -> None:
            self.dataset = dataset

        def __iter__(self) -> Any:
            yield self.dataset[0]
            raise RuntimeError("DataLoader worker (pid 1) exited unexpectedly")

    cfg = TrainConfig(panorama_root=str(SHARED / "panoramas"), pano_max_width=256, batch_size=1, long_sides=[64])
    stream = TrainingStream(cfg, panorama_paths(SHARED / "panoramas")[:2], [])
    expected = list(training_batches(stream, 4, 0, 3))
    monkeypatch.setattr(torch.utils.data, "DataLoader", FailsAfterOne)
    with pytest.warns(RuntimeWarning, match="making the batches here from step 1"):
        got = list(training_batches(stream, 4, 0, 3, workers=4))
    assert [b.step for b in got] == [0, 1, 2]
    assert all(torch.equal(a.images, b.images) for a, b in zip(expected, got, strict=True))


def test_validation_measures_how_far_the_field_follows_a_crop():
    """A network that draws one centred pinhole of a fixed field of view over whatever it sees
    (the global slope alone) reads a crop's focal shorter by the crop's fraction: crop exponent 1.
    A crop-invariant field would score 0 (``evaluate``'s ``crop_exponent``)."""
    from wildcam.data.augment import centred_crop
    from wildcam.model import IncidenceNet
    from wildcam.training_validation import CROP_CHECK_FRACTION, ValidationSet, evaluate

    image = faint_noise(480, 640)
    k = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    crop, crop_k, _ = centred_crop(image, k, CROP_CHECK_FRACTION)
    assert crop.shape[:2] == (336, 448)
    np.testing.assert_array_equal(crop, image[72:408, 96:544])
    assert (crop_k.fx, crop_k.cx, crop_k.cy) == (500.0, 223.5, 167.5)  # the focal kept, still centred
    small = centred_crop(image[:20, :20], Intrinsics(20.0, 20.0, 9.5, 9.5, 20, 20), 0.5)[0]
    assert small.shape[:2] == (16, 16)  # never under 16 px a side

    net = IncidenceNet(pretrained=False, global_slope=True).eval()
    with torch.no_grad():
        for parameter in net.head.parameters():
            parameter.zero_()
        net.slope[-1].weight.zero_()
        net.slope[-1].bias.copy_(torch.tensor([0.6, 0.6]))  # tangent 0.6 at half the long side
    truth = Intrinsics.from_fov(2 * math.degrees(math.atan(0.6)), 640, 480)
    result = evaluate(net, ValidationSet([("drawn", image, truth)]), long_side=160)
    assert result["e_f_simple"] < 0.02  # the whole image's pinhole is recovered ...
    assert result["crop_exponent"] == pytest.approx(1.0, abs=0.02)  # ... and the crop's shrinks with it
    assert result["per_source"]["drawn"]["crop_exponent"] == result["crop_exponent"]
