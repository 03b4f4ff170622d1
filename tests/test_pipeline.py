"""calibrate_many: the same answers as Calibrator.calibrate, in input order, errors in their place,
with and without worker processes; and `wildcam calibrate --workers`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wildcam.calibrator import Calibrator
from wildcam.cli import main
from wildcam.io import load_image
from wildcam.pipeline import calibrate_many

DATA = Path(__file__).parent / "data"
TUM = DATA / "tum_office.jpg"
HOLOLENS = DATA / "hololens.jpg"


@pytest.fixture(scope="module")
def calibrator() -> Calibrator:
    return Calibrator()


@pytest.fixture(scope="module")
def photos(tmp_path_factory) -> list[Path]:
    """Two genuine photos, an enlarged copy (the shrunk-back path), an unreadable file, a
    missing one, and a genuine photo turned by 90 degrees (its field's stretch fails the
    quarter-turn check: step 3 asks for the turned photo's field)."""
    folder = tmp_path_factory.mktemp("photos")
    image = np.asarray(Image.open(HOLOLENS).convert("RGB"))
    h, w = image.shape[:2]
    big = np.asarray(Image.fromarray(image).resize((round(w * 1.5), round(h * 1.3)), Image.BILINEAR))
    enlarged = folder / "enlarged.png"
    Image.fromarray(big[5 : 5 + h, 20 : 20 + w]).save(enlarged)
    broken = folder / "cut.jpg"
    broken.write_bytes(TUM.read_bytes()[:4000])
    turned = folder / "turned.png"
    Image.fromarray(np.rot90(image)).save(turned)
    return [TUM, broken, enlarged, folder / "missing.jpg", HOLOLENS, turned]


def one_by_one(calibrator: Calibrator, paths: list[Path], **options) -> list[object]:
    out: list[object] = []
    for path in paths:
        try:
            out.append(calibrator.calibrate(path, **options).intrinsics)
        except ValueError:  # unreadable: ImageLoadError
            out.append(None)
    return out


@pytest.mark.parametrize("method", ["fused", "field", "vp"])
def test_in_process_batch_of_one_gives_exactly_the_calibrators_answers(calibrator, photos, method):
    expected = one_by_one(calibrator, photos, method=method, camera="auto")
    outcomes = list(calibrate_many(photos, calibrator, method=method, batch_size=1))
    assert [o.index for o in outcomes] == list(range(len(photos)))
    for outcome, truth in zip(outcomes, expected, strict=True):
        if truth is None:
            assert outcome.result is None and str(outcome.path) in outcome.error
        else:
            assert outcome.error is None and outcome.result.intrinsics == truth
    if method == "fused":  # the enlarged copy went through its shrunk-back path
        assert outcomes[2].result.evidence["resampling"]["detected"]
    if method != "vp":  # the turned photo's stretch was checked on its turned field (and dropped)
        assert not outcomes[5].result.evidence["quarter_turn"]["stretch_kept"]


def test_camera_full_gives_the_calibrators_answers_chromatic_centre_included(calibrator, photos):
    """With ``camera="full"`` step 1 also measures each photo's chromatic centre (in the
    workers), and step 3 merges it as the calibrator does."""
    from test_chromatic import aberrated, scene

    fringed = aberrated(scene(800, 600, seed=12), (399.5, 299.5), -9e-4, -3e-4, noise=0.3)[120:, 200:]
    images = [*photos, np.ascontiguousarray(fringed)]
    expected = one_by_one(calibrator, images, camera="full")
    outcomes = list(calibrate_many(images, calibrator, "full", batch_size=1))
    for outcome, truth in zip(outcomes, expected, strict=True):
        assert (outcome.result is None) if truth is None else (outcome.result.intrinsics == truth)
    assert outcomes[-1].result.evidence["principal_point"]["chromatic"] is not None


def test_network_batches_change_only_rounding(calibrator, photos):
    expected = one_by_one(calibrator, photos)
    for outcome, truth in zip(calibrate_many(photos, calibrator, batch_size=3), expected, strict=True):
        if truth is not None:
            k = outcome.result.intrinsics
            assert np.allclose(k.K, truth.K, rtol=1e-5), (k, truth)


def test_worker_processes_give_the_same_answers_in_order(calibrator, photos):
    expected = list(calibrate_many(photos, calibrator, batch_size=2))
    got = list(calibrate_many(photos, calibrator, batch_size=2, workers=2))
    assert [o.index for o in got] == list(range(len(photos)))
    for a, b in zip(got, expected, strict=True):
        assert a.error == b.error and a.orientation == b.orientation and a.path == b.path
        if b.result is not None:
            assert a.result.intrinsics == b.result.intrinsics
            assert a.result.camera_model == b.result.camera_model
            np.testing.assert_array_equal(a.result.field, b.result.field)


def test_arrays_loaded_images_and_bad_arrays(calibrator):
    loaded = load_image(TUM)
    bad = np.zeros((10, 10), dtype=np.float32)
    outcomes = list(calibrate_many([loaded.pixels, loaded, bad], calibrator, method="field", camera="simple"))
    assert outcomes[0].result.intrinsics == outcomes[1].result.intrinsics
    assert outcomes[0].path is None and outcomes[1].path == TUM
    assert outcomes[2].result is None and "uint8" in outcomes[2].error


def test_input_is_read_lazily_with_bounded_photos_in_flight(calibrator):
    drawn = []

    def source():
        for i in range(12):
            drawn.append(i)
            yield TUM

    stream = calibrate_many(source(), calibrator, method="field", camera="simple", batch_size=2)
    first = next(stream)
    assert first.index == 0 and len(drawn) <= 2 * 2  # not the whole input before the first answer
    assert len(list(stream)) == 11


def test_bad_options(calibrator):
    with pytest.raises(ValueError, match="camera"):
        next(calibrate_many([TUM], calibrator, camera="pinhole"))
    with pytest.raises(ValueError, match="batch_size"):
        next(calibrate_many([TUM], calibrator, batch_size=0))


def test_cli_with_workers_prints_what_the_default_prints(capsys, photos):
    def run(*extra: str) -> tuple[int, list[str], str]:
        code = main(["calibrate", *map(str, photos), "--json", *extra])
        out, err = capsys.readouterr()
        return code, out.splitlines(), err

    code, lines, err = run()
    code_w, lines_w, err_w = run("--workers", "2")
    assert code == code_w == 1  # two photos fail
    assert lines_w == lines and err_w == err
    assert [json.loads(line)["image"] for line in lines] == [str(photos[i]) for i in (0, 2, 4, 5)]
    assert main(["calibrate", str(TUM), "--workers", "-1"]) == 2
    assert "--workers" in capsys.readouterr().err
    # more workers than CPUs: capped, with a warning, not a machine full of idle processes
    assert main(["calibrate", str(TUM), "--json", "--workers", "100000"]) == 0
    out, err = capsys.readouterr()
    assert "more than this machine's" in err and json.loads(out)["image"] == str(TUM)
