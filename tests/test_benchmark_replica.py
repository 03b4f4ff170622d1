"""``benchmarks/bench_calibration.py`` replays the calibrator's steps from cached solves (to fit the
fusion leave-one-source-out); its answers must be the product's, or its table describes another
program. Session 26 found two places where they had drifted apart (``--camera auto`` without a
1-DoF solve; the crop placement's field centre). Here: real photos, genuine and edited, through
both, with the card's settings."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import REPO, SHARED_DATA

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.data.augment import random_resize_crop
from wildcam.io import LoadedImage, load_image

sys.path.insert(0, str(REPO / "benchmarks"))
bench = pytest.importorskip("bench_calibration")

#: (file, edit seed): edits enlarged on both axes, so the crop placement is replayed too. The
#: KITTI frame is one whose placement the product once did without undoing the field's shift
KITTI = SHARED_DATA / "calibrated" / "kitti_odometry_gray"
PHOTOS = [(REPO / "tests" / "data" / "tum_office.jpg", 0), (REPO / "tests" / "data" / "hololens.jpg", 1),
          (KITTI / "assets__kitti__000100.jpg", [0, 0])]


def card_params(cal: Calibrator) -> dict:
    """The card's settings in the form of ``bench_calibration.fit_params``."""
    return {**cal.meta["fusion"], "solver_threshold": cal.meta["solver_threshold"],
            "undone": dict(cal.meta["fusion_undone"])}


@pytest.fixture(scope="module")
def calibrator(shipped_weights) -> Calibrator:
    return Calibrator(shipped_weights)


@pytest.mark.parametrize(("path", "seed"), PHOTOS, ids=lambda v: getattr(v, "stem", str(v)))
def test_the_benchmark_replays_what_the_calibrator_answers(calibrator, path, seed):
    if not path.is_file():
        pytest.skip(f"{path} is not here")
    name = path.name
    item = load_image(path)
    truth = Intrinsics.from_fov(60.0, *item.size)  # the replica needs one; its value does not matter
    pixels, _, _ = random_resize_crop(item.pixels, truth, np.random.default_rng(seed), (1.0, 2.0))
    edited = LoadedImage(pixels=pixels, path=item.path)
    params = card_params(calibrator)
    for photo, cases in ((item, (("fused", "auto"), ("f-simple", "simple"), ("f-full", "full"))),
                         (edited, (("f-full", "full"), ("fused", "auto")))):
        record = bench.traced(calibrator, photo, bench.collect(calibrator, photo, truth, 0), 0)
        for variant, camera in cases:
            replayed = bench.variant(record, variant, params)[0]
            product = calibrator.calibrate(photo, camera).intrinsics
            assert replayed.K == pytest.approx(product.K, rel=1e-9, abs=1e-6), (name, photo is edited, variant)


def test_edit_draws_are_shared_by_index_or_drawn_per_photo():
    """The benchmarks' default draw gives photo ``i`` of every folder one edit (the design the
    card was fitted on); ``--independent-edits`` gives every photo its own."""
    from edit_draws import edit_seed

    def factors(source: str, independent: bool) -> tuple[float, float]:
        image = np.zeros((48, 64, 3), np.uint8)
        _, edited, _ = random_resize_crop(image, Intrinsics.from_fov(60.0, 64, 48),
                                          np.random.default_rng(edit_seed(0, source, 3, independent)), (1.0, 2.0))
        return edited.fx, edited.fy

    assert edit_seed(5, "tum", 3, False) == [5, 3]
    assert factors("tum", False) == factors("kitti", False)
    assert factors("tum", True) != factors("kitti", True)
    assert factors("tum", True) == factors("tum", True)
