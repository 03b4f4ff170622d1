"""Choosing the camera model from the learned field's two fits (``camera="auto"``).

A genuine photo has square pixels and a centred principal point, so its 1-DoF fit is the more
accurate answer; an edited one departs from that. :func:`choose_camera_model` decides from how
far the 4-DoF fit departs; :func:`quarter_turned_choice` checks a portrait photo's stretch on the
photo turned by 90 degrees, where the network reads a stretch of its own.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .camera import Intrinsics
from .solvers import CalibrationError, SolverResult, solve_1dof, solve_4dof

__all__ = [
    "DEFAULT_MAX_ASPECT_DEVIATION",
    "DEFAULT_MAX_CENTRE_DEVIATION",
    "choose_camera_model",
    "departs_from_simple",
    "departures_from_simple",
    "judged_edited_by_aspect",
    "quarter_turn_check",
    "quarter_turned_choice",
    "simple_camera_of",
    "simple_from_full",
    "turned_simple_solve",
]


#: :func:`choose_camera_model`'s thresholds when the weights' card gives none
DEFAULT_MAX_ASPECT_DEVIATION = 0.12
DEFAULT_MAX_CENTRE_DEVIATION = 0.2


def choose_camera_model(
    full: SolverResult | None,
    simple: SolverResult | None,
    *,
    max_aspect_deviation: float = DEFAULT_MAX_ASPECT_DEVIATION,
    max_centre_deviation: float = DEFAULT_MAX_CENTRE_DEVIATION,
) -> str:
    """Decide between the simple and the full camera from the two fits of one field.

    A genuine photo has square pixels and a (nearly) centred principal point; an edited one
    (non-uniform resize, off-centre crop) does not. The full fit is trusted only when it departs
    from the simple camera by more than the learned field's typical error on genuine photos:
    ``|log(fx / fy)| > max_aspect_deviation`` or a principal point more than
    ``max_centre_deviation`` (in e_b units, ``2 |c - centre| / size``) off centre. Otherwise the
    1-DoF answer, which is more accurate whenever its assumption holds, is chosen.
    """
    if simple is None:
        return "full"
    if full is None:
        return "simple"
    thresholds = {"max_aspect_deviation": max_aspect_deviation, "max_centre_deviation": max_centre_deviation}
    return "full" if departs_from_simple(full, thresholds) else "simple"


def departures_from_simple(k: Intrinsics) -> tuple[float, float]:
    """``(|log(fx / fy)|, centre offset)`` of ``k``: how far it is from a simple camera; the
    offset is the principal point's in e_b units, ``max(2 |c - centre| / size)`` over the axes."""
    aspect = abs(math.log(k.fx / k.fy))
    centre = max(2 * abs(k.cx - (k.width - 1) / 2) / k.width, 2 * abs(k.cy - (k.height - 1) / 2) / k.height)
    return aspect, centre


def _beyond_limits(full: SolverResult, thresholds: dict[str, float]) -> tuple[bool, bool]:
    """``(aspect beyond, centre beyond)``: whether the 4-DoF solve's departures from a simple
    camera exceed ``thresholds`` (the keyword arguments of :func:`choose_camera_model`)."""
    aspect, centre = departures_from_simple(full.intrinsics)
    return (aspect > thresholds.get("max_aspect_deviation", DEFAULT_MAX_ASPECT_DEVIATION),
            centre > thresholds.get("max_centre_deviation", DEFAULT_MAX_CENTRE_DEVIATION))


def departs_from_simple(full: SolverResult, thresholds: dict[str, float]) -> bool:
    """Whether the 4-DoF solve departs from a simple camera by more than ``thresholds`` allow
    (the keyword arguments of :func:`choose_camera_model`: ``max_aspect_deviation``,
    ``max_centre_deviation``), as :func:`choose_camera_model` judges it."""
    aspect, centre = _beyond_limits(full, thresholds)
    return aspect or centre


def judged_edited_by_aspect(full: SolverResult, thresholds: dict[str, float]) -> bool:
    """Whether the 4-DoF solve departs from a simple camera by its aspect alone: ``|log(fx /
    fy)|`` over ``max_aspect_deviation``, the principal point within ``max_centre_deviation``
    (the keyword arguments of :func:`choose_camera_model`)."""
    aspect, centre = _beyond_limits(full, thresholds)
    return aspect and not centre


def quarter_turn_check(
    aspect_threshold: float,
    full: SolverResult,
    turned: tuple[Any, np.ndarray],
    turned_size: tuple[int, int],
    *,
    seed: int = 0,
    threshold: float = 0.02,
) -> tuple[dict[str, Any], SolverResult | None]:
    """Whether a photo's stretched field (``full``, ``|log(fx / fy)|`` over ``aspect_threshold``)
    is still stretched when the photo is turned by 90 degrees.

    The network reads portrait-shaped photos with a stretch of their own: on the benchmark
    folders' photos turned by 90 degrees its 4-DoF ``log(fx / fy)`` is a mean -0.30 (upright
    +0.07), on 3:4 portrait crops of them -0.24, and on views rendered from held-out panoramas
    -0.12 at 3:4 and -0.14 at 9:16 against -0.05 at 4:3 and +0.01 at 16:9; so a photo turned
    without an EXIF orientation was judged edited on 25 of 79 photos (3 upright). A stretch that
    the pixels have (a non-uniform resize) stays one when the photo is turned; one that the
    network reads into the photo's shape need not.

    ``turned``: ``(field, cell_to_pixel)`` of the photo turned by 90 degrees
    (:meth:`~wildcam.calibrator.Calibrator.turned_field`; the field may be a list of frames' fields, as in
    :func:`~wildcam.solvers.solve_4dof`), ``turned_size`` its ``(width, height)``.

    Returns ``(check, turned_full)``: ``check`` is ``{"aspect", "turned_aspect",
    "stretch_kept"}``, the two ``|log(fx / fy)|`` (the turned one None when its 4-DoF solve
    failed, which keeps the stretch) and whether the full camera stands; ``turned_full`` the
    turned photo's 4-DoF solve (None when it failed).
    """
    aspect = departures_from_simple(full.intrinsics)[0]
    try:
        turned_full = solve_4dof(turned[0], seed=seed, cell_to_pixel=turned[1], image_size=turned_size,
                                 threshold=threshold)
    except CalibrationError:
        return {"aspect": aspect, "turned_aspect": None, "stretch_kept": True}, None
    turned_aspect = departures_from_simple(turned_full.intrinsics)[0]
    check = {"aspect": aspect, "turned_aspect": turned_aspect, "stretch_kept": turned_aspect > aspect_threshold}
    return check, turned_full


def turned_simple_solve(turned: tuple[Any, np.ndarray], turned_full: SolverResult, size: tuple[int, int],
                        *, seed: int = 0, threshold: float = 0.02) -> SolverResult:
    """The simple camera of a photo of ``size = (width, height)`` from the field of the photo
    turned by 90 degrees (``turned``: its field and cell-to-pixel map; ``turned_full``: its
    4-DoF solve): its 1-DoF solve, or when no simple camera fits, the simple camera of
    ``turned_full`` (as :func:`simple_from_full`), with the same focal and centred in the photo
    (``extra["from_turned"]``)."""
    width, height = size
    try:
        solve = solve_1dof(turned[0], seed=seed, cell_to_pixel=turned[1], image_size=(height, width),
                           threshold=threshold)
    except CalibrationError as exc:
        solve = simple_from_full(turned_full, str(exc))
    f = solve.intrinsics.fx
    intrinsics = Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)
    return dataclasses.replace(solve, intrinsics=intrinsics, extra={**solve.extra, "from_turned": True})


def quarter_turned_choice(
    chosen: str,
    full: SolverResult | None,
    simple: SolverResult | None,
    turned_field: Callable[[], tuple[Any, np.ndarray]],
    size: tuple[int, int],
    auto_thresholds: dict[str, float],
    *,
    seed: int = 0,
    threshold: float = 0.02,
) -> tuple[str, SolverResult | None, dict[str, Any] | None]:
    """The ``camera="auto"`` choice ``chosen`` of a photo of ``size = (width, height)`` after
    :func:`quarter_turn_check`: for a portrait-shaped photo (taller than wide, where the network
    reads a stretch of its own), a full camera chosen for the field's aspect alone
    (:func:`judged_edited_by_aspect`) becomes the simple one unless the field of the photo turned
    (``turned_field()``, called only then) is stretched too; a photo whose own field fits no
    simple camera then gets the turned photo's (:func:`turned_simple_solve`).

    Landscape photos are left alone: there the network's stretch is the one it was trained to
    read (the benchmark's edited photos, all landscape, keep their choices), and turned to
    portrait a real stretch of the pixels can fade under the network's own (a landscape photo
    enlarged 1.6-1.8x in height read ``|log(fx / fy)|`` 0.40-0.48 as it is, 0.12-0.27 turned).

    Returns ``(chosen, simple solve, check)``; ``check`` is None when no check was made.
    """
    width, height = size
    if not (height > width and chosen == "full" and full is not None
            and judged_edited_by_aspect(full, auto_thresholds)):
        return chosen, simple, None
    turned = turned_field()
    aspect_threshold = auto_thresholds.get("max_aspect_deviation", DEFAULT_MAX_ASPECT_DEVIATION)
    check, turned_full = quarter_turn_check(aspect_threshold, full, turned, (height, width), seed=seed,
                                            threshold=threshold)
    if check["stretch_kept"]:
        return chosen, simple, check
    assert turned_full is not None
    if simple is None:  # no simple camera fits the photo's own field
        simple = turned_simple_solve(turned, turned_full, size, seed=seed, threshold=threshold)
    return "simple", simple, check


def simple_camera_of(k: Intrinsics) -> Intrinsics:
    """The simple camera of ``k``: ``f = sqrt(fx fy)``, centred principal point, same size."""
    f = math.sqrt(k.fx * k.fy)
    return Intrinsics(f, f, (k.width - 1) / 2.0, (k.height - 1) / 2.0, k.width, k.height)


def simple_from_full(full: SolverResult, reason: str) -> SolverResult:
    """The simple camera (:func:`simple_camera_of`) of a 4-DoF solve, for a field that no 1-DoF
    camera fits; its inlier ratios and residuals are the 4-DoF fit's, and ``extra`` records
    ``from_full`` and why the 1-DoF solve failed."""
    return dataclasses.replace(
        full, intrinsics=simple_camera_of(full.intrinsics), camera_model="simple",
        extra={**full.extra, "from_full": True, "simple_error": reason},
    )
