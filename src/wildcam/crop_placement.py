"""The principal point of a crop: where in the genuine frame an enlarged-and-cropped photo lies.

:func:`crop_principal_point` places it from the photo's vanishing points, the learned field's
4-DoF principal point and the photo's lateral chromatic aberration, inside the interval the crop
allows (:mod:`wildcam.cues.crop_position`); :func:`with_chromatic_centre` merges the chromatic
centre into a 4-DoF answer whose crop was not placed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .calibration import Calibration
from .camera import Intrinsics
from .cues.chromatic import ChromaticCentre
from .cues.crop_phase import CropOffsets
from .cues.crop_position import (
    CropLines,
    LocatedPrincipalPoint,
    locate_principal_point,
    place_principal_point,
    with_field_centre,
)

__all__ = [
    "FUSED_CENTRE_SIGMA",
    "chromatic_merged",
    "crop_principal_point",
    "placed_principal_point",
    "with_chromatic_centre",
]


#: the standard deviation, in half-sides, given to a fused 4-DoF answer's principal point (the
#: field's, drawn half-way to the centre) when the photo's chromatic centre is merged with it
#: (:func:`with_chromatic_centre`). That answer errs by about 0.33 half-sides on the paper's edits
#: without a trace and 0.10 on genuine photos (``bench_calibration.py``, ``f-full`` e_b); on the
#: measurement of docs/model_history.md (session 19) 0.2 / 0.3 / 0.4 / 0.6 gave edited e_b 0.248 / 0.245 /
#: 0.246 / 0.249 after a quality-90 JPEG re-save
FUSED_CENTRE_SIGMA = 0.3


def with_chromatic_centre(result: Calibration, chromatic: ChromaticCentre,
                          sigma: float = FUSED_CENTRE_SIGMA) -> Calibration:
    """``result`` (a fused 4-DoF calibration whose crop was not placed) with its principal point
    merged with the photo's :func:`~wildcam.cues.chromatic.chromatic_centre` by
    :func:`chromatic_merged`. ``evidence["principal_point"]`` says how."""
    k = result.intrinsics
    note = {"chromatic": chromatic.as_dict(), "used": True, "before": [k.cx, k.cy],
            "sigma_before": [sigma * k.width / 2.0, sigma * k.height / 2.0]}
    evidence = {**(result.evidence or {}), "principal_point": note}
    return dataclasses.replace(result, intrinsics=chromatic_merged(k, chromatic, sigma), evidence=evidence,
                               chromatic=chromatic)


def chromatic_merged(intrinsics: Intrinsics, chromatic: ChromaticCentre, sigma: float = FUSED_CENTRE_SIGMA
                     ) -> Intrinsics:
    """``intrinsics`` with its principal point and the chromatic centre (same pixels) merged, each
    axis the inverse-variance mean; the principal point has ``sigma`` half-sides.

    >>> from wildcam.cues.chromatic import ChromaticCentre
    >>> k = Intrinsics(500.0, 500.0, 100.0, 100.0, 200, 200)
    >>> c = ChromaticCentre(130.0, 70.0, 30.0, 30.0, -4e-4, -1e-4, (0.0, 0.0), (900, 900))
    >>> merged = chromatic_merged(k, c, sigma=0.3)   # both sigmas 30 px: half-way
    >>> round(merged.cx, 6), round(merged.cy, 6), merged.fx
    (115.0, 85.0, 500.0)
    """
    own = LocatedPrincipalPoint(intrinsics.cx, intrinsics.cy, sigma * intrinsics.width / 2.0,
                                sigma * intrinsics.height / 2.0)
    merged = with_field_centre(own, None, intrinsics.size, chromatic)
    assert merged is not None
    return dataclasses.replace(intrinsics, cx=merged.cx, cy=merged.cy)


def placed_principal_point(result: Calibration, lines: CropLines, to_photo: np.ndarray, *,
                           chromatic: ChromaticCentre | None = None,
                           offsets: tuple[CropOffsets | None, CropOffsets | None] = (None, None)) -> Calibration:
    """``result`` (a photo's calibration through its copy shrunk back on both axes, mapped back)
    with its principal point placed by :func:`crop_principal_point` from the photo's ``lines``
    (:func:`~wildcam.cues.crop_position.crop_lines`, kept as ``crop_lines``), the field's 4-DoF
    solve ``result.full`` (the copy's, with the network's shift undone:
    :func:`wildcam.staging.copy_4dof`; None when it failed) giving its second measurement.
    The calibration's focal is estimated, so the placement refits it within ``focal_sigma``.
    ``evidence["principal_point"]`` says how."""
    result = dataclasses.replace(result, crop_lines=lines, chromatic=chromatic)
    field_centre = result.field_principal_point
    intrinsics, note = crop_principal_point(result.intrinsics, lines, to_photo, field_centre=field_centre,
                                            focal_sigma=result.focal_sigma, chromatic=chromatic, offsets=offsets)
    evidence = {**(result.evidence or {}), "principal_point": note}
    return dataclasses.replace(result, intrinsics=intrinsics, evidence=evidence)


def crop_principal_point(
    intrinsics: Intrinsics, lines: CropLines, to_photo: np.ndarray, *,
    field_centre: tuple[float, float] | None = None, focal_sigma: float | None = None,
    chromatic: ChromaticCentre | None = None,
    offsets: tuple[CropOffsets | None, CropOffsets | None] = (None, None),
) -> tuple[Intrinsics, dict[str, Any]]:
    """``(K, note)``: ``intrinsics`` of a photo enlarged on both axes (``to_photo``: its
    shrunk-back copy's pixels to its own) with the principal point placed by the photo's
    vanishing points at the copy's focal, inside the interval the crop allows
    (:mod:`wildcam.cues.crop_position`; the genuine frame is taken to have the photo's size,
    centred, as for the FoV prior). With neither a Manhattan frame nor ``field_centre`` it is
    the interval's middle, the photo's centre. ``field_centre``: the learned field's principal
    point (its 4-DoF solve, the photo's pixels), a second measurement
    (:func:`~wildcam.cues.crop_position.with_field_centre`), and ``chromatic`` the photo's
    :func:`~wildcam.cues.chromatic.chromatic_centre` a third. ``lines``:
    :func:`~wildcam.cues.crop_position.crop_lines` of the photo. ``focal_sigma``: None (or not
    a finite positive number, as a calibration without one reports) when ``intrinsics``' focal
    is known (restore Case 1, the original's); else its log-space sigma,
    and the vanishing points fit the focal too, with that prior, instead of bending the
    principal point to a wrong focal (:func:`~wildcam.cues.vp_principal_point.principal_point_given_focal`).
    Measured with the calibration's own ``focal_sigma`` against a fixed focal, on the placed
    photos of the paper's edits (worse-axis error in half the side, mean over folders): 12 per
    folder seed 0 0.289 -> 0.274, seed 1 0.315 -> 0.309; 20 per folder seed 2 0.282 -> 0.270.

    Measured on the paper's edits (30 photos per benchmark folder, the 122 traced on both axes),
    worse-axis error in half the side, mean over folders: 0.361 centred, 0.319 placed by the
    vanishing points, 0.301 with the field's principal point as well (0.305 through
    :meth:`~wildcam.calibrator.Calibrator.calibrate`). It costs about 120 ms on the 2-core CPU (the photo's line
    segments 25 ms, their Manhattan frame 24 ms, the fit 69 ms).
    """
    k = intrinsics
    if focal_sigma is not None and not (math.isfinite(focal_sigma) and focal_sigma > 0):
        focal_sigma = None
    sx, sy = float(to_photo[0, 0]), float(to_photo[1, 1])
    focal = math.sqrt(k.fx / sx * k.fy / sy)  # the copy's: square pixels
    located = locate_principal_point(lines, focal, focal_sigma)
    measured = with_field_centre(located, field_centre, k.size, chromatic)
    centre = ((k.width - 1) / 2.0, (k.height - 1) / 2.0)
    (cx, cy), (interval_x, interval_y) = place_principal_point(measured, (sx, sy), k.size, k.size, centre, offsets)
    note: dict[str, Any] = {"vanishing_points": located is not None, "field": field_centre is not None,
                            "crop_phase": [o is not None for o in offsets],
                            "chromatic": None if chromatic is None else chromatic.as_dict(),
                            "interval_x": list(interval_x), "interval_y": list(interval_y)}
    if measured is None:
        note.update(used=False,
                    reason="no Manhattan frame, field or chromatic aberration: the crop is taken as centred")
    else:
        note.update(used=True, measured=[measured.cx, measured.cy], sigma=[measured.sigma_x, measured.sigma_y])
    return Intrinsics(k.fx, k.fy, cx, cy, k.width, k.height), note
