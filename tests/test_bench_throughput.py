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


def test_a_root_with_fewer_photos_than_asked_gives_them_all(tmp_path):
    """``make_photos`` takes the folders round-robin and stops when they run out (the device's
    pack holds 74 photos; asked for 96 it once looped for ever); ``enlarge=False`` keeps
    only the photos that cover 640x480 already."""
    import json
    import signal

    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    for folder, sizes in (("one", [(400, 300), (400, 300)]), ("two", [(700, 500)])):
        (tmp_path / folder).mkdir()
        images = {}
        for i, (w, h) in enumerate(sizes):
            cv2.imwrite(str(tmp_path / folder / f"{i}.png"), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
            centre = {"cx": (w - 1) / 2, "cy": (h - 1) / 2}
            images[f"{i}.png"] = {"width": w, "height": h, "fx": 350.0, "fy": 350.0, **centre}
        (tmp_path / folder / "manifest.json").write_text(json.dumps({"images": images}))
    out = tmp_path / "out"
    out.mkdir()

    def stuck(signum: int, frame: object) -> None:
        raise TimeoutError("make_photos did not stop when the folders ran out")

    previous = signal.signal(signal.SIGALRM, stuck)
    signal.alarm(60)
    try:
        paths = bench.make_photos(tmp_path, 96, out)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert len(paths) == 3 and all(cv2.imread(str(p)).shape == (480, 640, 3) for p in paths)
    assert len(bench.make_photos(tmp_path, 2, out)) == 2
    # without the photos that would be enlarged to cover 640x480 (their copies read as edited)
    assert [p.name for p in bench.make_photos(tmp_path, 96, out, enlarge=False)] == ["photo_0000.jpg"]
