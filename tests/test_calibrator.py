"""Calibrator: exact K bookkeeping from a perfect field, camera-model choice, batching, weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import faint_noise
from PIL import Image

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.camera_choice import choose_camera_model, quarter_turned_choice
from wildcam.incidence import incidence_field
from wildcam.model.preprocess import image_layout, output_grid_intrinsics
from wildcam.model.weights import DEFAULT_WEIGHTS, WeightsError, load_network, save_network
from wildcam.solvers import SolverResult


def turned_camera(intr: Intrinsics) -> Intrinsics:
    """The camera of the image turned by 90 degrees counter-clockwise (``np.rot90``): pixel
    ``(x, y)`` goes to ``(y, w - 1 - x)``."""
    return Intrinsics(intr.fy, intr.fx, intr.cy, intr.width - 1 - intr.cx, intr.height, intr.width)


class PerfectNet(torch.nn.Module):
    """Stands in for the network: outputs the exact field of a known camera on its output grid,
    or of ``turned`` (default: the known camera turned) for the image turned by 90 degrees."""

    stride = 4

    def __init__(self, intr: Intrinsics, long_side: int = 320, turned: Intrinsics | None = None) -> None:
        super().__init__()
        self.intr, self.long_side = intr, long_side
        self.turned = turned or turned_camera(intr)

    def forward(self, batch: torch.Tensor) -> torch.Tensor:
        for intr in (self.intr, self.turned):
            layout = image_layout(intr.width, intr.height, self.long_side)
            if layout.padded_size == (batch.shape[-1], batch.shape[-2]):
                break
        else:
            raise AssertionError(f"unexpected input {tuple(batch.shape)}")
        grid = output_grid_intrinsics(layout, intr, self.stride)
        assert (grid.width, grid.height) == (batch.shape[-1] // 4, batch.shape[-2] // 4)
        field = torch.from_numpy(incidence_field(grid)).permute(2, 0, 1)
        return field[None].expand(batch.shape[0], -1, -1, -1)


@pytest.mark.parametrize("size", [(640, 480), (1241, 376), (900, 1600), (333, 517)])
def test_perfect_field_gives_exact_k_in_original_pixels(size):
    w, h = size
    intr = Intrinsics(0.9 * w, 0.95 * w, 0.45 * w, 0.55 * h, w, h)
    cal = Calibrator(network=PerfectNet(intr, 320), long_side=320)
    image = faint_noise(h, w)
    result = cal.calibrate(image, "full", method="field")
    assert result.intrinsics.K == pytest.approx(intr.K, rel=1e-5)
    assert result.camera_model == "full"


def test_auto_picks_simple_for_a_genuine_camera_and_full_for_an_edited_one():
    genuine = Intrinsics.from_fov(60.0, 640, 480)
    edited = genuine.scaled(1.6, 1.1).cropped(150, 20, 640, 480)
    image = faint_noise(480, 640)
    for intr, expected in ((genuine, "simple"), (edited, "full")):
        cal = Calibrator(network=PerfectNet(intr, 320))
        assert cal.calibrate(image, "auto", method="field").camera_model == expected


def test_a_stretch_read_into_the_photos_shape_fails_the_quarter_turn_check():
    """A field stretched by its aspect alone keeps the full camera only when the turned photo's
    field is stretched too; a photo whose own field fits no simple camera then gets the turned
    photo's focal (the network's stretch of a portrait-shaped input, see quarter_turn_check)."""
    genuine = Intrinsics.from_fov(60.0, 480, 640)
    stretched = genuine.scaled(1.0, 1.6).cropped(0, 192, 480, 640)  # a stretch the pixels have
    image = faint_noise(640, 480)
    kept = Calibrator(network=PerfectNet(stretched)).calibrate(image, "auto", method="field")
    assert kept.camera_model == "full" and kept.evidence["quarter_turn"]["stretch_kept"]
    assert kept.intrinsics.K == pytest.approx(stretched.K, rel=1e-5)
    # the network reads the stretch into the upright photo only; the turned photo's field is square
    read_in = Calibrator(network=PerfectNet(stretched, turned=turned_camera(genuine)))
    for method in ("field", "fused"):
        result = read_in.calibrate(image, "auto", method=method)
        check = result.evidence["quarter_turn"]
        assert result.camera_model == "simple" and not check["stretch_kept"]
        assert check["aspect"] == pytest.approx(math.log(1.6), rel=1e-4) and check["turned_aspect"] < 1e-4
    # asked for, the cameras are the photo's own: no check
    for camera in ("full", "simple"):
        assert "quarter_turn" not in read_in.calibrate(image, camera, method="field").evidence
    # a photo whose own field fits no simple camera gets the turned photo's
    full = read_in.calibrate(image, "full", method="field").full
    thresholds = {"max_aspect_deviation": 0.4, "max_centre_deviation": 10.0}
    turned = read_in.turned_field(image)
    chosen, simple, check = quarter_turned_choice("full", full, None, lambda: turned, (480, 640), thresholds)
    assert chosen == "simple" and not check["stretch_kept"] and simple.extra["from_turned"]
    assert simple.intrinsics.K == pytest.approx(genuine.K, rel=1e-5)
    # a choice made for the principal point, or a simple one, is left alone (and nothing is turned)
    for choice, limits in (("full", {**thresholds, "max_centre_deviation": -1.0}), ("simple", thresholds)):
        assert quarter_turned_choice(choice, full, None, _never_called, (480, 640), limits) == (choice, None, None)
    # a landscape photo's stretch is the network's trained regime: left alone
    assert quarter_turned_choice("full", full, None, _never_called, (640, 480), thresholds) == ("full", None, None)


def test_shared_frames_stretch_must_survive_a_quarter_turn_too():
    genuine = Intrinsics.from_fov(60.0, 480, 640)
    stretched = genuine.scaled(1.0, 1.6).cropped(0, 192, 480, 640)
    frames = [faint_noise(640, 480, seed=v) for v in (0, 1)]
    kept = Calibrator(network=PerfectNet(stretched)).calibrate_shared(frames, "auto", method="field")
    assert kept.camera_model == "full" and kept.evidence["quarter_turn"]["stretch_kept"]
    read_in = Calibrator(network=PerfectNet(stretched, turned=turned_camera(genuine)))
    dropped = read_in.calibrate_shared(frames, "auto", method="field")
    assert dropped.camera_model == "simple" and not dropped.evidence["quarter_turn"]["stretch_kept"]


def _never_called():
    raise AssertionError("the turned photo's field was not needed")


def _result(intr: Intrinsics) -> SolverResult:
    return SolverResult(intr, "full", 0.9, 0.9, 1.0, 1, 0.01, 0.01, 0.01)


def test_choose_camera_model_thresholds():
    simple = _result(Intrinsics.from_fov(60.0, 640, 480))
    nearly = _result(Intrinsics(500, 520, 330.0, 250.0, 640, 480))
    stretched = _result(Intrinsics(500, 700, 319.5, 239.5, 640, 480))
    shifted = _result(Intrinsics(500, 500, 450.0, 239.5, 640, 480))
    assert choose_camera_model(nearly, simple) == "simple"
    assert choose_camera_model(stretched, simple) == "full"
    assert choose_camera_model(shifted, simple) == "full"
    assert choose_camera_model(None, simple) == "simple"
    assert choose_camera_model(nearly, None) == "full"


def test_batch_equals_single_calls():
    intr = Intrinsics.from_fov(70.0, 320, 240)
    cal = Calibrator(network=PerfectNet(intr, 320))
    images = [faint_noise(240, 320)] * 3
    batch = cal.calibrate_batch(images, "simple", method="field")
    single = cal.calibrate(images[0], "simple", method="field")
    assert all(r.intrinsics == single.intrinsics for r in batch)


def test_a_grey_pil_image_is_calibrated_like_its_file(tmp_path):
    intr = Intrinsics.from_fov(70.0, 320, 240)
    cal = Calibrator(network=PerfectNet(intr, 320))
    grey = Image.fromarray(faint_noise(240, 320)).convert("L")
    grey.save(tmp_path / "grey.png")
    from_memory = cal.calibrate(grey, "full", method="field")
    from_file = cal.calibrate(tmp_path / "grey.png", "full", method="field")
    assert from_memory.intrinsics == from_file.intrinsics
    assert cal.calibrate(np.asarray(grey), "full", method="field").intrinsics == from_file.intrinsics


def test_the_network_predicts_in_eval_mode_and_keeps_its_own():
    """A network left in training mode (fine-tuning) predicts in eval mode and is handed back in
    training mode; one in eval mode is not toggled."""
    seen = []

    class Recording(PerfectNet):
        def forward(self, batch: torch.Tensor) -> torch.Tensor:
            seen.append(self.training)
            return super().forward(batch)

    intr = Intrinsics.from_fov(60.0, 64, 48)
    cal = Calibrator(network=Recording(intr, 64), long_side=64)
    cal.network.train()
    cal.calibrate(faint_noise(48, 64), "full", method="field")
    assert seen == [False] and cal.network.training
    cal.network.eval()
    cal.calibrate(faint_noise(48, 64), "full", method="field")
    assert seen == [False, False] and not cal.network.training


def test_unknown_options_are_rejected():
    cal = Calibrator(network=PerfectNet(Intrinsics.from_fov(60.0, 64, 48), 64))
    with pytest.raises(ValueError, match="camera"):
        cal.calibrate(np.zeros((48, 64, 3), np.uint8), "fisheye")
    with pytest.raises(ValueError, match="method"):
        cal.calibrate(np.zeros((48, 64, 3), np.uint8), method="magic")
    with pytest.raises(ValueError, match="uint8"):
        cal.calibrate(np.zeros((48, 64), np.float32))


def test_shipped_weights_load_strictly_with_their_checksum():
    network, meta = load_network()
    assert not network.training
    assert DEFAULT_WEIGHTS.stat().st_size <= 10 * 2**20
    assert meta["images_seen"] > 0


def test_save_and_load_round_trip(tmp_path):
    network, _ = load_network()
    path = save_network(network, tmp_path / "copy.pt", {"note": "test"})
    again, meta = load_network(path)
    assert meta == {"note": "test"}
    for (k, a), (_, b) in zip(network.state_dict().items(), again.state_dict().items(), strict=True):
        assert torch.equal(a, b), k


def test_tampered_weights_fail_the_checksum(tmp_path):
    network, _ = load_network()
    path = save_network(network, tmp_path / "w.pt")
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="sha256"):
        load_network(path)


def _line_drawing(K: np.ndarray, R: np.ndarray, seed: int) -> np.ndarray:
    import cv2
    from test_vanishing import H, W, box_scene_segments

    segs = box_scene_segments(K, R, np.random.default_rng(seed), n_boxes=10)
    image = np.full((H, W, 3), 255, np.uint8)
    for x1, y1, x2, y2 in segs:
        p1, p2 = (round(x1 * 16), round(y1 * 16)), (round(x2 * 16), round(y2 * 16))
        cv2.line(image, p1, p2, (0, 0, 0), 1, cv2.LINE_AA, shift=4)
    return image


def test_shared_fused_calibration_pools_every_frames_vanishing_points():
    from test_vanishing import H, W, camera, rotation

    f = 520.0
    frames = [_line_drawing(camera(f), rotation(0.6 + 0.1 * k, -0.3, 0.05), k) for k in range(3)]
    biased = Intrinsics(1.3 * f, 1.3 * f, (W - 1) / 2, (H - 1) / 2, W, H)  # a field 30 % too long
    cal = Calibrator(network=PerfectNet(biased, 320))
    pooled_field = cal.calibrate_shared(frames, "simple", method="field")
    assert pooled_field.intrinsics.fx == pytest.approx(1.3 * f, rel=1e-4)
    fused = cal.calibrate_shared(frames, "simple")
    vps = [k for k, v in fused.evidence.items() if k.startswith("vanishing_points[") and v["used"]]
    assert len(vps) == 3 and fused.method == "fused"
    assert abs(fused.intrinsics.fx / f - 1) < 0.03  # the vanishing points outweigh the biased field
    only_vp = cal.calibrate_shared(frames, "simple", method="vp")
    assert abs(only_vp.intrinsics.fx / f - 1) < 0.03 and "field" not in only_vp.evidence
    with pytest.raises(ValueError, match="method"):
        cal.calibrate_shared(frames, method="magic")


def test_edited_photo_keeps_the_fields_aspect_and_centre_when_its_focal_is_fused():
    genuine = Intrinsics.from_fov(60.0, 640, 480)
    edited = genuine.scaled(1.6, 1.1).cropped(150, 20, 640, 480)
    image = faint_noise(480, 640)  # no lines: the evidence is the field and the prior
    cal = Calibrator(network=PerfectNet(edited, 320))
    as_field = cal.calibrate(image, "auto")
    assert as_field.camera_model == "full" and as_field.intrinsics.K == pytest.approx(edited.K, rel=1e-4)
    cal.full_focal = "fused"
    fused = cal.calibrate(image, "auto")
    k = fused.intrinsics
    assert fused.camera_model == "full" and (k.cx, k.cy) == pytest.approx((edited.cx, edited.cy), rel=1e-4)
    assert k.fy / k.fx == pytest.approx(edited.fy / edited.fx, rel=1e-4)
    field_focal, prior_focal = np.sqrt(edited.fx * edited.fy), Intrinsics.from_fov(60.0, 640, 480).fx
    assert min(field_focal, prior_focal) < np.sqrt(k.fx * k.fy) < max(field_focal, prior_focal)
    assert set(fused.evidence) >= {"prior", "field"} and np.isfinite(fused.focal_sigma)


def _solve(intr, model):
    return SolverResult(intr, model, 0.8, 0.8, 100.0, 10, 0.01, 0.01, 0.01)


def test_fuse_intrinsics_keeps_an_edited_photos_aspect_and_centre():
    from wildcam.calibrator import fuse_intrinsics
    from wildcam.fusion import FusionSettings

    full = _solve(Intrinsics(400.0, 600.0, 250.0, 260.0, 640, 480), "full")
    simple = _solve(Intrinsics(480.0, 480.0, 319.5, 239.5, 640, 480), "simple")
    settings = FusionSettings(field_sigma=0.05)
    edited, model, fused = fuse_intrinsics((640, 480), "full", full, simple, settings)
    assert model == "full" and (edited.cx, edited.cy) == (250.0, 260.0)
    assert edited.fy / edited.fx == pytest.approx(1.5)
    assert math.sqrt(edited.fx * edited.fy) == pytest.approx(fused.focal)
    genuine, model, _ = fuse_intrinsics((640, 480), "simple", full, simple, settings)
    assert model == "simple" and genuine.fx == genuine.fy and (genuine.cx, genuine.cy) == (319.5, 239.5)
    assert genuine.fx == pytest.approx(480.0, rel=0.05)  # a confident field dominates the prior
    prior_only, _, fused = fuse_intrinsics((640, 480), "simple", full, simple, settings, use_field=False)
    assert fused.used == ("prior",) and prior_only.fx == pytest.approx(Intrinsics.from_fov(60.0, 640, 480).fx, rel=1e-3)


def test_fuse_intrinsics_weights_the_fields_aspect_and_centre_towards_the_genuine_camera():
    from wildcam.calibrator import fuse_intrinsics
    from wildcam.fusion import FusionSettings

    full = _solve(Intrinsics(400.0, 600.0, 250.0, 260.0, 640, 480), "full")
    settings = FusionSettings(field_sigma=0.05, full_aspect_weight=0.5, full_centre_weight=0.5)
    k, model, _ = fuse_intrinsics((640, 480), "full", full, None, settings)
    assert model == "full" and k.fy / k.fx == pytest.approx(1.5**0.5)
    assert (k.cx, k.cy) == (pytest.approx(0.5 * (250.0 + 319.5)), pytest.approx(0.5 * (260.0 + 239.5)))


def test_simple_camera_falls_back_to_the_4dof_fit_when_no_centred_camera_fits():
    w, h = 1241, 376
    off_centre = Intrinsics(700.0, 760.0, 0.25 * w, 0.5 * h, w, h)  # principal point far off centre
    cal = Calibrator(network=PerfectNet(off_centre, 320), long_side=320)
    result = cal.calibrate(faint_noise(h, w), "simple", method="field")
    assert result.camera_model == "simple"
    assert result.simple.extra["from_full"] and "1-DoF" in result.simple.extra["simple_error"]
    assert result.intrinsics.fx == result.intrinsics.fy == pytest.approx(math.sqrt(700.0 * 760.0), rel=1e-4)
    assert (result.intrinsics.cx, result.intrinsics.cy) == ((w - 1) / 2, (h - 1) / 2)


def test_a_position_aware_network_is_given_each_image_s_unpadded_size():
    from wildcam.model import IncidenceNet
    from wildcam.model.preprocess import prepare_image

    torch.manual_seed(0)
    net = IncidenceNet(pretrained=False, stride=4, coord_channels=True).eval()
    with torch.no_grad():
        for conv in net.coords:
            conv.weight.normal_()
        net.head[-1].weight.normal_(std=0.1)
    cal = Calibrator(network=net, long_side=128)
    image = np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    rays, _ = cal.predict_fields([image])[0]
    prep = prepare_image(image, 128)  # 128x72, padded to 128x96
    with torch.no_grad():
        expected = net(prep.tensor[None], torch.tensor([[128.0, 72.0]]))[0].permute(1, 2, 0).numpy()
        padded_as_image = net(prep.tensor[None])[0].permute(1, 2, 0).numpy()
    assert rays.shape == (18, 32, 3)
    assert np.allclose(rays, expected[:18], atol=1e-5)
    assert not np.allclose(rays, padded_as_image[:18], atol=1e-3)


def test_auto_reads_no_edit_into_a_field_that_only_the_4dof_fit_matches():
    # a wide frame whose field no centred camera fits within the solver's threshold, though its
    # 4-DoF fit departs from a simple camera by less than the field's typical error: the simple
    # camera of that fit, as `--camera simple` answers, not "full" for want of a 1-DoF solve
    w, h = 1241, 376
    near_simple = Intrinsics(700.0, 730.0, 0.41 * w, 0.5 * h, w, h)
    result = Calibrator(network=PerfectNet(near_simple, 320), long_side=320).calibrate(
        faint_noise(h, w), "auto", method="field")
    assert result.camera_model == "simple" and result.simple.extra["from_full"]
    assert result.intrinsics.fx == pytest.approx(math.sqrt(700.0 * 730.0), rel=1e-4)
    assert (result.intrinsics.cx, result.intrinsics.cy) == ((w - 1) / 2, (h - 1) / 2)
    off_centre = Intrinsics(700.0, 760.0, 0.25 * w, 0.5 * h, w, h)  # departs: still an edit
    result = Calibrator(network=PerfectNet(off_centre, 320), long_side=320).calibrate(
        faint_noise(h, w), "auto", method="field")
    assert result.camera_model == "full" and result.simple is None


@pytest.mark.parametrize(("camera", "file_size"), [("full", (640, 480)), ("simple", (641, 481))])
def test_a_jpeg_decoded_smaller_gets_k_for_the_files_pixels(tmp_path, camera, file_size):
    """A JPEG decoded at 1/2 (over the pixel limit) is calibrated on its decoded pixels, and K
    comes back for the file: a perfect field of the decoded camera gives the file's K exactly
    (a simple camera centred on the file's frame), the evidence's focal in file pixels too."""
    from PIL import Image

    from wildcam.camera import resize_transform
    from wildcam.io import load_image

    w, h = file_size
    path = tmp_path / "big.jpg"
    Image.fromarray(faint_noise(h, w)).save(path, quality=95)
    item = load_image(path, max_pixels=w * h // 2, reduce_large_jpeg=True)
    assert item.decode_scale == 2 and item.file_size == (w, h)
    decoded = Intrinsics(0.45 * w, 0.45 * w, 0.24 * w, 0.26 * h, *item.size)
    if camera == "simple":
        decoded = Intrinsics(0.45 * w, 0.45 * w, (item.size[0] - 1) / 2, (item.size[1] - 1) / 2, *item.size)
    cal = Calibrator(network=PerfectNet(decoded, 320), long_side=320)
    result = cal.calibrate(item, camera, method="field")
    expected = decoded.transformed(resize_transform(2, 2), w, h)
    if camera == "simple":
        expected = Intrinsics(expected.fx, expected.fy, (w - 1) / 2, (h - 1) / 2, w, h)
    assert (result.intrinsics.width, result.intrinsics.height) == (w, h)
    assert result.intrinsics.K == pytest.approx(expected.K, rel=1e-5)
    assert result.evidence["decoded"]["scale"] == 2
    assert result.evidence["field"]["focal"] == pytest.approx(expected.fx, rel=1e-5)
    shared = cal.calibrate_shared([item, item], camera, method="field")
    assert shared.intrinsics.K == pytest.approx(expected.K, rel=1e-5)
