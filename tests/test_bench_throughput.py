"""``benchmarks/bench_throughput.py --stages``: the per-stage CPU split of one photo (the times
themselves are the benchmark's to measure, not the test's)."""

from __future__ import annotations

import sys

import pytest
from conftest import REPO

from wildcam.calibrator import Calibrator

sys.path.insert(0, str(REPO / "benchmarks"))
bench = pytest.importorskip("bench_throughput")

PHOTO = REPO / "tests" / "data" / "tum_office.jpg"


def test_every_stage_is_one_the_calibration_really_runs():
    """Each stage names a function that exists where the table says, so a renamed function cannot
    drop out of the split unnoticed (it would count as "rest")."""
    import importlib

    for label, file, function in bench.STAGES:
        module = importlib.import_module(file.removesuffix(".py").replace("/", "."))
        assert callable(getattr(module, function, None) or getattr(module.Calibrator, function, None)), label


def test_the_stages_of_a_real_photo_account_for_its_calibration():
    calibrator = Calibrator()
    expected = calibrator.calibrate(PHOTO).intrinsics
    per_photo, plain, outside, by_trace = bench.stage_times(calibrator, [PHOTO], "fused")
    assert by_trace[True] == [] and len(by_trace[False]) == 1  # a genuine photo: no trace
    assert by_trace[False][0] == pytest.approx(outside)
    assert set(per_photo) == {label for label, _, _ in bench.STAGES} | {"rest"}
    assert plain > outside > 0 and all(ms >= 0 for label, ms in per_photo.items() if label != "rest")
    # the replay leaves the calibrator as it was
    assert "_network_rays" not in vars(calibrator) and calibrator.calibrate(PHOTO).intrinsics == expected
    # the photo is decoded, goes through the network, and its trace and vanishing points are sought
    assert min(per_photo[s] for s in ("decode", "network", "resampling trace", "vanishing points")) > 0
    # what the named stages leave is small next to them (the fusion, the prior, bookkeeping)
    assert abs(per_photo["rest"]) < 0.5 * sum(per_photo.values())
