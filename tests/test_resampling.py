"""The resampling trace: per-axis enlargement factors of upsampled photos, and its use by the
calibrator (an enlarged photo is shrunk back, calibrated as a genuine crop, K mapped back)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA, faint_noise
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from PIL import Image
from test_calibrator import PerfectNet

from wildcam.calibrator import Calibrator
from wildcam.camera import Intrinsics
from wildcam.cues import resampling, resampling_checks, resampling_signals
from wildcam.cues.resampling import axis_trace, detect_resampling, predictor_signal, undo_enlargement
from wildcam.data.augment import random_resize_crop
from wildcam.enlargement import WHOLE_PHOTO_LOG_ODDS
from wildcam.io import jpeg_round_trip, load_image

DATA = Path(__file__).parent / "data"


def _texture(seed: int, width: int = 480, height: int = 360) -> np.ndarray:
    """A camera-like photo: smoothed noise at several scales, RGB uint8, no resampling."""
    rng = np.random.default_rng(seed)
    image = np.zeros((height, width), np.float32)
    for sigma, weight in ((0.6, 0.5), (2.0, 0.3), (8.0, 0.2)):
        image += weight * cv2.GaussianBlur(rng.random((height, width), np.float32), (0, 0), sigma)
    image = (image - image.min()) / (image.max() - image.min()) * 255
    return np.repeat(image.astype(np.uint8)[..., None], 3, axis=2)


def _enlarge(image: np.ndarray, sx: float, sy: float, x0: int, y0: int, interpolation: int) -> np.ndarray:
    h, w = image.shape[:2]
    big = cv2.resize(image, (round(w * sx), round(h * sy)), interpolation=interpolation)
    return big[y0 : y0 + h, x0 : x0 + w]


@pytest.mark.parametrize("interpolation", [cv2.INTER_LINEAR, cv2.INTER_CUBIC, cv2.INTER_LANCZOS4, cv2.INTER_NEAREST])
def test_enlargement_factors_are_measured_per_axis(interpolation):
    photo = _texture(0)
    edited = _enlarge(photo, 1.55, 1.25, 37, 11, interpolation)
    trace = detect_resampling(edited)
    assert trace.detected and trace.x.detected and trace.y.detected
    assert trace.scale == pytest.approx((1.55, 1.25), rel=0.005)


@pytest.mark.parametrize("factor", [4 / 3, 8 / 5])
def test_factors_on_jpeg_block_harmonics_are_measured(factor):
    """4:3 stretched to 16:9 is an enlargement by 4/3, whose trace lies on JPEG's 2/8 harmonic."""
    photo = _texture(1, 480, 360)
    stretched = cv2.resize(photo, (round(480 * factor), 360), interpolation=cv2.INTER_LINEAR)
    trace = detect_resampling(stretched)
    assert trace.x.detected and trace.x.factor == pytest.approx(factor, rel=0.005)
    assert not trace.y.detected


def test_an_enlargement_by_more_than_two_is_told_from_its_alias():
    # x enlarged by 4.6 and y by 1.2778 leave their pattern at one frequency (4.6 / (4.6 - 1)); only
    # the band limit tells them apart: x holds no detail above 0.5 / 4.6 cycles per pixel. (Factors
    # at a short whole-pixel period, 5 and 1.25, read as a uniform 1.25 that a shrink by 5/6 also
    # leaves, and count only with clearly exact columns: test_integer_period_...)
    photo = _texture(0, 480, 360)
    alias = 4.6 / 3.6
    edited = np.ascontiguousarray(_enlarge(photo, 4.6, alias, 300, 20, cv2.INTER_CUBIC)[:, :1000])
    raw = detect_resampling(edited, dealias=False)
    assert raw.scale == pytest.approx((alias, alias), rel=0.01) and not (raw.x.aliased or raw.y.aliased)
    trace = detect_resampling(edited)
    assert trace.scale == pytest.approx((4.6, alias), rel=0.02)
    assert trace.x.aliased and not trace.y.aliased
    assert trace.as_dict()["beyond_2x"] == [True, False]


@pytest.mark.parametrize(
    "interpolation, factors",
    [
        (cv2.INTER_CUBIC, ((1.2, False), (1.25, False), (1.3, False), (5.0, True), (6.0, True))),
        # a linear kernel's stopband leaks: its enlargements by 5-6 score near the threshold, so
        # only the side that must never fail is pinned here (a genuine reading stays as read)
        (cv2.INTER_LINEAR, ((1.2, False), (1.25, False), (1.3, False))),
    ],
)
def test_band_limit_score_separates_an_enlargement_from_its_alias(interpolation, factors):
    lines = _texture(4, 480, 64)[..., 0].astype(np.float32)
    for factor, alias in factors:
        big = cv2.resize(lines, (round(480 * factor), 64), interpolation=interpolation)[:, :1200]
        reading = factor if factor < 2 else factor / (factor - 1)
        score = resampling_checks.band_limit_score(big, reading)
        assert (score < resampling_checks.ALIAS_MAX_SCORE) == alias, (factor, score)
    assert np.isnan(resampling_checks.band_limit_score(lines, 1.05))  # no band above the reading's cut-off


def test_a_genuine_photo_shows_no_trace():
    for seed in range(3):
        trace = detect_resampling(_texture(seed))
        assert not trace.detected and trace.scale == (1.0, 1.0)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    sx=st.floats(1.1, 1.9),
    sy=st.floats(1.1, 1.9),
    fx=st.floats(0.0, 1.0),
    fy=st.floats(0.0, 1.0),
    seed=st.integers(0, 3),
    interpolation=st.sampled_from([cv2.INTER_LINEAR, cv2.INTER_CUBIC, cv2.INTER_LANCZOS4]),
)
def test_factor_survives_any_crop_position(sx, sy, fx, fy, seed, interpolation):
    # next to 8/7, 4/3 and 8/5 the pattern's fundamental and harmonics all fall on JPEG's k/8
    # bands, and a harmonic can be read instead (the module's docstring): left out here
    assume(all(abs(s - b) > 0.02 for s in (sx, sy) for b in (8 / 7, 4 / 3, 8 / 5)))
    photo = _texture(seed, 400, 300)
    x0, y0 = int(fx * (round(400 * sx) - 400)), int(fy * (round(300 * sy) - 300))
    trace = detect_resampling(_enlarge(photo, sx, sy, x0, y0, interpolation))
    for axis, s in ((trace.x, sx), (trace.y, sy)):
        if axis.detected:  # a reported factor is right wherever the crop fell
            assert axis.factor == pytest.approx(s, rel=0.01)


def test_most_enlargements_are_detected():
    photo = _texture(2, 400, 300)
    factors = np.linspace(1.1, 1.9, 17)
    found = [detect_resampling(_enlarge(photo, s, 1.0, 3, 0, cv2.INTER_LINEAR)).x.detected for s in factors]
    assert np.mean(found) >= 0.85


def test_short_or_flat_images_are_not_judged():
    assert not detect_resampling(np.zeros((40, 50, 3), np.uint8)).detected
    assert not detect_resampling(np.full((300, 400, 3), 128, np.uint8)).detected
    assert not detect_resampling(np.zeros((300, 400, 3), np.uint8)).detected  # no predictor to fit
    assert axis_trace(np.zeros((1, 500)), 1).strength == 0.0


def test_undo_enlargement_maps_intrinsics_back_exactly():
    image = np.zeros((480, 640, 3), np.uint8)
    smaller, to_smaller = undo_enlargement(image, (1.6, 1.25))
    assert smaller.shape == (384, 400, 3)
    genuine = Intrinsics(500.0, 500.0, 199.5, 191.5, 400, 384)
    enlarged = genuine.transformed(np.linalg.inv(to_smaller), 640, 480)
    assert (enlarged.fx, enlarged.fy) == pytest.approx((800.0, 625.0))
    assert (enlarged.cx, enlarged.cy) == pytest.approx((319.5, 239.5))


def test_real_photo_edited_by_the_papers_protocol():
    photo = load_image(DATA / "hololens.jpg").pixels
    assert not detect_resampling(photo).detected
    intr = Intrinsics(495.57, 495.48, 269.50, 169.19, 540, 360)
    found = 0
    for seed in range(6):
        edited, _, T = random_resize_crop(photo, intr, np.random.default_rng(seed), (1.0, 2.0))
        trace = detect_resampling(edited)
        for axis, s in ((trace.x, T[0, 0]), (trace.y, T[1, 1])):
            if axis.detected:
                found += 1
                assert axis.factor == pytest.approx(s, rel=0.02)
    assert found >= 8  # of 12 axes


class TwoSizePerfectNet(PerfectNet):
    """The exact field of one camera, for whichever of its images (the photo, or its shrunk-back
    copy) the batch holds, told apart by the padded input size."""

    def __init__(self, cameras: list[Intrinsics], long_side: int) -> None:
        super().__init__(cameras[0], long_side)
        self.cameras = cameras

    def forward(self, batch):
        from wildcam.model.preprocess import image_layout

        for camera in self.cameras:
            layout = image_layout(camera.width, camera.height, self.long_side)
            if layout.padded_size == (batch.shape[-1], batch.shape[-2]):
                self.intr = camera
                return super().forward(batch)
        raise AssertionError(f"no camera for a batch of {tuple(batch.shape)}")


def test_calibrator_undoes_an_enlargement_and_maps_k_back():
    photo = _texture(5, 640, 480)
    edited = _enlarge(photo, 1.6, 1.25, 150, 40, cv2.INTER_LINEAR)
    genuine = Intrinsics(560.0, 560.0, 319.5, 239.5, 640, 480)
    truth = genuine.scaled(1.6, 1.25).cropped(150, 40, 640, 480)
    _, to_smaller = undo_enlargement(edited, (1.6, 1.25))
    undone = truth.transformed(to_smaller, 400, 384)
    cal = Calibrator(network=TwoSizePerfectNet([undone, truth], 320), long_side=320)
    result = cal.calibrate(edited, "auto")
    k = result.intrinsics
    assert result.camera_model == "full" and result.evidence["resampling"]["detected"]
    assert k.fy / k.fx == pytest.approx(truth.fy / truth.fx, rel=0.01)
    # the crop's principal point: the exact field's (a texture has no vanishing points) pulls it
    # from where a uniformly placed crop is on average, the centre, towards the truth
    placement = result.evidence["principal_point"]
    assert placement["used"] and placement["field"] and not placement["vanishing_points"]
    for c, centre, true in ((k.cx, 319.5, truth.cx), (k.cy, 239.5, truth.cy)):
        assert min(centre, true) < c < max(centre, true)
    # the fused focal lies between the exact field's and the prior's (60 deg across the frame)
    prior = Intrinsics.from_fov(60.0, 640, 480).fx
    assert min(prior, 560.0) <= k.fx / 1.6 * (1 + 1e-3) and k.fx / 1.6 <= max(prior, 560.0) * (1 + 1e-3)
    plain = cal.calibrate(edited, "auto", undo_resampling=False)
    assert "resampling" not in plain.evidence
    assert cal.calibrate(edited, "simple").camera_model == "simple"  # the user's 1-DoF request stands


def test_a_photo_upscaled_by_five_is_calibrated_as_its_own_frame():
    # past the paper's edits the copy is taken as a whole upscaled photo: its FoV prior is its own
    # frame's (not a 1/21 crop of the photo's) and there is no crop to place. (4.6, not 5: a factor
    # at a short whole-pixel period reads as a shrink's pattern, see test_integer_period_...)
    photo = _texture(7, 480, 360)
    upscaled = cv2.resize(photo, (2208, 1656), interpolation=cv2.INTER_CUBIC)
    genuine = Intrinsics(360.0, 360.0, 239.5, 179.5, 480, 360)  # 67 deg across
    truth = genuine.scaled(4.6, 4.6)
    cal = Calibrator(network=TwoSizePerfectNet([genuine, truth], 320), long_side=320)
    # the default sets such a trace aside (centred on the photo's origin: a whole photo resampled);
    # the reading it would otherwise take is still the whole photo's
    assert detect_resampling(upscaled).set_aside_because == resampling.WHOLE_PHOTO_REASON
    result = cal.calibrate(upscaled, "auto", trace=detect_resampling(upscaled, whole_photo=False))
    trace = result.evidence["resampling"]
    assert trace["scale"] == pytest.approx([4.6, 4.6], rel=0.01) and trace["beyond_2x"] == [True, True]
    k = result.intrinsics
    assert "principal_point" not in result.evidence
    assert (k.cx, k.cy) == pytest.approx((truth.cx, truth.cy), abs=0.5 * 4.6)
    # the fused focal lies between the exact field's and the prior's (60 deg across the copy)
    prior = Intrinsics.from_fov(60.0, 480, 360).fx
    assert min(prior, 360.0) <= k.fx / 4.6 * (1 + 1e-3) and k.fx / 4.6 <= max(prior, 360.0) * (1 + 1e-3)


def test_second_axis_counts_from_a_lower_height_only_when_its_peak_is_clear():
    from wildcam.cues.resampling import AxisTrace, ResamplingTrace

    strong, weak_clear, weak_noisy = AxisTrace(1.5, 30.0, True), AxisTrace(1.2, 9.0, False, 3.0), AxisTrace(
        1.2, 9.0, False, 6.0
    )
    assert ResamplingTrace(strong, weak_clear).scale == (1.5, 1.0)  # the dataclass itself does not promote
    from wildcam.enlargement import undone_camera

    assert undone_camera(ResamplingTrace(strong, strong), "auto") == "simple"
    assert undone_camera(ResamplingTrace(strong, weak_noisy), "auto") == "auto"
    assert undone_camera(ResamplingTrace(weak_noisy, strong), "full") == "full"


def test_detect_resampling_promotes_a_clear_second_axis(monkeypatch):
    from wildcam.cues import resampling

    traces = {1: resampling.AxisTrace(1.5, 30.0, True, 5.0), 0: resampling.AxisTrace(1.2, 9.0, False, 3.0)}
    monkeypatch.setattr(resampling, "axis_lines", lambda grey, axis: axis)  # the "lines" name their axis
    monkeypatch.setattr(resampling, "_signal_trace", lambda axis, signal, min_strength, edges, spectra: traces[axis])
    trace = resampling.detect_resampling(np.zeros((100, 100), np.uint8), dealias=False, exact=False,
                                         whole_photo=False, crop_phase=False)
    assert trace.y.detected and trace.scale == (1.5, 1.2)
    traces[0] = resampling.AxisTrace(1.2, 9.0, False, 6.0)  # a runner-up too close: noise
    assert resampling.detect_resampling(np.zeros((100, 100), np.uint8), dealias=False, exact=False,
                                        whole_photo=False, crop_phase=False).scale == (1.5, 1.0)


def test_a_uniform_enlargement_is_undone_for_the_simple_camera_too():
    photo = _texture(6, 640, 480)
    edited = _enlarge(photo, 1.5, 1.5, 160, 120, cv2.INTER_LINEAR)  # a centred digital zoom
    genuine = Intrinsics(560.0, 560.0, 319.5, 239.5, 640, 480)
    truth = genuine.scaled(1.5, 1.5).cropped(160, 120, 640, 480)
    trace = detect_resampling(edited)
    assert trace.uniform
    _, to_smaller = undo_enlargement(edited, trace.scale)
    small = (round(640 / trace.scale[0]), round(480 / trace.scale[1]))
    cal = Calibrator(network=TwoSizePerfectNet([truth.transformed(to_smaller, *small), truth], 320), long_side=320)
    result = cal.calibrate(edited, "simple")
    k = result.intrinsics
    assert result.camera_model == "simple" and k.fx == k.fy and (k.cx, k.cy) == (319.5, 239.5)
    prior = Intrinsics.from_fov(60.0, 640, 480).fx
    assert min(prior, 560.0) * 0.999 <= k.fx / 1.5 <= max(prior, 560.0) * 1.001  # the undone photo's focal, x 1.5
    stretched = _enlarge(photo, 1.6, 1.2, 10, 10, cv2.INTER_LINEAR)
    assert not detect_resampling(stretched).uniform


def test_a_given_trace_is_used_instead_of_detecting_again(monkeypatch):
    photo = _texture(7, 640, 480)
    edited = _enlarge(photo, 1.6, 1.25, 150, 40, cv2.INTER_LINEAR)
    genuine = Intrinsics(560.0, 560.0, 319.5, 239.5, 640, 480)
    truth = genuine.scaled(1.6, 1.25).cropped(150, 40, 640, 480)
    trace = detect_resampling(edited)
    _, to_smaller = undo_enlargement(edited, trace.scale)
    small = (round(640 / trace.scale[0]), round(480 / trace.scale[1]))
    cal = Calibrator(network=TwoSizePerfectNet([truth.transformed(to_smaller, *small), truth], 320), long_side=320)
    detected = cal.calibrate(edited, "auto")
    import wildcam.staging as staging_module  # where the photo is staged and its trace read

    def no_second_detection(image):
        raise AssertionError("the trace was detected again")

    monkeypatch.setattr(staging_module, "detect_resampling", no_second_detection)
    given = cal.calibrate(edited, "auto", trace=trace)
    assert given.intrinsics == detected.intrinsics and given.evidence["resampling"] == trace.as_dict()
    with pytest.raises(ValueError, match="traces"):
        cal.calibrate_batch([edited, edited], "auto", traces=[trace])


@pytest.mark.parametrize("interpolation", [cv2.INTER_CUBIC, cv2.INTER_LANCZOS4])
def test_sharp_kernels_show_in_the_fitted_predictor(interpolation):
    # the fixed second-difference predictor barely sees a bicubic / Lanczos enlargement; the
    # predictor fitted to the image does
    photo = _texture(3)
    edited = np.ascontiguousarray(_enlarge(photo, 1.45, 1.2, 21, 5, interpolation))
    grey = cv2.cvtColor(edited, cv2.COLOR_RGB2GRAY)
    predictor = axis_trace(grey, 1, signal="predictor")
    assert predictor.detected and predictor.factor == pytest.approx(1.45, rel=0.005)
    assert predictor.margin > axis_trace(grey, 1, signal="smoothness").margin
    trace = detect_resampling(edited)
    assert trace.scale == pytest.approx((1.45, 1.2), rel=0.005)
    assert trace.as_dict()["signal"][0] == "predictor"


def test_the_predictor_signal_is_the_residual_of_the_fitted_predictor():
    # columns that are exact linear combinations of their neighbours leave no residual
    row = np.random.default_rng(0).random(200).astype(np.float32) * 100
    smooth = np.repeat(np.convolve(row, np.ones(3) / 3, mode="same")[None], 10, axis=0).astype(np.float32)
    ramp = np.tile(np.arange(200, dtype=np.float32), (10, 1))
    assert predictor_signal(ramp) == pytest.approx(np.zeros(196), abs=1e-3)
    assert predictor_signal(smooth).shape == (196,) and predictor_signal(smooth).mean() > 0.1


def test_a_nearest_neighbour_enlargement_shows_in_the_repeat_signal():
    photo = np.asarray(load_image(DATA / "hololens.jpg").pixels)
    h, w = photo.shape[:2]
    big = cv2.resize(photo, (round(w * 1.15), h), interpolation=cv2.INTER_NEAREST)
    edited = np.ascontiguousarray(big[:, 17 : 17 + w])
    grey = cv2.cvtColor(edited, cv2.COLOR_RGB2GRAY)
    repeat = axis_trace(grey, 1, signal="repeat")
    assert repeat.detected and repeat.factor == pytest.approx(1.15, rel=0.005)
    assert detect_resampling(edited).scale == pytest.approx((1.15, 1.0), rel=0.005)
    assert not axis_trace(cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY), 1, signal="repeat").detected

def test_a_bilevel_image_is_judged_by_its_repeats_alone():
    # a 1-bit dither has no grey levels between black and white, so no interpolation made it:
    # the predictor's reading of this one (1.92x along x, just over its threshold) was a false alarm
    photo = Image.open(Path(__file__).parents[1] / "assets" / "sample.jpg")
    dithered = np.asarray(photo.convert("1").convert("RGB"))
    assert resampling.grey_levels(cv2.cvtColor(dithered, cv2.COLOR_RGB2GRAY)) == 2
    assert not detect_resampling(dithered).detected
    h, w = dithered.shape[:2]
    big = cv2.resize(dithered, (round(w * 1.15), h), interpolation=cv2.INTER_NEAREST)[:, 17 : 17 + w]
    assert detect_resampling(np.ascontiguousarray(big)).scale == pytest.approx((1.15, 1.0), rel=0.005)


def test_a_page_of_text_is_not_read_as_enlarged():
    # text lines every 22 px make the rows' smoothness periodic; the page's own edges repeat at
    # that frequency, which an enlargement's pattern does not do
    from wildcam.cues.resampling import CONTENT_RATIO

    rng = np.random.default_rng(0)
    page = np.full((600, 800, 3), 245, np.uint8)
    words = ["lorem", "ipsum", "dolor", "sit", "amet", "consectetur", "adipiscing", "elit", "sed", "do"]
    for y in range(30, 590, 22):
        x = 20
        while x < 760:
            word = words[int(rng.integers(len(words)))]
            cv2.putText(page, word, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
            x += 12 * len(word) + 10
    page = np.clip(page + rng.normal(0, 3, page.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", page, [cv2.IMWRITE_JPEG_QUALITY, 90])
    page = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    assert not detect_resampling(page).detected
    grey = cv2.cvtColor(page, cv2.COLOR_BGR2GRAY)
    vetoed = axis_trace(grey, 0, signal="predictor")
    assert vetoed.strength >= 16 and vetoed.content > CONTENT_RATIO and not vetoed.detected


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


def test_a_block_harmonics_shoulder_is_not_a_peak():
    """A strong 1/8 block harmonic leaks past its band; the leak must not be read as a trace,
    while a peak of its own beside the band (an enlargement by ~1.16) still is."""
    rng = np.random.default_rng(4)
    n = 640
    x = np.arange(n)
    noise = rng.normal(0.0, 1.0, n)
    blocky = noise + 4.0 * np.cos(2 * np.pi * 0.1265 * x)  # off-bin: its lobe spills over the band
    freqs, whitened, usable = resampling_signals.whitened_spectrum(blocky, jpeg_bands=False)
    near = np.abs(freqs - 0.125) <= resampling_signals._JPEG_SHOULDER
    assert whitened[near & ~usable].max() > 3 * np.median(whitened[usable])  # the leak is there ...
    assert not (near & usable & (whitened > whitened[near].max() / 4)).any()  # ... and not usable
    enlarged = blocky + 8.0 * np.cos(2 * np.pi * 0.1375 * x)
    freqs, whitened, usable = resampling_signals.whitened_spectrum(enlarged, jpeg_bands=False)
    best = freqs[np.argmax(np.where(usable, whitened, -np.inf))]
    assert best == pytest.approx(0.1375, abs=2 / n)


def test_a_strongly_compressed_genuine_photo_peaks_off_the_block_grid():
    """Re-saved at JPEG quality 75, the strongest peak of a genuine frame is no longer the
    shoulder of the 1/8 harmonic (a factor 8/7 read from the block grid: before the shoulders were
    left out, frames of this camera raised alarms there)."""
    photo = _jpeg(cv2.imread(str(DATA / "hololens.jpg")), 75)
    trace = detect_resampling(photo)
    assert not trace.detected
    for axis in (trace.x, trace.y):
        assert not 1.12 <= axis.factor <= 1.16


def test_a_weak_trace_does_not_overrule_exif_of_the_photos_own_frame():
    from wildcam.calibrator import stage_photo, trace_for_calibration
    from wildcam.cues.resampling import DEFAULT_MIN_STRENGTH, EXIF_FRAME_MIN_STRENGTH, AxisTrace, ResamplingTrace
    from wildcam.io import LoadedImage

    assert DEFAULT_MIN_STRENGTH < EXIF_FRAME_MIN_STRENGTH
    weak_strength = (DEFAULT_MIN_STRENGTH + EXIF_FRAME_MIN_STRENGTH) / 2
    weak = ResamplingTrace(AxisTrace(1.4, weak_strength, True), AxisTrace(1.7, 3.0, False))
    strong = ResamplingTrace(AxisTrace(1.4, EXIF_FRAME_MIN_STRENGTH + 1, True), AxisTrace(1.7, 3.0, False))
    pixels = faint_noise(120, 160)
    camera_frame = {"focal_length_35mm": 35.0, "exif_width": 1600, "exif_height": 1200}
    photo = LoadedImage(pixels=pixels, path=Path("p.jpg"), exif=camera_frame)
    kept_aside = trace_for_calibration(photo, weak)
    assert not kept_aside.detected and "EXIF" in kept_aside.as_dict()["set_aside"]
    assert kept_aside.x.factor == 1.4  # what was seen is still reported
    assert trace_for_calibration(photo, strong) is strong
    assert trace_for_calibration(photo, weak, use_exif=False) is weak
    # EXIF of another frame (a crop), or without a focal, does not outweigh the trace
    cropped = LoadedImage(pixels=pixels, path=Path("p.jpg"), exif={**camera_frame, "exif_height": 900})
    assert trace_for_calibration(cropped, weak) is weak
    no_focal = LoadedImage(pixels=pixels, path=Path("p.jpg"), exif={"exif_width": 1600, "exif_height": 1200})
    assert trace_for_calibration(no_focal, weak) is weak
    # the staged photo is then calibrated as it is, not shrunk back
    work, staged = stage_photo(photo, "full", trace=weak)
    assert work.to_photo is None and staged.shape == pixels.shape and not work.trace.detected
    work, staged = stage_photo(photo, "full", trace=strong)
    assert work.to_photo is not None


def test_a_whole_photo_enlarged_uniformly_is_read_as_its_own_frame():
    """An office photo upscaled by 1.73 as a whole (no crop back): its vanishing points put the
    focal where the prior of the copy's own frame expects it, not 1.73x longer, so the copy is read
    as the whole photo (its prior is its own, no crop is placed) and K is about 1.73x the photo's.
    (Not 1.8 = 9/5: its pattern repeats every 9 pixels, as a shrink's by 0.9 does, and that reading
    is set aside when its columns are not clearly exact; the photo is then calibrated as it is.)"""
    factor = 1.73
    photo = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    h, w = photo.shape[:2]
    upscaled = cv2.resize(photo, (round(w * factor), round(h * factor)), interpolation=cv2.INTER_CUBIC)
    cal = Calibrator()
    plain = cal.calibrate(photo, use_exif=False).intrinsics
    # read without the origin rule, which sets the trace aside first (a pattern centred on the
    # photo's first row and column), the scene evidence decides for the whole photo as well
    result = cal.calibrate(upscaled, use_exif=False, trace=detect_resampling(upscaled, whole_photo=False))
    reading = result.evidence["reading"]
    assert reading["whole_photo"] and reading["log_odds_whole_photo"] > WHOLE_PHOTO_LOG_ODDS
    default = cal.calibrate(upscaled, use_exif=False)
    assert default.evidence["resampling"]["set_aside"] == resampling.WHOLE_PHOTO_REASON
    for answer in (result, default):
        assert "principal_point" not in answer.evidence
        assert answer.intrinsics.fx == pytest.approx(factor * plain.fx, rel=0.1)
        size = answer.intrinsics.size
        assert (answer.intrinsics.cx, answer.intrinsics.cy) == pytest.approx(((size[0] - 1) / 2, (size[1] - 1) / 2),
                                                                          abs=1)


def test_whole_photo_reading_compares_the_scene_evidence_of_the_two_priors():
    from wildcam.cues.resampling import AxisTrace, ResamplingTrace
    from wildcam.enlargement import whole_photo_reading

    uniform = ResamplingTrace(AxisTrace(1.5, 30.0, True), AxisTrace(1.5, 30.0, True))
    stretch = ResamplingTrace(AxisTrace(1.6, 30.0, True), AxisTrace(1.2, 30.0, True))
    asked = []

    def evidence(frame):
        asked.append(frame)
        return -0.2 if frame is None else -1.0  # the copy's own frame explains the scene better

    assert whole_photo_reading(uniform, (720, 540), evidence) == (True, pytest.approx(0.8))
    assert set(asked) == {None, (720, 540)}
    assert whole_photo_reading(uniform, (720, 540), evidence, min_log_odds=1.0) == (False, pytest.approx(0.8))
    assert whole_photo_reading(stretch, (720, 540), evidence) is None  # a stretch is no whole photo
    assert whole_photo_reading(uniform, None, evidence) is None  # already read as its own frame


def test_column_exactness_finds_an_enlargements_dependent_columns():
    """Enlarged columns are exact mixes of their neighbours, for every kernel and factor here."""
    from wildcam.cues.lines import to_grey
    from wildcam.cues.resampling_checks import MAX_EXACTNESS, column_exactness
    from wildcam.cues.resampling_signals import axis_lines

    photo = _texture(3, 640, 480)
    for interpolation in (cv2.INTER_LINEAR, cv2.INTER_CUBIC, cv2.INTER_LANCZOS4):
        for factor in (1.15, 1.6):
            edited = _enlarge(photo, factor, 1.0, 7, 0, interpolation)
            assert column_exactness(axis_lines(to_grey(edited), 1), factor) < 5 * MAX_EXACTNESS
            assert detect_resampling(edited).x.detected


def test_column_exactness_normal_equations_are_the_design_matrices():
    """The lag sums give the same least-squares systems as design matrices built column by column
    (each column's neighbours at +-1 .. +-EXACT_TAPS, then a constant)."""
    from wildcam.cues.resampling_checks import EXACT_TAPS, _neighbour_normal_equations

    gt = np.random.default_rng(5).normal(100.0, 40.0, size=(37, 23))  # 37 columns of 23 rows
    offsets = np.array([o for o in range(-EXACT_TAPS, EXACT_TAPS + 1) if o != 0])
    cols = np.arange(EXACT_TAPS, 37 - EXACT_TAPS)
    gram, moment = _neighbour_normal_equations(gt, cols, offsets)
    for i, x in enumerate(cols):
        design = np.column_stack([gt[x + o] for o in offsets] + [np.ones(23)])
        np.testing.assert_allclose(gram[i], design.T @ design, rtol=1e-12)
        np.testing.assert_allclose(moment[i], design.T @ gt[x], rtol=1e-12)


def test_a_shrink_read_as_an_enlargement_is_not_counted():
    """A shrink by 3/5 repeats its kernel's phases every 3 pixels, the pattern of an enlargement
    by 1.5, but no column is an exact mix of the others."""
    photo = _texture(3, 640, 480)
    for interpolation in (cv2.INTER_AREA, cv2.INTER_LINEAR):
        small = cv2.resize(photo, (384, 288), interpolation=interpolation)
        misread = detect_resampling(small, exact=False, whole_photo=False)
        assert misread.detected and abs(misread.x.factor - 1.5) < 0.01  # the misreading this guards against
        trace = detect_resampling(small)
        assert not trace.detected
        assert trace.x.exactness > -0.02 and trace.as_dict()["exactness"][0] == round(trace.x.exactness, 3)


def test_a_uniform_reading_counts_on_both_axes_or_on_neither(monkeypatch):
    """One axis failing the exactness check drops a uniform reading on both (a shrink's), and only
    that axis of a reading with two factors (an edit's); a uniform reading is held to its mean too.
    The factors (1.33, 1.62) lie at no short whole-pixel period (see the test below)."""
    lines = {1: np.zeros((4, 640)), 0: np.zeros((4, 480))}  # only their lengths are read

    def exactness_by_axis(values):
        return lambda g, reading: values[np.shape(g)[-1]]

    monkeypatch.setattr(resampling, "column_exactness", exactness_by_axis({640: -0.2, 480: -0.01}))
    x = resampling.AxisTrace(1.33, 30.0, True)
    x_checked, y_checked = resampling._exactness_checked(x, resampling.AxisTrace(1.33, 20.0, True), lines)
    assert not x_checked.detected and not y_checked.detected
    assert (x_checked.exactness, y_checked.exactness) == (-0.2, -0.01)
    x_checked, y_checked = resampling._exactness_checked(x, resampling.AxisTrace(1.62, 20.0, True), lines)
    assert x_checked.detected and not y_checked.detected
    x_checked, y_checked = resampling._exactness_checked(x, resampling.AxisTrace(1.62, 2.0, False), lines)
    assert x_checked.detected and math.isnan(y_checked.exactness)
    monkeypatch.setattr(resampling, "column_exactness", exactness_by_axis({640: -0.035, 480: -0.022}))
    x_checked, y_checked = resampling._exactness_checked(x, resampling.AxisTrace(1.33, 20.0, True), lines)
    assert not x_checked.detected and not y_checked.detected  # both pass alone, their mean does not
    x_checked, y_checked = resampling._exactness_checked(x, resampling.AxisTrace(1.62, 20.0, True), lines)
    assert x_checked.detected and y_checked.detected  # two factors: each axis on its own


def test_integer_period_finds_the_short_whole_pixel_periods_a_shrink_leaves():
    """A shrink by p / q repeats its kernel's phases every p pixels: readings 1 / (1 - k / p)."""
    from wildcam.cues.resampling_checks import integer_period

    assert integer_period(1.5, 640) == (1, 3)  # 0.75 (or 0.6) shrunk
    assert integer_period(1.25, 480) == (1, 5)  # 5/6
    assert integer_period(4.0 / 3.0, 640) == (1, 4)  # 0.8
    assert integer_period(9.0 / 8.0, 1600) == (1, 9)  # 0.9
    assert integer_period(1.8, 1600) == (4, 9)  # 0.9's fourth harmonic, folded
    assert integer_period(1.5 * 1.004, 640) is None  # 0.9 bins off at 640 px
    assert integer_period(1.5 * 1.004, 100) == (1, 3)  # within 0.3 bins of a short axis
    assert integer_period(1.437, 640) is None and integer_period(1.62, 480) is None
    assert integer_period(1.0 / (1.0 - 1.0 / 13.0), 4000) is None  # periods over INTEGER_PERIOD_MAX


def test_a_uniform_reading_at_a_short_period_needs_a_clearer_exactness(monkeypatch):
    """A uniform reading at a shrink's period must show exact columns more clearly (session 29);
    other readings, a stretch at 4/3 (4:3 to 16:9) among them, keep the ordinary limit."""
    from wildcam.cues.resampling_checks import INTEGER_PERIOD_MAX_EXACTNESS, MAX_EXACTNESS

    lines = {1: np.zeros((4, 640)), 0: np.zeros((4, 480))}
    between = (INTEGER_PERIOD_MAX_EXACTNESS + MAX_EXACTNESS) / 2.0  # passes the one, fails the other
    monkeypatch.setattr(resampling, "column_exactness", lambda g, reading: between)
    for factor, counted in ((1.5, False), (1.25, False), (1.437, True), (1.62, True)):
        x, y = resampling._exactness_checked(resampling.AxisTrace(factor, 30.0, True),
                                             resampling.AxisTrace(factor, 30.0, True), lines)
        assert x.detected is counted and y.detected is counted, factor
    for x_factor, y_factor in ((4.0 / 3.0, 1.0), (1.5, 1.25)):  # a stretch; two factors
        x, y = resampling._exactness_checked(resampling.AxisTrace(x_factor, 30.0, True),
                                             resampling.AxisTrace(y_factor, 30.0, y_factor > 1.0), lines)
        assert x.detected and y.detected is (y_factor > 1.0)
    monkeypatch.setattr(resampling, "column_exactness", lambda g, reading: 2.0 * INTEGER_PERIOD_MAX_EXACTNESS)
    x, y = resampling._exactness_checked(resampling.AxisTrace(1.5, 30.0, True), resampling.AxisTrace(1.5, 30.0, True),
                                         lines)
    assert x.detected and y.detected  # an enlargement by 1.5 with exact columns still counts


def test_a_shrink_by_three_quarters_is_not_read_as_an_enlargement():
    """OpenCV's area kernel at 0.75 repeats its phases every 3 pixels, the pattern of an enlargement
    by 1.5; the trace read it as one before session 29's rule, and the rule sets it aside."""
    rng = np.random.default_rng(0)
    photo = cv2.GaussianBlur((rng.random((480, 640)) * 255).astype(np.uint8), (0, 0), 1.0)
    small = cv2.resize(photo, (480, 360), interpolation=cv2.INTER_AREA)
    raw = detect_resampling(small, exact=False, whole_photo=False)
    assert raw.x.detected and raw.y.detected and abs(raw.x.factor - 1.5) < 0.003  # the misreading
    assert not detect_resampling(small, whole_photo=False).detected
    enlarged = cv2.resize(photo, (960, 720), interpolation=cv2.INTER_LINEAR)[37:517, 51:691]  # cropped back
    assert detect_resampling(enlarged).detected


HOLOLENS_FRAME = SHARED_DATA / "calibrated" / "hololens_video" / "sample-data__hololens-dataset__000__images__00093.jpg"


@pytest.mark.skipif(not HOLOLENS_FRAME.is_file(), reason="needs ../shared/data")
def test_a_shrink_read_on_one_axis_is_set_aside_when_its_partner_peaks_at_the_same_factor(monkeypatch):
    """A genuine frame shrunk by 0.9 (OpenCV area) shows the period-9 pattern of an enlargement by
    9/8 on both axes: x counts, y peaks at the same factor just short of counting. Read as one
    pattern on both axes (session 30's :func:`shrink_partner`), it needs clearly exact columns and
    is set aside. Session 36's cross-signal second axis (:func:`_promoted_across`) reads y as
    well, and the uniform reading is set aside by its exactness too; without both rules the x axis
    stood as an enlargement."""
    frame = load_image(HOLOLENS_FRAME).pixels
    h, w = frame.shape[:2]
    small = cv2.resize(frame, (round(w * 0.9), round(h * 0.9)), interpolation=cv2.INTER_AREA)
    trace = detect_resampling(small)
    assert not trace.detected
    assert trace.y.factor == pytest.approx(1.125, abs=0.002) and trace.y.strength >= 6.0
    monkeypatch.setattr(resampling, "shrink_partner", lambda x, y: False)
    assert not detect_resampling(small).detected
    monkeypatch.setattr(resampling, "_promoted_across", lambda x, y, x_signals, y_signals: (x, y))
    assert detect_resampling(small).set_aside_because == resampling.WHOLE_PHOTO_REASON  # session 37's rule alone
    before = detect_resampling(small, whole_photo=False)
    assert before.x.detected and not before.y.detected and before.x.factor == pytest.approx(1.125, abs=0.002)


def test_the_agreement_spectrum_is_the_geometric_mean_where_both_signals_are_usable():
    """Each spectrum in units of its threshold (here 1 and 0.625), the larger of three bins, the
    geometric mean on the first's frequencies, back in the first's units; usable where both are
    and away from 0.5 cycles / pixel."""
    freqs = np.linspace(0.0, 0.5, 101)
    first, second = np.ones(101), np.full(101, 0.625)  # both at 1 in units of their thresholds
    first[40], second[41] = 4.0, 0.625 * 9.0  # one bin apart: still one peak
    second[70] = 0.625 * 16.0  # the second signal alone
    usable = np.ones(101, bool)
    usable[20] = False
    _, combined, both = resampling.agreement_spectrum(
        (freqs, first, usable), (freqs, second, np.ones(101, bool)), 1.0, 0.625
    )
    assert combined[40] == pytest.approx(6.0) and combined[70] == pytest.approx(4.0)
    assert combined[10] == pytest.approx(1.0)
    assert not both[20] and both[40] and not both[100]  # 0.5 is within the Nyquist band


@pytest.mark.parametrize(("seed", "axis", "factor"), [(7, "y", 1.8979), (8, "x", 1.3266)])
def test_a_jpeg_saved_edit_both_interpolating_signals_show_is_found_by_their_agreement(monkeypatch, seed, axis, factor):
    """The TUM photo edited by the paper's protocol and saved at quality 90: the JPEG leaves this
    axis's predictor peak just under its threshold, but the smoothness signal peaks at the same
    frequency, so the two together count (measured: 0.83 -> 0.90 of such edits found)."""
    photo = load_image(DATA / "tum_office.jpg").pixels
    intr = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited, _, T = random_resize_crop(photo, intr, np.random.default_rng(seed), (1.0, 2.0))
    assert T[0 if axis == "x" else 1, 0 if axis == "x" else 1] == pytest.approx(factor, rel=1e-3)
    saved = jpeg_round_trip(edited, 90)
    found = getattr(detect_resampling(saved), axis)
    assert found.detected and found.signal == "agreement" and found.factor == pytest.approx(factor, rel=0.02)
    monkeypatch.delitem(resampling.SIGNALS, "agreement")
    monkeypatch.setattr(resampling, "_promoted_across", lambda x, y, x_signals, y_signals: (x, y))
    assert not getattr(detect_resampling(saved), axis).detected


def test_a_jpeg_saved_edits_second_axis_counts_from_another_signal(monkeypatch):
    """The TUM photo edited by (1.625, 1.898) and saved at quality 90, without the agreement
    signal: x shows in the predictor; y's predictor peak (0.97 of its threshold, runner-up 0.57 of
    it) is not dominant enough for the same-signal rule, but counts as a second axis
    (:func:`_promoted_across`), at the right factor."""
    photo = load_image(DATA / "tum_office.jpg").pixels
    intr = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    edited, _, T = random_resize_crop(photo, intr, np.random.default_rng(7), (1.0, 2.0))
    saved = jpeg_round_trip(edited, 90)
    monkeypatch.delitem(resampling.SIGNALS, "agreement")
    trace = detect_resampling(saved)
    assert trace.x.detected and trace.y.detected and trace.y.signal == "predictor"
    assert trace.y.factor == pytest.approx(T[1, 1], rel=0.02) and trace.y.margin < 1.0
    assert trace.y.runner_up <= resampling.SECOND_AXIS_MAX_RUNNER_UP * trace.y.strength
    monkeypatch.setattr(resampling, "_promoted_across", lambda x, y, x_signals, y_signals: (x, y))
    assert not detect_resampling(saved).y.detected


def test_a_second_axis_from_another_signal_needs_a_clear_reading():
    """The cross-signal rule on given readings: it counts the undetected axis's clearest reading
    in the predictor or the agreement from 0.6 of that signal's threshold with a runner-up of at
    most 0.6 of it, not in the smoothness, not the content's period, and only when the other axis
    is detected."""
    promoted = resampling._promoted_across
    found = resampling.AxisTrace(1.5, 30.0, True, 5.0, "smoothness")
    quiet = resampling.AxisTrace(1.0, 0.0, False, 0.0, "smoothness")
    threshold = resampling.DEFAULT_MIN_STRENGTH * resampling.SIGNALS["predictor"].threshold_scale  # 8

    def reading(factor, margin, runner_up_share, signal="predictor", content=0.0):
        strength = margin * resampling.DEFAULT_MIN_STRENGTH * resampling.SIGNALS[signal].threshold_scale
        return resampling.AxisTrace(factor, strength, False, runner_up_share * strength, signal, content)

    clear = {"predictor": reading(1.3, 0.7, 0.5), "agreement": reading(1.31, 0.65, 0.5, "agreement"),
             "smoothness": reading(1.7, 0.9, 0.1, "smoothness")}
    x, y = promoted(found, quiet, {}, clear)
    assert x is found and y.detected and y.factor == 1.3 and y.strength == pytest.approx(0.7 * threshold)
    x, y = promoted(quiet, found, clear, {})
    assert x.detected and x.factor == 1.3 and y is found
    for unclear in (reading(1.3, 0.55, 0.5), reading(1.3, 0.7, 0.65), reading(1.3, 0.7, 0.5, content=0.9)):
        assert not promoted(found, quiet, {}, {"predictor": unclear})[1].detected
    assert not promoted(found, quiet, {}, {"smoothness": reading(1.3, 0.9, 0.1, "smoothness")})[1].detected
    neither = promoted(quiet, quiet, clear, clear)
    assert not neither[0].detected and not neither[1].detected


# ----------------------------------------------------------- whole photos resampled (session 37)
@settings(max_examples=12, deadline=None)
@given(factor=st.floats(1.15, 1.85), offset=st.integers(0, 40))
def test_the_origin_phase_moves_with_the_crop_offset(factor, offset):
    """A whole photo enlarged (half-pixel convention) has its pattern centred on its first column,
    at the frequency ``f = (n - w) / n``. Cropped ``d`` columns in (``N = n - d`` left), the
    pattern lies ``2 d f`` half-periods off. :func:`origin_phase` reads it at its peak, or, where
    the peak lies within 0.2 bins of the whole-photo frequency ``nu = m / N`` nearest it and a
    folded harmonic lies beside ``nu``, at ``nu``: ``(f - nu) N`` half-periods further. A crop
    whose own pattern has a folded harmonic beside it has its peak pulled off ``f`` (its phase
    with it, by up to 0.1), and is left out: a crop's phase is arbitrary anyway."""
    photo = _texture(11, 320, 240)
    big = cv2.resize(photo, (round(320 * factor), 240), interpolation=cv2.INTER_LINEAR)
    factor = big.shape[1] / 320  # the factor of the integer size
    columns = big.shape[1] - offset
    lines = cv2.cvtColor(big[:, offset:], cv2.COLOR_RGB2GRAY).astype(np.float32)
    f = 1.0 - 1.0 / factor
    assume(offset == 0 or not resampling_checks.harmonic_beside(f, columns))
    measured, snr, shift = resampling_checks.origin_phase(lines, factor)
    assert snr > 10 and abs(shift) < 0.3
    nu = round(f * columns + shift) / columns
    pulled = abs(f * columns + shift - nu * columns) < 0.2 and resampling_checks.harmonic_beside(nu, columns)
    expected = 2.0 * offset * f + ((f - nu) * columns if pulled else 0.0)
    distance = min(abs((measured - sign * expected + 0.5) % 1.0 - 0.5) for sign in (1.0, -1.0))
    assert distance < 0.06


@settings(max_examples=12, deadline=None)
@given(width=st.integers(300, 700), factor=st.floats(1.15, 1.9), cubic=st.booleans(), seed=st.integers(0, 99))
def test_a_whole_photo_resized_reads_centred(width, factor, cubic, seed):
    """Any width and factor, folded harmonics or not: a whole photo enlarged reads within 0.03
    half-periods of its first column (the rule's tolerance is 0.1)."""
    photo = _texture(seed, width, 200)
    size = round(width * factor)
    big = cv2.resize(photo, (size, 200), interpolation=cv2.INTER_CUBIC if cubic else cv2.INTER_LINEAR)
    lines = cv2.cvtColor(big, cv2.COLOR_RGB2GRAY).astype(np.float32)
    phase = resampling_checks.origin_phase(lines, size / width)
    assert phase.snr > 10 and abs(phase.offset) < 0.03


@pytest.mark.parametrize(("width", "size"), [(320, 427), (400, 533), (507, 760)])
def test_a_harmonic_folded_beside_the_fundamental_does_not_move_the_origin_phase(width, size):
    """Enlarged 320 -> 427 columns, the pattern's 3rd harmonic folds to 106 / 427, one bin beside
    the fundamental (107 / 427), and pulls the windowed sum's peak a tenth of a bin off: read at
    the peak, the phase was 0.10 half-periods off (session 38). Read at the whole-photo frequency
    it is centred (so are the other two: the 3rd and the 2nd harmonic one bin beside)."""
    assert resampling_checks.harmonic_beside(1.0 - width / size, size)
    big = cv2.resize(_texture(11, width, 240), (size, 240), interpolation=cv2.INTER_LINEAR)
    lines = cv2.cvtColor(big, cv2.COLOR_RGB2GRAY).astype(np.float32)
    assert abs(resampling_checks.origin_phase(lines, size / width).offset) < 0.03


def test_a_shrunk_camera_jpegs_block_grid_is_set_aside():
    """A JPEG's 8-pixel block grid shrunk by 0.9 repeats every 7.2 pixels, the pattern of an
    enlargement by 1 / (1 - 1 / 7.2) = 1.161, on both axes; it is centred on the photo's origin,
    and the trace is set aside. Read on one axis only (a lighter compression), the same pattern on
    the other axis says so."""
    photo = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    h, w = photo.shape[:2]
    for quality, axes in ((70, (True, True)), (80, (True, False))):
        small = cv2.resize(jpeg_round_trip(photo, quality), (round(w * 0.9), round(h * 0.9)),
                           interpolation=cv2.INTER_AREA)
        raw = detect_resampling(small, whole_photo=False)
        assert (raw.x.detected, raw.y.detected) == axes and raw.x.factor == pytest.approx(1 / (1 - 1 / 7.2), abs=0.002)
        trace = detect_resampling(small)
        assert not trace.detected and trace.set_aside_because == resampling.WHOLE_PHOTO_REASON
        assert trace.as_dict()["set_aside"] == resampling.WHOLE_PHOTO_REASON


def test_the_papers_edits_keep_their_traces():
    """The paper's edit crops an enlargement at a random offset, so the origin rule leaves its
    traces but for a chance: two factors alike (6 % of the edits) whose two phases both fall
    within the tolerance (about 4 % of those). Of these 40 edits one is such (HoloLens, seed 5:
    1.806 x 1.808, phases 0.03 and 0.095 half-periods)."""
    found, set_aside = 0, 0
    for name in ("tum_office.jpg", "hololens.jpg"):
        photo = np.asarray(Image.open(DATA / name).convert("RGB"))
        h, w = photo.shape[:2]
        for seed in range(20):
            edited, _, _ = random_resize_crop(photo, Intrinsics(500.0, 500.0, (w - 1) / 2, (h - 1) / 2, w, h),
                                              np.random.default_rng(seed))
            trace = detect_resampling(edited)
            set_aside += trace.set_aside_because == resampling.WHOLE_PHOTO_REASON
            found += trace.detected
    assert set_aside <= 2 and found >= 34


def test_a_whole_photo_stretched_on_one_axis_keeps_its_reading():
    """Enlarged along x only, the other axis shows no pattern: a stretch, not a shrink's grid."""
    photo = np.asarray(Image.open(DATA / "tum_office.jpg").convert("RGB"))
    stretched = cv2.resize(photo, (960, 480), interpolation=cv2.INTER_LINEAR)
    trace = detect_resampling(stretched)
    assert trace.set_aside_because is None and trace.x.detected and not trace.y.detected
    assert trace.x.factor == pytest.approx(1.5, abs=0.01)


def test_resampled_as_a_whole_on_given_phases(monkeypatch):
    """The rule on given phases (``(offset, snr)`` by axis and reading): every detected reading
    centred; two readings alike to the rounding of a uniform resize need nothing more; others
    need one reading to show, clear and centred, on the other axis as well."""
    lines = {1: np.zeros((4, 640)), 0: np.zeros((4, 480))}  # only their lengths are read
    phases: dict[tuple[int, float], tuple[float, ...]] = {}
    monkeypatch.setattr(resampling, "origin_phase", lambda g, reading, **_: resampling_checks.OriginPhase(
        *phases.get((np.shape(g)[-1], round(reading, 4)), (0.4, 1.0, 0.0))))

    def trace(sx, sy):
        return resampling.ResamplingTrace(resampling.AxisTrace(sx or 1.0, 30.0, sx is not None),
                                          resampling.AxisTrace(sy or 1.0, 30.0, sy is not None))

    assert not resampling.resampled_as_a_whole(trace(None, None), lines)
    phases.update({(640, 1.1765): (0.03, 20.0, 0.0), (480, 1.1766): (-0.05, 15.0, 0.0)})
    assert resampling.resampled_as_a_whole(trace(1.1765, 1.1766), lines)  # one factor, both centred
    phases[(480, 1.1766)] = (0.2, 15.0, 0.0)
    assert not resampling.resampled_as_a_whole(trace(1.1765, 1.1766), lines)  # y off its origin
    phases.update({(640, 1.157): (0.04, 20.0, 0.0), (480, 1.136): (-0.05, 20.0, 0.0)})
    assert not resampling.resampled_as_a_whole(trace(1.157, 1.136), lines)  # alike within 0.02, not 0.005
    phases[(480, 1.157)] = (0.02, 2.0, 0.0)  # x's reading on y: centred but not clear
    assert not resampling.resampled_as_a_whole(trace(1.157, 1.136), lines)
    phases[(480, 1.157)] = (0.02, 5.0, 1.5)  # clear, but another frequency's peak (y's own)
    assert not resampling.resampled_as_a_whole(trace(1.157, 1.136), lines)
    phases[(480, 1.157)] = (0.02, 5.0, 0.2)
    assert resampling.resampled_as_a_whole(trace(1.157, 1.136), lines)
    assert resampling.resampled_as_a_whole(trace(1.157, None), lines)  # one axis, its reading across
    phases[(480, 1.157)] = (0.3, 5.0, 0.2)
    assert not resampling.resampled_as_a_whole(trace(1.157, None), lines)


FOX_FRAME = SHARED_DATA / "calibrated" / "phone_fox" / "data__nerf__fox__images__0021.jpg"


@pytest.mark.skipif(not FOX_FRAME.is_file(), reason="needs ../shared/data")
def test_a_video_frame_shrunk_from_1920_to_1600_is_calibrated_as_genuine():
    """The ``phone_fox`` frames are camera JPEGs of 1080 x 1920 shrunk to 900 x 1600 (5/6): their
    8-pixel block grid repeats every 6.67 pixels, which the trace reads as an enlargement by
    1.1765 on both axes (before session 37 the calibration took them for crops of an
    enlargement: focal 18 % long, K non-square). The pattern is centred on the photo's origin."""
    item = load_image(FOX_FRAME)
    raw = detect_resampling(item.pixels, whole_photo=False)
    assert raw.detected and raw.y.factor == pytest.approx(1 / (1 - 1 / (8 * 5 / 6)), abs=0.002)
    result = Calibrator().calibrate(item, use_exif=False)
    assert result.evidence["resampling"]["set_aside"] == resampling.WHOLE_PHOTO_REASON
    assert result.camera_model == "simple" and result.intrinsics.fx == result.intrinsics.fy


def test_an_aliased_axis_is_phased_at_its_reading(monkeypatch):
    """An axis dealiased to 2.5 was read at 5/3; its pattern is looked for there."""
    asked = []

    def centred(g, reading, **_):
        asked.append(round(reading, 4))
        return resampling_checks.OriginPhase(0.0, 9.0, 0.0)

    monkeypatch.setattr(resampling, "origin_phase", centred)
    axis = resampling.AxisTrace(2.5, 30.0, True, aliased=True)
    assert axis.reading == pytest.approx(5 / 3) and resampling.AxisTrace(1.5, 30.0, True).reading == 1.5
    lines = {1: np.zeros((4, 640)), 0: np.zeros((4, 480))}
    assert resampling.resampled_as_a_whole(resampling.ResamplingTrace(axis, axis), lines)
    assert asked == [1.6667, 1.6667]
