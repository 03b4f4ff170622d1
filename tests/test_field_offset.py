"""The network's field shift (wildcam.model.field_offset): the table, and the calibrator undoing it
on the 4-DoF solve."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import faint_noise
from test_calibrator import PerfectNet

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.model.field_offset import FieldOffset
from wildcam.model.preprocess import image_layout
from wildcam.model.weights import load_network
from wildcam.solvers import SolverResult


def test_the_table_interpolates_in_log_aspect_and_holds_past_its_ends():
    table = FieldOffset(320, (0.5, 2.0), (-10.0, 10.0), (4.0, -4.0))
    assert table.at((320, 320)) == pytest.approx((0.0, 0.0))  # log 1 is half way between log 0.5 and log 2
    assert table.at((320, 160)) == pytest.approx((10.0, -4.0))
    assert table.at((320, 97)) == pytest.approx((10.0, -4.0))  # 3.3:1, past the end
    assert table.at((90, 320)) == pytest.approx((-10.0, 4.0))
    w, h = 320, round(320 / math.sqrt(2.0))  # a quarter of the way in log aspect
    assert table.at((w, h))[0] == pytest.approx(-10.0 + 20.0 * (math.log(w / h) - math.log(0.5)) / math.log(4.0))


def test_a_card_round_trips_and_a_card_without_one_gives_none():
    table = FieldOffset(320, (0.75, 1.0, 4 / 3), (-7.0, 13.0, 15.0), (38.0, 28.0, 9.0))
    assert FieldOffset.from_card({"field_offset": {**table.to_card(), "views_per_aspect": 120}}) == table
    assert FieldOffset.from_card({"fusion": {}}) is None


@pytest.mark.parametrize(
    "aspects, dx, dy",
    [((), (), ()), ((1.0, 2.0), (1.0,), (1.0, 2.0)), ((2.0, 1.0), (0.0, 0.0), (0.0, 0.0)),
     ((1.0, 1.0), (0.0, 0.0), (0.0, 0.0)), ((0.0,), (0.0,), (0.0,)), ((1.0,), (math.nan,), (0.0,))],
)
def test_malformed_tables_are_refused(aspects, dx, dy):
    with pytest.raises(ValueError, match="field offset"):
        FieldOffset(320, aspects, dx, dy)


def test_a_4dof_solve_moves_by_minus_the_shift_in_photo_pixels_at_the_measured_long_side_only():
    table = FieldOffset(320, (4 / 3,), (16.0,), (-8.0,))
    assert table.photo_shift((640, 480), 320) == pytest.approx((32.0, -16.0))
    assert table.photo_shift((640, 480), 448) == (0.0, 0.0)
    k = Intrinsics(500.0, 520.0, 330.0, 250.0, 640, 480)
    solve = SolverResult(k, "full", 0.8, 0.7, 100.0, 64, 0.01, 0.01, 0.001, extra={"valid_fraction": 1.0})
    moved = table.shifted(solve, 320)
    assert moved.intrinsics == Intrinsics(500.0, 520.0, 298.0, 266.0, 640, 480)
    assert moved.extra == {"valid_fraction": 1.0, "field_offset": pytest.approx((32.0, -16.0))}
    assert moved.inlier_ratio_x == solve.inlier_ratio_x and solve.intrinsics == k
    assert table.shifted(solve, 448) is solve


@pytest.mark.parametrize("size", [(640, 480), (1241, 376), (900, 1600)])
def test_a_network_that_shifts_its_field_gives_exact_k_once_the_shift_is_undone(size):
    w, h = size
    truth = Intrinsics(0.9 * w, 0.95 * w, 0.45 * w, 0.55 * h, w, h)
    shift = (12.0, -7.0)  # network pixels
    sx, sy = image_layout(w, h, 320).scale
    shifted = Intrinsics(truth.fx, truth.fy, truth.cx + shift[0] / sx, truth.cy + shift[1] / sy, w, h)
    cal = Calibrator(network=PerfectNet(shifted, 320), long_side=320)
    image = faint_noise(h, w)
    assert cal.calibrate(image, "full", method="field").intrinsics.K == pytest.approx(shifted.K, rel=1e-5)
    cal.field_offset = FieldOffset(320, (1.0,), (shift[0],), (shift[1],))
    # max(w, h) / 320 photo pixels per network pixel, as the table is measured; exact up to rounding
    result = cal.calibrate(image, "full", method="field")
    assert result.intrinsics.K == pytest.approx(truth.K, rel=1e-5, abs=0.01 * max(w, h) / 320)


def test_the_1dof_solve_keeps_the_field_as_predicted():
    w, h = 640, 480
    truth = Intrinsics(560.0, 560.0, (w - 1) / 2, (h - 1) / 2, w, h)
    shifted = Intrinsics(560.0, 560.0, truth.cx + 3.0, truth.cy - 2.0, w, h)  # small enough for a 1-DoF fit
    cal = Calibrator(network=PerfectNet(shifted, 320), long_side=320)
    cal.field_offset = FieldOffset(320, (1.0,), (1.5,), (-1.0,))
    field, cell_to_pixel = cal.predict_fields([faint_noise(h, w)])[0]
    _, full, simple = cal.solve_field(field, cell_to_pixel, (w, h), "auto", **cal._solver_options())
    _, raw_full, raw_simple = Calibrator.solve_field(field, cell_to_pixel, (w, h), "auto")
    assert simple is not None and raw_simple is not None and simple.intrinsics == raw_simple.intrinsics
    assert (full.intrinsics.cx, full.intrinsics.cy) == pytest.approx((truth.cx, truth.cy), abs=1e-3)
    assert (raw_full.intrinsics.cx, raw_full.intrinsics.cy) == pytest.approx((shifted.cx, shifted.cy), abs=1e-3)


def test_the_shipped_card_carries_a_measured_table_that_the_calibrator_loads():
    _, meta = load_network()
    table = FieldOffset.from_card(meta)
    assert table is not None and table.long_side == meta["long_side"]
    assert meta["field_offset"]["views_per_aspect"] >= 40
    assert Calibrator().field_offset == table
    # measured: landscape inputs are read right of their centre, portrait ones left, tall ones low
    assert table.at((320, 240))[0] > 0 > table.at((180, 320))[0]
    assert table.at((240, 320))[1] > 0


class _ShiftingNet(PerfectNet):
    """A perfect network for whatever view it is given (its camera set per call) whose field is
    shifted by ``shift`` network pixels, as the trained network's is."""

    def __init__(self, shift: tuple[float, float]) -> None:
        super().__init__(Intrinsics(100.0, 100.0, 49.5, 49.5, 100, 100))
        self.shift = shift

    def aim(self, truth: Intrinsics) -> None:
        sx, sy = image_layout(truth.width, truth.height, self.long_side).scale
        self.intr = self.turned = Intrinsics(truth.fx, truth.fy, truth.cx + self.shift[0] / sx,
                                             truth.cy + self.shift[1] / sy, truth.width, truth.height)


def test_the_measuring_script_finds_a_networks_shift(monkeypatch):
    import importlib.util

    from conftest import REPO, SHARED_DATA

    panoramas = sorted((SHARED_DATA / "panoramas").glob("*.jpg"))[:2]
    if not panoramas:
        pytest.skip("needs ../shared/data/panoramas")
    spec = importlib.util.spec_from_file_location("measure_field_offset", REPO / "scripts" / "measure_field_offset.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)

    net = _ShiftingNet((9.0, -5.0))
    render = script.render_view

    def aimed_render(pano, truth, R):  # the script renders each view just before predicting it
        net.aim(truth)
        return render(pano, truth, R)

    monkeypatch.setattr(script, "render_view", aimed_render)
    cal = Calibrator(network=net, long_side=320)
    cal.field_offset = FieldOffset(320, (1.0,), (1.0,), (1.0,))  # the raw field is measured, not this
    table, spread = script.measure_field_offset(cal, panoramas, views_per_aspect=2, aspects=(0.75, 16 / 9))
    assert table.long_side == 320 and table.aspects == (0.75, 16 / 9)
    assert table.dx == pytest.approx((9.0, 9.0), abs=1e-3) and table.dy == pytest.approx((-5.0, -5.0), abs=1e-3)
    assert spread["n"] == [2, 2]


def test_the_crop_placement_takes_the_fields_principal_point_with_its_shift_undone():
    # an enlarged, cropped photo is calibrated through its shrunk-back copy as a simple camera, and
    # its crop is placed with the field's 4-DoF principal point as one measurement: that solve
    # must have the network's shift undone like every other 4-DoF solve (it once had not)
    from conftest import REPO

    from wildcam.data.augment import random_resize_crop
    from wildcam.io import load_image

    photo = load_image(REPO / "tests" / "data" / "tum_office.jpg")
    truth = Intrinsics(517.3, 516.5, 318.6, 255.3, *photo.size)
    edited, _, _ = random_resize_crop(photo.pixels, truth, np.random.default_rng(3), (1.3, 1.6))
    cal = Calibrator()
    cal.field_offset = FieldOffset(320, (1.0,), (40.0,), (-30.0,))  # a large shift, to be seen
    result = cal.calibrate(edited, "full")
    assert result.evidence["resampling"]["detected"] and "principal_point" in result.evidence
    assert result.full is not None and result.full.extra.get("field_offset") not in (None, (0.0, 0.0))
