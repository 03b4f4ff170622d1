"""Calibration benchmark on real photos of cameras not used for training (the paper's Table 2 style).

Run: ``python benchmarks/bench_calibration.py [--weights W] [--max-per-source N]``.

For every undistorted source of ``../shared/data/calibrated`` except the training sources
(``cubefaces`` by default), per image:

* genuine photo: e_f of ``--method field`` with ``--camera simple`` / ``full`` / ``auto``, of the
  vanishing points alone, of ``fused`` (the default: ``--camera auto``), of the default method
  with ``--camera simple`` / ``full`` (``f-simple``, ``f-full``), and of the FoV-60 baseline
  (60 degrees across the long side, centred principal point);
* edited photo (the paper's protocol: each axis resized by U(1, 2), cropped back to the original
  size, seeded by the photo's index in its folder, so that photo ``i`` of every folder gets the
  same draw; ``--independent-edits`` draws each photo's edit on its own): e_f and e_b of ``full``
  (the field alone), ``fused``, ``f-full`` and the baseline.

Prints per-source means, their average over sources (each source counts once), the signed
median f_hat / f of fused, the share of photos whose vanishing points are trusted (probability
of being right >= 0.5), where the edited photos' ``f-full`` error comes from (per source: the
photos whose trace has the edit's factors, their e_f, and the focal of their shrunk-back copy
against the genuine photos' own), and the end-to-end time per 640x480 photo. The fusion's confidence
parameters are fitted leave-one-source-out: each source's fused row uses parameters fitted on
the other sources only; the parameters fitted on all sources are printed (and written with
``--json``) for the weights' card. Like ``wildcam calibrate``, the fused rows use a photo's
EXIF focal when it has one (``--method vp``, the ``vp`` row, does not): of the folders here only
``exif_consumer`` keeps EXIF, and its ground truth *is* its EXIF focal, so its fused rows show
what EXIF gives when the fusion keeps it (photos whose EXIF was stripped get the other cues).
Edited photos carry no EXIF; ``--edit-interpolation`` picks the kernel of their enlargement
(OpenCV; bilinear by default), ``--edit-convention`` where a bilinear one samples the original
(:data:`wildcam.camera.RESIZE_CONVENTIONS`; OpenCV's ``half_pixel`` by default). As the
calibrator does, a photo whose crop is placed uses its chromatic centre there, and ``f-full``
merges it into the principal point of a 4-DoF answer whose crop was not placed (``--camera
full`` measures every photo's).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import pickle
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from wildcam.calibrator import Calibrator, field_answers_alone, fuse_intrinsics, trace_for_calibration
from wildcam.camera import RESIZE_CONVENTIONS, Intrinsics
from wildcam.camera_choice import choose_camera_model, quarter_turned_choice, simple_camera_of
from wildcam.crop_placement import chromatic_merged, crop_principal_point
from wildcam.cues.chromatic import chromatic_centre
from wildcam.cues.crop_position import crop_lines
from wildcam.cues.resampling import detect_resampling, undoes_enlargement
from wildcam.cues.vanishing import estimate_from_segments, estimate_from_vanishing_points
from wildcam.data.augment import random_resize_crop
from wildcam.data.datasets import load_shared_sources
from wildcam.enlargement import undone_camera, undone_copy, undone_frame_size, whole_photo_reading
from wildcam.exif import exif_describes_frame, focal_from_exif
from wildcam.fusion import FusionSettings
from wildcam.io import LoadedImage, jpeg_round_trip, load_image
from wildcam.metrics import e_b, e_f
from wildcam.model.weights import DEFAULT_WEIGHTS, sha256_of
from wildcam.solvers import CalibrationError

sys.path.insert(0, str(Path(__file__).resolve().parent))

from edit_draws import edit_seed  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: simple / full / auto: the field alone (``--method field``); vp: ``--method vp``; fused: the
#: default (``--camera auto``); f-simple / f-full: the default method with ``--camera simple|full``
#: "-nt": the same without the resampling trace (``undo_resampling=False``)
GENUINE = ("simple", "full", "auto", "vp", "fused", "fused-nt", "f-simple", "f-full", "fov60")
EDITED = ("full", "fused", "f-full", "f-full-nt", "fov60")
#: ``--edit-interpolation``: how the edited photos are enlarged
EDIT_INTERPOLATIONS = {"bilinear": cv2.INTER_LINEAR, "bicubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4,
                       "nearest": cv2.INTER_NEAREST}
#: fusion parameters searched (leave-one-source-out) for the fused rows
GRID = {
    "field_sigma": (0.2, 0.3, 0.5, 1.0),
    "field_trust": (1.0, 0.8, 0.5),
    "vp_sigma": (0.04, 0.08, 0.12),
    "vp_odds_scale": (0.5, 1.0, 2.0, 4.0),
    "max_aspect_deviation": (0.2, 0.4, 10.0),  # 10: never judged edited by its aspect
    "max_centre_deviation": (0.3, 0.6, 10.0),
    "solver_threshold": (0.02, 0.05),
}


def fov60(width: int, height: int) -> Intrinsics:
    return Intrinsics.from_fov(60.0, width, height)


THRESHOLDS = (0.02, 0.05, 0.1)


def collect(cal: Calibrator, item: LoadedImage, truth: Intrinsics, seed: int) -> dict:
    """Everything the variants need from one image: the field's 4-DoF and 1-DoF solves at each
    solver threshold of ``THRESHOLDS``, the field of a portrait-shaped image turned by 90 degrees
    (the quarter-turn check of ``camera="auto"``; None for other shapes), and the vanishing-point estimate."""
    w, h = item.size
    field, c2p = cal.predict_fields([item.pixels])[0]
    out = {"truth": truth, "size": (w, h), "solves": {}, "vp": None, "exif": focal_from_exif(item.exif, w, h),
           "exif_full_frame": exif_describes_frame(item.exif, w, h), "seed": seed,
           "turned_field": cal.turned_field(item.pixels) if h > w else None}  # the check is for portrait shapes
    for threshold in THRESHOLDS:
        solves = out["solves"].setdefault(threshold, {"full": None, "simple": None})
        for camera in ("full", "simple"):
            try:
                _, full, simple = Calibrator.solve_field(field, c2p, (w, h), camera, seed=seed, threshold=threshold,
                                                         field_offset=cal.field_offset, long_side=cal.long_side)
            except CalibrationError:
                continue
            solves[camera] = full if camera == "full" else simple
    vp = estimate_from_vanishing_points(item.pixels, seed=seed)
    if vp.intrinsics is not None and vp.confidence > 0:
        out["vp"] = (vp.focal, vp.confidence)
    # a placed crop's vanishing points are fitted again at its principal point (refocused_at_placed_centre)
    out["vp_segments"] = vp.segments if vp.intrinsics is not None else None
    return out


_FUSED: dict[tuple, tuple] = {}  # the grid search repeats the same fusions


_TURNED: dict[tuple, tuple] = {}


def auto_choice(rec: dict, params: dict) -> tuple[str, dict]:
    """``(camera, solves)`` that ``camera="auto"`` takes for one record: the choice of
    :func:`~wildcam.camera_choice.choose_camera_model`, then its quarter-turn check
    (:func:`~wildcam.camera_choice.quarter_turned_choice`, memoised), which may also give the simple
    solve of the turned photo's field."""
    solves = rec["solves"][params["solver_threshold"]]
    thresholds = {k: params[k] for k in ("max_aspect_deviation", "max_centre_deviation")}
    have = solves["full"] or solves["simple"]
    chosen = choose_camera_model(solves["full"], solves["simple"], **thresholds) if have else "simple"
    key = (id(rec), chosen, params["solver_threshold"], *thresholds.values())
    if key not in _TURNED:
        _TURNED[key] = quarter_turned_choice(
            chosen, solves["full"], solves["simple"], lambda: rec["turned_field"], rec["size"], thresholds,
            seed=rec["seed"], threshold=params["solver_threshold"],
        )
    chosen, simple, _ = _TURNED[key]
    return chosen, {**solves, "simple": simple}


def fused(rec: dict, chosen: str, params: dict, use_field: bool = True, use_exif: bool = True,
          solves: dict | None = None) -> Intrinsics:
    """K of :func:`fused_with_sigma`."""
    return fused_with_sigma(rec, chosen, params, use_field, use_exif, solves=solves)[0]


def fused_with_sigma(
    rec: dict, chosen: str, params: dict, use_field: bool = True, use_exif: bool = True, own_frame: bool = False,
    solves: dict | None = None,
) -> tuple[Intrinsics, float]:
    """``(K, focal sigma)`` of :func:`wildcam.field_calibration.fuse_intrinsics` of one record
    (memoised); the EXIF focal is used when the photo has one and ``use_exif`` (the default
    product does, ``--method vp`` not). ``own_frame``: the prior of the record's own size, not
    of its ``frame_size`` (a shrunk-back copy read as a whole photo). ``solves``: the field's
    solves to fuse (default: the record's at the threshold; :func:`auto_choice` may give others)."""
    fusion = fused_fusion(rec, chosen, params, use_field, use_exif, own_frame, solves)
    return fusion[0], fusion[2].sigma


def fused_fusion(rec: dict, chosen: str, params: dict, use_field: bool = True, use_exif: bool = True,
                 own_frame: bool = False, solves: dict | None = None,
                 vanishing_points: tuple[float, float] | None | str = "record") -> tuple:
    """:func:`wildcam.field_calibration.fuse_intrinsics`'s ``(K, model, fusion)`` of one record (memoised);
    ``vanishing_points``: ``(focal, confidence)`` or None instead of the record's own."""
    settings = FusionSettings.from_card(params)
    solves = solves or rec["solves"][params["solver_threshold"]]
    vps = rec["vp"] if vanishing_points == "record" else vanishing_points
    key = (id(rec), chosen, settings, use_field, use_exif, params["solver_threshold"], own_frame,
           id(solves["simple"]), vps)
    if key not in _FUSED:
        frame = None if own_frame else rec.get("frame_size")
        exif = rec.get("exif") if use_exif else None
        full_frame = rec.get("exif_full_frame", False)
        if own_frame:  # the EXIF focal of the record's own frame, as the calibrator reads it
            exif = rec.get("exif_own_frame") if use_exif else None
            full_frame = rec.get("exif_full_frame_own", False)
        _FUSED[key] = fuse_intrinsics(
            rec["size"], chosen, solves["full"], solves["simple"], settings,
            vanishing_points=vps, exif=exif, exif_full_frame=full_frame, use_field=use_field,
            frame_size=frame,
        )
    return _FUSED[key]


#: the variants that go through an enlarged photo's undone copy, as :meth:`Calibrator.calibrate`
#: does (``fused``: camera auto; ``f-full``: camera full), and each one's requested camera
TRACED = {"fused": "auto", "f-full": "full", "f-simple": "simple"}
#: the variant of the undone copy per camera model
UNDONE_VARIANT = {"simple": "f-simple", "auto": "fused", "full": "f-full"}


def variant(rec: dict, name: str, params: dict, place: bool = True) -> tuple[Intrinsics, bool]:
    """``(K, field_failed)`` of one variant (:func:`plain_variant`); with ``place``, ``f-full``'s
    4-DoF answer whose crop was not placed gets the photo's chromatic centre merged into its
    principal point, as :func:`wildcam.staging.finish_photo` does for ``--camera full``."""
    k, failed = plain_variant(rec, name, params, place)
    if name == "f-full" and place and rec.get("chromatic") is not None and merges_chromatic(rec, params):
        k = chromatic_merged(k, rec["chromatic"])
    return k, failed


def merges_chromatic(rec: dict, params: dict) -> bool:
    """Whether ``f-full`` of ``rec`` is a 4-DoF answer whose crop the calibrator did not place."""
    if rec.get("undone") is not None and undoes_enlargement(rec["trace"], "full"):
        camera = undone_camera(rec["trace"], "full")
        placed = whole_photo(rec, camera, params) is None and rec.get("crop_lines") is not None
        return not placed
    return rec["solves"][params["solver_threshold"]]["full"] is not None


def plain_variant(rec: dict, name: str, params: dict, place: bool = True) -> tuple[Intrinsics, bool]:
    """``(K, field_failed)`` of one variant; a failed field solve is scored as the FoV-60 guess.
    ``fused`` and ``vp`` are what :meth:`Calibrator.calibrate_with_field` answers with those
    parameters (``vp``: ``method="vp"``, the prior and the vanishing points). ``fused`` and
    ``f-full`` of a photo with a resampling trace are those of its undone copy, mapped back;
    ``fused-nt`` / ``f-full-nt`` ignore the trace. With ``place`` (the product's answer), a photo
    undone on both axes gets its crop's principal point placed
    (:func:`wildcam.crop_placement.crop_principal_point`; it changes no focal, so the fits skip it)."""
    w, h = rec["size"]
    if name.endswith("-nt"):
        name = name[:-3]
    elif name in TRACED and rec.get("undone") is not None and undoes_enlargement(rec["trace"], TRACED[name]):
        camera = undone_camera(rec["trace"], TRACED[name])
        inner, failed = variant(rec["undone"], UNDONE_VARIANT[camera], {**params, **params.get("undone", {})})
        whole = whole_photo(rec, camera, params)
        if whole is not None:
            inner = whole
        k = inner.transformed(rec["to_photo"], w, h)
        if TRACED[name] == "simple":
            return simple_camera_of(k), failed
        if place and whole is None and rec.get("crop_lines") is not None:
            assert UNDONE_VARIANT[camera] == "f-simple"  # both axes undone: the copy is a simple camera
            sigma = fused_with_sigma(rec["undone"], "simple", {**params, **params.get("undone", {})})[1]
            full = rec["undone"]["solves"][params["solver_threshold"]]["full"]
            field = None if full is None else full.intrinsics.transformed(rec["to_photo"], w, h)
            k, note = placed(rec, k, None if field is None else (field.cx, field.cy), sigma)
            k = refocused(rec, k, note, {**params, **params.get("undone", {})})
        return k, failed
    if name == "fov60":
        return fov60(w, h), False
    if name == "vp":
        return fused(rec, "simple", params, use_field=False, use_exif=False), False
    solves = rec["solves"][params["solver_threshold"]]
    if name in ("simple", "full"):
        solve = solves[name]
        return (solve.intrinsics, False) if solve is not None else (fov60(w, h), True)
    if name == "f-simple":
        return fused(rec, "simple", params), False
    if name == "f-full":  # with a failed 4-DoF solve the calibrator fuses the prior and vanishing points
        if solves["full"] is None:
            return fused(rec, "simple", params, use_field=False), False
        if field_answers_alone("fused", "full", solves["full"], params["full_focal"]):
            return solves["full"].intrinsics, False
        return fused(rec, "full", params), False
    chosen, solves = auto_choice(rec, params)
    if name == "auto":
        solve = solves[chosen]
        return (solve.intrinsics, False) if solve is not None else (fov60(w, h), True)
    if field_answers_alone("fused", chosen, solves["full"], params["full_focal"]):
        return solves["full"].intrinsics, False
    return fused(rec, chosen, params, solves=solves), False


def whole_photo(rec: dict, camera: str, params: dict) -> Intrinsics | None:
    """The copy's K read as the whole photo enlarged, when the calibrator reads it so
    (:func:`wildcam.enlargement.whole_photo_reading` on the vanishing points' and prior's evidence
    of the copy, as ``finish_photo`` asks it); else None."""
    undone = rec["undone"]
    if camera != "simple":
        return None
    merged = {**params, **params.get("undone", {})}

    def scene_evidence(frame: tuple[int, int] | None) -> float:
        own = frame is None
        return fused_fusion(undone, "simple", merged, use_field=False, use_exif=False, own_frame=own)[2].log_evidence

    reading = whole_photo_reading(rec["trace"], undone.get("frame_size"), scene_evidence)
    if reading is None or not reading[0]:
        return None
    return fused_fusion(undone, "simple", merged, own_frame=True)[0]


_PLACED: dict[tuple, tuple[Intrinsics, dict]] = {}


def placed(rec: dict, k: Intrinsics, field_centre: tuple[float, float] | None,
           focal_sigma: float) -> tuple[Intrinsics, dict]:
    """``(K, note)``: ``k`` with the crop's principal point placed as the calibrator does
    (memoised), its focal refitted within the fusion's ``focal_sigma`` for the placement."""
    key = (id(rec), k.fx, k.fy, field_centre, focal_sigma)
    if key not in _PLACED:
        _PLACED[key] = crop_principal_point(
            k, rec["crop_lines"], rec["to_photo"], field_centre=field_centre, focal_sigma=focal_sigma,
            chromatic=rec.get("chromatic"), offsets=rec["trace"].offsets,
        )
    return _PLACED[key]


_REFOCUSED: dict[tuple, Intrinsics] = {}


def refocused(rec: dict, k: Intrinsics, note: dict, params: dict) -> Intrinsics:
    """``k`` (placed) with the copy's focal fused again, its vanishing points fitted at the placed
    principal point, as :func:`wildcam.staging.refocused_at_placed_centre` does (memoised);
    ``params``: the copies' fusion settings."""
    undone = rec["undone"]
    if not note.get("used") or undone.get("vp_segments") is None:
        return k
    key = (id(rec), k.fx, k.fy, k.cx, k.cy, FusionSettings.from_card(params), params["solver_threshold"])
    if key not in _REFOCUSED:
        w, h = undone["size"]
        at_copy = k.transformed(np.linalg.inv(rec["to_photo"]), w, h)
        vp = estimate_from_segments(undone["vp_segments"], w, h, seed=undone["seed"],
                                    principal_point=(at_copy.cx, at_copy.cy))
        answer = (vp.focal, vp.confidence) if vp.intrinsics is not None else None
        focal = fused_fusion(undone, "simple", params, vanishing_points=answer)[0].fx
        sx, sy = float(rec["to_photo"][0, 0]), float(rec["to_photo"][1, 1])
        _REFOCUSED[key] = Intrinsics(focal * sx, focal * sy, k.cx, k.cy, k.width, k.height)
    return _REFOCUSED[key]


def per_source_error(
    records: list[dict], name: str, params: dict, key: str = "genuine", path: str | None = None, place: bool = True
) -> tuple[float, float]:
    """Mean ``(e_f, e_b)`` of a variant over one source's ``key`` photos; ``path="traced"`` /
    ``"plain"`` keeps only those photos whose resampling trace was / was not detected (NaN when
    none is left)."""
    if path is not None:
        records = [r for r in records if (r[key].get("undone") is not None) == (path == "traced")]
        if not records:
            return math.nan, math.nan
    rows = [variant(r[key], name, params, place)[0] for r in records]
    truths = [r[key]["truth"] for r in records]
    return float(np.mean([e_f(k, t) for k, t in zip(rows, truths, strict=True)])), float(
        np.mean([e_b(k, t) for k, t in zip(rows, truths, strict=True)])
    )


#: the evidence weights of shrunk-back copies of enlarged photos (card key ``fusion_undone``),
#: fitted on the photos that take that path
UNDONE_GRID = {
    "field_sigma": (0.1, 0.2, 0.3, 0.5),
    "field_trust": (1.0, 0.8, 0.5),
    "vp_sigma": (0.04, 0.08, 0.12),
    "vp_odds_scale": (0.5, 1.0, 2.0, 4.0),
}


#: second stage: how much of the field's aspect and principal point a fused 4-DoF answer keeps
#: (``full_focal``: whether a 4-DoF answer is the field's own or has its focal fused; it only
#: matters for 4-DoF answers, so it is fitted here, where ``--camera full`` is in the objective)
FULL_GRID = {
    "full_focal": ("fused", "field"),
    "full_aspect_weight": (1.0, 0.5, 0.25),
    "full_centre_weight": (1.0, 0.5),
}
#: ``full_focal`` while the first stage is fitted
STAGE_ONE_FULL_FOCAL = "fused"


def _mean_over_sources(data: dict[str, list[dict]], terms: list[tuple[str, str, str]], params: dict) -> float:
    """Mean over sources of the sum of ``(variant, kind, path)`` e_f terms (NaN terms skipped)."""
    return float(
        np.nanmean(
            [
                np.nansum([per_source_error(recs, name, params, kind, path, False)[0] for name, kind, path in terms])
                for recs in data.values()
            ]
        )
    )


def fit_params(data: dict[str, list[dict]]) -> dict:
    """Fusion and camera-choice parameters minimising, over sources, the mean of the default
    product's (``fused``) e_f on genuine and on edited photos: the default must serve both,
    since a user's photo may have been cropped or resized. Each set of evidence weights is
    fitted on the photos it governs: the card's on the genuine photos without a detected
    resampling trace and on all edited photos as if none had one (an edit need not leave a
    trace: a crop, a shrink), ``undone`` (``UNDONE_GRID``) on the photos with one. Then, with those, the settings of
    ``FULL_GRID`` minimising the mean e_f + e_b of ``fused`` and ``f-full`` (``--camera full``),
    genuine and edited."""
    plain = [("fused", "genuine", "plain"), ("fused-nt", "edited", None)]
    best, best_score = None, float("inf")
    for values in itertools.product(*GRID.values()):
        params = {**dict(zip(GRID, values, strict=True)), "full_focal": STAGE_ONE_FULL_FOCAL}
        score = _mean_over_sources(data, plain, params)
        if score < best_score:
            best, best_score = params, score
    assert best is not None
    traced = [("fused", "genuine", "traced"), ("fused", "edited", "traced")]
    undone, best_score = {}, float("inf")
    for values in itertools.product(*UNDONE_GRID.values()):
        candidate = dict(zip(UNDONE_GRID, values, strict=True))
        score = _mean_over_sources(data, traced, {**best, "undone": candidate})
        if score < best_score:
            undone, best_score = candidate, score
    stage_one, best_score = {**best, "undone": undone}, float("inf")
    for values in itertools.product(*FULL_GRID.values()):
        params = {**stage_one, **dict(zip(FULL_GRID, values, strict=True))}
        score = np.mean(
            [
                sum(per_source_error(recs, name, params, kind))
                for recs in data.values()
                for name in ("fused", "f-full")
                for kind in ("genuine", "edited")
            ]
        )
        if score < best_score:
            best, best_score = params, score
    return best


def timing(cal: Calibrator, repeats: int) -> dict[str, float]:
    path = REPO / "assets" / "sample.jpg"
    out = {}
    for method in ("field", "fused"):
        times = []
        for _ in range(repeats + 1):  # the first run is a warm-up
            start = time.perf_counter()
            try:
                cal.calibrate(load_image(path), method=method)
            except CalibrationError:
                pass
            times.append(time.perf_counter() - start)
        out[method] = statistics.median(times[1:]) * 1e3
    return out


#: run in the child of :func:`cli_peak_memory`: the CLI, then its own high-water mark to stderr
_PEAK_PROBE = """
import atexit, runpy, sys
def report():
    for line in open('/proc/self/status'):
        if line.startswith('VmHWM:'):
            sys.stderr.write('PEAK_KB ' + line.split()[1] + chr(10))
atexit.register(report)
sys.argv = ['wildcam'] + sys.argv[1:]
runpy.run_module('wildcam.cli', run_name='__main__')
"""


def cli_peak_memory(weights: str | None) -> float:
    """Peak resident memory (MB) of ``wildcam calibrate`` on the sample, in a fresh process: its
    own ``VmHWM`` (Linux). The rusage peak of a child counts the pages it shared with this large
    process right after the fork (this script's 595 MB where the CLI alone peaks at 334), so it
    is only the fallback where ``/proc`` is missing."""
    args = ["calibrate", str(REPO / "assets" / "sample.jpg"), "--json"] + (["--weights", weights] if weights else [])
    child = subprocess.Popen([sys.executable, "-c", _PEAK_PROBE, *args], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    _, err = child.communicate()
    peaks = [line.split()[1] for line in err.splitlines() if line.startswith("PEAK_KB ")]
    if peaks:
        return int(peaks[-1]) / 1024
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", help="weights file (default: shipped model)")
    parser.add_argument("--root", default=str(REPO.parent / "shared" / "data" / "calibrated"))
    parser.add_argument("--train-sources", nargs="*", default=["cubefaces"])
    parser.add_argument("--max-per-source", type=int, default=12)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the fitted fusion parameters and the table here")
    parser.add_argument("--no-timing", action="store_true", help="skip the speed and memory figures")
    parser.add_argument("--in-sample", action="store_true",
                        help="score every source with the fit on all sources (the card's), not held out: what "
                        "benchmarks/bench_product_check.py measures through the product")
    parser.add_argument("--long-side", type=int, help="network input long side (default: the weights' own)")
    parser.add_argument("--edit-interpolation", choices=sorted(EDIT_INTERPOLATIONS), default="bilinear",
                        help="OpenCV interpolation of the edits' enlargement (default: bilinear)")
    parser.add_argument("--edit-convention", choices=sorted(RESIZE_CONVENTIONS), default="half_pixel",
                        help="where the edits' resize samples the original (default: half_pixel, OpenCV's; "
                        "paper_code: as the paper's released code edits; both need bilinear)")
    parser.add_argument("--edit-jpeg-quality", type=int, choices=range(1, 101), metavar="Q",
                        help="save the edited photos as JPEG at this quality (PIL, 4:2:0) before calibrating them, "
                        "as most edits are saved (default: not compressed)")
    parser.add_argument("--independent-edits", action="store_true",
                        help="draw each photo's edit on its own (seeded by folder and index); by default photo i of "
                        "every folder gets the same draw, the design the card was fitted on")
    parser.add_argument(
        "--cache",
        help="pickle of the per-image measurements (network solves and vanishing points): read when it was made "
        "with the same weights and sampling, else written; fusion experiments then skip the network",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights, long_side=args.long_side)
    sources: dict[str, list] = {}
    for name, records in load_shared_sources(args.root).items():  # one source per folder (camera set)
        folder = name.split("/")[0]
        if folder not in args.train_sources:
            sources.setdefault(folder, []).extend(records)

    weights_file = Path(args.weights) if args.weights else DEFAULT_WEIGHTS
    key = {"weights_sha256": sha256_of(weights_file), "max_per_source": args.max_per_source, "seed": args.seed,
           "records": "exif, frame check, simple from full, trace v14 (threshold 12.8, EXIF frame rule, exactness, "
                      "uniform, crop phase of three conventions), crop lines, chromatic centre of every photo, "
                      "own-frame EXIF of copies, turned field, vanishing-point segments",
           **({"long_side": args.long_side} if args.long_side else {}),
           **({"field_offset": cal.field_offset.to_card(), "field_offset_on": "4-DoF"}
              if cal.field_offset is not None else {}),
           **({"edit_interpolation": args.edit_interpolation} if args.edit_interpolation != "bilinear" else {}),
           **({"edit_convention": args.edit_convention} if args.edit_convention != "half_pixel" else {}),
           **({"edit_jpeg_quality": args.edit_jpeg_quality} if args.edit_jpeg_quality else {}),
           **({"independent_edits": True} if args.independent_edits else {}),
           "sources": sorted(sources)}
    data = load_cache(args.cache, key) if args.cache else None
    if data is None:
        data = measure(cal, sources, args)
        if args.cache:
            with open(args.cache, "wb") as fh:
                pickle.dump({"key": key, "data": data}, fh)
    main_tables(cal, data, args)


def load_cache(path: str, key: dict) -> dict[str, list[dict]] | None:
    """The cached measurements when ``path`` holds ones made under ``key``."""
    if not Path(path).is_file():
        return None
    with open(path, "rb") as fh:
        cached = pickle.load(fh)  # noqa: S301 - a file this script wrote
    return cached["data"] if cached.get("key") == key else None


def measure(cal: Calibrator, sources: dict[str, list], args: argparse.Namespace) -> dict[str, list[dict]]:
    """Genuine and edited measurements of up to ``max_per_source`` images of each source."""
    data: dict[str, list[dict]] = {}
    for name, records in sorted(sources.items()):
        picks = np.linspace(0, len(records) - 1, min(args.max_per_source, len(records))).round().astype(int)
        for index in sorted(set(picks.tolist())):
            record = records[index]
            item = load_image(record.path)
            rng = np.random.default_rng(edit_seed(args.seed, name, index, args.independent_edits))
            pixels, truth_edit, _ = random_resize_crop(
                item.pixels, record.intr, rng, (1.0, 2.0), EDIT_INTERPOLATIONS[args.edit_interpolation],
                args.edit_convention,
            )
            if args.edit_jpeg_quality:
                pixels = jpeg_round_trip(pixels, args.edit_jpeg_quality)
            edited = LoadedImage(pixels=pixels, path=item.path)
            data.setdefault(name, []).append(
                {
                    "genuine": traced(cal, item, collect(cal, item, record.intr, args.seed), args.seed),
                    "edited": traced(cal, edited, collect(cal, edited, truth_edit, args.seed), args.seed),
                }
            )
    return data


def traced(cal: Calibrator, item: LoadedImage, rec: dict, seed: int) -> dict:
    """``rec`` with the photo's resampling trace and, when it shows an enlargement, the record of
    the shrunk-back copy (``undone``; its prior and EXIF refer to the photo's frame) and the
    copy-to-photo pixel map (``to_photo``), as :meth:`Calibrator.calibrate_batch` uses them."""
    trace = trace_for_calibration(item, detect_resampling(item.pixels))
    out = {**rec, "trace": trace, "undone": None, "chromatic": chromatic_centre(item.pixels)}
    if trace.detected:
        copy, to_photo = undone_copy(item, trace)
        undone = collect(cal, copy, rec["truth"], seed)
        undone["frame_size"] = undone_frame_size(trace, item.size)
        # the copy's own frame (``collect``'s reading): what a whole photo enlarged refers to
        undone["exif_own_frame"], undone["exif_full_frame_own"] = undone["exif"], undone["exif_full_frame"]
        undone["exif"] = focal_from_exif(item.exif, *item.size)
        undone["exif_full_frame"] = exif_describes_frame(item.exif, *item.size)
        out["undone"] = undone
        out["to_photo"] = to_photo
        out["crop_lines"] = None if trace.beyond_2x else crop_lines(item.pixels, trace, seed=seed)
    return out


#: a trace's factors are "right" when both are within this (relative) of the edit's
TRACE_RIGHT = 0.02


def edit_breakdown(recs: list[dict], params: dict) -> dict[str, float]:
    """Where one source's edited ``f-full`` error comes from (``params``: its held-out fit): the
    photos whose trace's factors are right (:data:`TRACE_RIGHT`; both axes, an undetected one
    counting as 1), their e_f, and their answer's focal divided by the trace's factors (the
    shrunk-back copy's focal, the original's) against the original's, as a mean ``|log|``; next to
    the genuine photos' ``f-simple`` mean ``|log f_hat / f|``."""
    right, errors, copy_logs, genuine_logs = 0, [], [], []
    for r in recs:
        genuine, edited = r["genuine"], r["edited"]
        g, t = genuine["truth"], edited["truth"]
        scale = edited["trace"].scale if edited["trace"].detected else (1.0, 1.0)
        true_scale = (t.fx / g.fx, t.fy / g.fy)
        k = variant(edited, "f-full", params)[0]
        kg = variant(genuine, "f-simple", params)[0]
        genuine_logs.append(abs(math.log(kg.fx / g.fx)))
        if all(abs(a / b - 1.0) <= TRACE_RIGHT for a, b in zip(scale, true_scale, strict=True)):
            right += 1
            errors.append(e_f(k, t))
            copy_logs.append(abs(math.log(math.sqrt(k.fx * k.fy / (scale[0] * scale[1]) / (g.fx * g.fy)))))
    return {"right": right, "n": len(recs), "e_f_right": float(np.mean(errors)) if errors else math.nan,
            "copy_log": float(np.mean(copy_logs)) if copy_logs else math.nan,
            "genuine_log": float(np.mean(genuine_logs))}


def print_edit_breakdown(data: dict[str, list[dict]], loso: dict[str, dict]) -> None:
    """Per source, :func:`edit_breakdown` with its held-out fit: whether the trace or the copy's
    focal makes the edited photos' error."""
    print(f"\nedited f-full, photos whose trace's factors are within {TRACE_RIGHT:.0%} of the edit's:")
    print(f"  {'source':28} right/n  their e_f  copy |log f0|  genuine |log f|")
    for name, recs in data.items():
        b = edit_breakdown(recs, loso[name])
        print(f"  {name[:28]:28} {b['right']:3d}/{b['n']:<3d}  {b['e_f_right']:9.3f}  {b['copy_log']:13.3f}"
              f"  {b['genuine_log']:15.3f}")


def main_tables(cal: Calibrator, data: dict[str, list[dict]], args: argparse.Namespace) -> None:
    """Fit the fusion (all sources, and leave-one-source-out), print the tables, time, write JSON."""
    shipped = fit_params(data)
    loso = {name: fit_params({k: v for k, v in data.items() if k != name}) for name in data}
    print(f"weights: {args.weights or 'shipped'}  meta: {json.dumps(cal.meta)}")
    print(f"fusion parameters fitted on all sources: {shipped}")
    if args.in_sample:
        print("fused rows use the parameters fitted on ALL sources (in-sample, as the card; --in-sample)\n")
    else:
        print("fused rows use parameters fitted on the OTHER sources (leave-one-source-out)\n")
    print(
        f"{'source':44} {'n':>3} | genuine e_f: "
        + " ".join(f"{v:>6}" for v in GENUINE)
        + " | edited e_f/e_b: "
        + " ".join(f"{v:>13}" for v in EDITED)
        + " | f/f fused  vp-trusted"
    )
    table: dict[str, dict] = {}
    for name, recs in data.items():
        params = shipped if args.in_sample else loso[name]
        genuine = {v: per_source_error(recs, v, params) for v in GENUINE}
        edited = {v: per_source_error(recs, v, params, "edited") for v in EDITED}
        ratio = np.median([variant(r["genuine"], "fused", params)[0].fx / r["genuine"]["truth"].fx for r in recs])
        settings = FusionSettings.from_card(params)
        vps = [settings.vanishing_points(*r["genuine"]["vp"]) if r["genuine"]["vp"] else None for r in recs]
        answered = np.mean([vp is not None and vp.trust >= 0.5 for vp in vps])
        fails = sum(variant(r["genuine"], "simple", params)[1] for r in recs)
        table[name] = {"n": len(recs), "genuine": genuine, "edited": edited, "ratio": ratio, "field_failed": fails}
        print(
            f"{name[:44]:44} {len(recs):3d} | genuine e_f: "
            + " ".join(f"{genuine[v][0]:6.3f}" for v in GENUINE)
            + " | edited e_f/e_b: "
            + " ".join(f"{edited[v][0]:6.3f}/{edited[v][1]:6.3f}" for v in EDITED)
            + f" | {ratio:9.3f}  {answered:5.2f}"
        )
    print("\nmean over sources (each source once):")
    for kind, variants in (("genuine", GENUINE), ("edited", EDITED)):
        for v in variants:
            ef = np.mean([t[kind][v][0] for t in table.values()])
            eb = np.mean([t[kind][v][1] for t in table.values()])
            print(f"  {kind:8} {v:9} e_f {ef:.3f}  e_b {eb:.3f}")
    fails = sum(t["field_failed"] for t in table.values())
    total = sum(t["n"] for t in table.values())
    print(f"  the field's 1-DoF solve failed on {fails}/{total} genuine photos (scored as FoV-60 there)")
    worst = max(table.items(), key=lambda kv: kv[1]["genuine"]["fused"][0] - kv[1]["genuine"]["fov60"][0])
    print(
        f"  worst source for fused vs FoV-60: {worst[0]} ({worst[1]['genuine']['fused'][0]:.3f} vs "
        f"{worst[1]['genuine']['fov60'][0]:.3f})"
    )
    print_edit_breakdown(data, loso)
    if args.no_timing:
        if args.json:
            Path(args.json).write_text(json.dumps({"fusion": shipped, "table": table}, indent=1))
        return
    speed = timing(cal, 10)
    print(
        f"\nend to end per 640x480 photo (decode + network + solver), {args.threads} threads: "
        f"field {speed['field']:.0f} ms, fused {speed['fused']:.0f} ms"
    )
    print(f"peak memory of `wildcam calibrate` on the sample: {cli_peak_memory(args.weights):.0f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps({"fusion": shipped, "table": table}, indent=1))


if __name__ == "__main__":
    main()
