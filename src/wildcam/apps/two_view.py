"""Two-view relative pose with per-image intrinsics (the paper's uncalibrated two-view application).

Two photos from unknown (possibly different) cameras: calibrate each one on its own with
:class:`~wildcam.calibrator.Calibrator`, match SIFT features, and estimate the essential matrix
on coordinates normalised by each image's own K. Without K only the fundamental matrix is
available, which does not determine the pose; with wildcam's K the pose follows.

>>> pts1, pts2 = match_features("a.jpg", "b.jpg")              # doctest: +SKIP
>>> pose = relative_pose(pts1, pts2, K1, K2)                    # doctest: +SKIP
>>> pose.R, pose.t                                              # doctest: +SKIP

Conventions:

* pixels follow :mod:`wildcam.camera` (OpenCV: pixel ``(0, 0)`` is the centre of the top-left
  pixel);
* the pose maps camera-1 coordinates to camera-2 coordinates, ``x2 = R @ x1 + t``, with ``t`` a
  unit vector (the scale is unobservable); the sign of ``t`` is fixed by the cheirality check
  (points in front of both cameras);
* errors follow the SuperGlue / LoFTR evaluations: rotation error is the angle of
  ``R_est^T R_gt``; translation error is the angle between the directions with the
  ``t`` / ``-t`` ambiguity folded (``min(e, 180 - e)``); the AUC is taken over
  ``max(err_R, err_t)`` per pair.

Randomness: nothing touches OpenCV's global RNG. The default USAC estimator takes ``seed`` as
its own random state; OpenCV's classic RANSAC draws its samples from a fixed internal seed, so
there ``seed`` permutes the correspondences before the call. Either way a given input and seed
give the same pose.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..camera import Intrinsics, resize_transform
from ..io import LoadedImage, load_image, rgb_pixels

__all__ = [
    "Features",
    "PoseError",
    "PoseResult",
    "detect_features",
    "match_descriptors",
    "match_features",
    "relative_pose",
    "shared_intrinsics",
    "rotation_angle_deg",
    "pose_error",
    "pose_auc",
    "MATCHERS",
    "POSE_METHODS",
]

MATCHERS = ("sift",)
"""Feature matchers :func:`match_features` offers."""

POSE_METHODS = ("usac", "ransac")
"""Robust estimators :func:`relative_pose` offers."""

MIN_MATCHES = 8
"""Fewest correspondences :func:`relative_pose` accepts (the five-point solver needs 5; RANSAC
needs a margin to tell inliers from outliers)."""
STILL_MATCH_PX = 0.5
"""A match that moves less than this (pixels) between the photos is still; when most are, the
photos show no camera motion (the same photo twice, a static camera) and no pose is estimated."""


class PoseError(ValueError):
    """The relative pose could not be estimated (too few matches, no consistent geometry)."""


# ---------------------------------------------------------------------------------- features
@dataclass(frozen=True)
class Features:
    """SIFT features of one image.

    Attributes:
        keypoints: ``(N, 2)`` float64 positions ``(x, y)`` in pixels of the image as given
            (OpenCV convention), whatever the detection resolution.
        descriptors: ``(N, 128)`` float32 SIFT descriptors.
        image_size: ``(width, height)`` of the image as given.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    image_size: tuple[int, int]

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])


def _as_grey(image: Any) -> np.ndarray:
    """``(H, W)`` uint8 grey image of a path, a LoadedImage, or an image :func:`~wildcam.io.rgb_pixels`
    takes."""
    if isinstance(image, (str, Path)):
        image = load_image(image)
    if isinstance(image, LoadedImage):
        image = image.pixels
    grey = isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 2
    array = image if grey else rgb_pixels(image)
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(f"image is empty: shape {array.shape}")
    return array if grey else cv2.cvtColor(np.ascontiguousarray(array), cv2.COLOR_RGB2GRAY)


def detect_features(image: Any, *, max_features: int = 4000, max_side: int | None = 1024) -> Features:
    """Detect SIFT keypoints and descriptors.

    Args:
        image: a path, a :class:`~wildcam.io.LoadedImage`, or an ``(H, W, 3)`` RGB /
            ``(H, W)`` grey uint8 array.
        max_features: keep at most this many keypoints (the strongest).
        max_side: detect on a copy downscaled (area interpolation) so its long side is at most
            this many pixels; keypoints are mapped back to the original pixels exactly
            (``c -> (c + 0.5) / s - 0.5`` per axis). None detects at full resolution.
    """
    if max_features < 1:
        raise ValueError(f"max_features must be positive, got {max_features}")
    if max_side is not None and max_side < 16:
        raise ValueError(f"max_side must be at least 16 pixels, got {max_side}")
    grey = _as_grey(image)
    height, width = grey.shape
    back = np.eye(3)
    if max_side is not None and max(width, height) > max_side:
        scale = max_side / max(width, height)
        new_w, new_h = max(1, round(width * scale)), max(1, round(height * scale))
        grey = cv2.resize(grey, (new_w, new_h), interpolation=cv2.INTER_AREA)
        back = np.linalg.inv(resize_transform(new_w / width, new_h / height))
    # precise upscale: SIFT's internal 2x base image then keeps the pixel-centre convention
    # (without it OpenCV reports every keypoint 0.25 px right of and below where it is)
    sift = cv2.SIFT_create(nfeatures=int(max_features), enable_precise_upscale=True)
    keypoints, descriptors = sift.detectAndCompute(grey, None)
    if descriptors is None or not keypoints:
        return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32), (width, height))
    pts = np.array([kp.pt for kp in keypoints], dtype=np.float64)
    pts = pts @ back[:2, :2].T + back[:2, 2]
    return Features(pts, np.ascontiguousarray(descriptors, dtype=np.float32), (width, height))


def match_descriptors(
    features1: Features, features2: Features, *, ratio: float = 0.8, mutual: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Match two feature sets by exhaustive L2 nearest neighbours.

    A match ``i -> j`` is kept when it passes Lowe's ratio test (best distance below ``ratio``
    times the second best) and, with ``mutual``, ``i`` is also ``j``'s nearest neighbour.

    Returns:
        ``(idx1, idx2)``: ``(M,)`` int64 indices into ``features1`` and ``features2``.
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio must be in (0, 1], got {ratio}")
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if len(features1) == 0 or len(features2) < 2:
        return empty
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    forward = matcher.knnMatch(features1.descriptors, features2.descriptors, k=2)
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in forward if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if not pairs:
        return empty
    idx1, idx2 = (np.array(column, dtype=np.int64) for column in zip(*pairs, strict=True))
    if mutual:
        backward = matcher.match(features2.descriptors, features1.descriptors)
        nearest1 = np.full(len(features2), -1, dtype=np.int64)
        for m in backward:
            nearest1[m.queryIdx] = m.trainIdx
        keep = nearest1[idx2] == idx1
        idx1, idx2 = idx1[keep], idx2[keep]
    return idx1, idx2


def match_features(
    img1: Any,
    img2: Any,
    *,
    max_features: int = 4000,
    ratio: float = 0.8,
    max_side: int | None = 1024,
    mutual: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """SIFT correspondences between two images (see :func:`detect_features`,
    :func:`match_descriptors`).

    Returns:
        ``(pts1, pts2)``: ``(N, 2)`` float64 matched positions in pixels of each original image.
    """
    f1 = detect_features(img1, max_features=max_features, max_side=max_side)
    f2 = detect_features(img2, max_features=max_features, max_side=max_side)
    idx1, idx2 = match_descriptors(f1, f2, ratio=ratio, mutual=mutual)
    return f1.keypoints[idx1], f2.keypoints[idx2]


# ---------------------------------------------------------------------------------- pose
@dataclass(frozen=True)
class PoseResult:
    """Relative pose of camera 2 with respect to camera 1: ``x2 = R @ x1 + t``.

    Attributes:
        R: ``(3, 3)`` rotation from camera-1 to camera-2 coordinates.
        t: ``(3,)`` unit translation direction (camera-2 coordinates).
        inliers: ``(N,)`` bool over the input correspondences: RANSAC inliers of the essential
            matrix that also triangulate in front of both cameras.
        n_inliers: ``inliers.sum()``.
        K1, K2: the intrinsics used for each image.
    """

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    n_inliers: int
    K1: Intrinsics
    K2: Intrinsics

    @property
    def n_matches(self) -> int:
        """Number of input correspondences."""
        return int(self.inliers.shape[0])

    @property
    def rotation_deg(self) -> float:
        """Angle of ``R`` in degrees."""
        return rotation_angle_deg(self.R)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: ``R`` (row-major 3x3), ``t``, counts, both K."""
        return {
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "rotation_deg": self.rotation_deg,
            "convention": "x_cam2 = R @ x_cam1 + t, |t| = 1",
            "inliers": self.n_inliers,
            "matches": self.n_matches,
            "K1": self.K1.to_dict(),
            "K2": self.K2.to_dict(),
        }


def _normalise(pts: np.ndarray, K: Intrinsics) -> np.ndarray:
    """``(N, 2)`` pixels -> ``(N, 2)`` normalised image coordinates ``K^-1 [x, y, 1]``."""
    Ki = K.K_inv
    return pts @ Ki[:2, :2].T + Ki[:2, 2]


def _as_points(pts: Any, name: str) -> np.ndarray:
    array = np.asarray(pts, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains non-finite coordinates")
    return array


def relative_pose(
    pts1: Any,
    pts2: Any,
    K1: Intrinsics,
    K2: Intrinsics,
    *,
    threshold_px: float = 1.0,
    prob: float = 0.9999,
    method: str = "usac",
    max_iters: int = 10000,
    seed: int = 0,
) -> PoseResult:
    """Relative pose from pixel correspondences and each image's own intrinsics.

    The points are normalised with their image's K (``x_n = K^-1 x``), the essential matrix is
    estimated robustly on them with threshold ``threshold_px / f_mean`` (``f_mean``: the mean of
    the four focal lengths), and :func:`cv2.recoverPose` picks the decomposition with the most
    points in front of both cameras.

    Args:
        pts1, pts2: ``(N, 2)`` matched pixel positions in image 1 and image 2.
        K1, K2: intrinsics of image 1 and image 2 (they may differ).
        threshold_px: inlier threshold in pixels (Sampson / epipolar distance).
        prob: confidence of the robust estimator.
        method: ``"usac"`` (default: OpenCV USAC with MSAC scoring, local optimisation and a
            final least-squares polish on the inliers) or ``"ransac"`` (OpenCV's classic
            5-point RANSAC, the best minimal model unrefined, as in the SuperGlue / LoFTR
            evaluation scripts; less accurate).
        max_iters: robust estimator iteration cap.
        seed: ``"usac"``: the estimator's own random state; ``"ransac"``: permutes the
            correspondences first, OpenCV seeding that RANSAC internally with a fixed value
            (see the module docstring).

    Raises:
        PoseError: fewer than :data:`MIN_MATCHES` correspondences, most of them still (moved
            under :data:`STILL_MATCH_PX`), or no essential matrix with points in front of both
            cameras.
    """
    pts1, pts2 = _as_points(pts1, "pts1"), _as_points(pts2, "pts2")
    if pts1.shape != pts2.shape:
        raise ValueError(f"pts1 and pts2 differ in shape: {pts1.shape} vs {pts2.shape}")
    if threshold_px <= 0:
        raise ValueError(f"threshold_px must be positive, got {threshold_px}")
    if method not in POSE_METHODS:
        raise ValueError(f"method must be one of {POSE_METHODS}, got {method!r}")
    n = pts1.shape[0]
    if n < MIN_MATCHES:
        raise PoseError(f"too few matches to estimate a pose: {n} (need at least {MIN_MATCHES})")
    moved = np.linalg.norm(pts2 - pts1, axis=1) > STILL_MATCH_PX
    if moved.mean() < 0.5:
        raise PoseError(f"{n - int(moved.sum())} of the {n} matches do not move (the same photo twice?): "
                        "no camera motion to estimate")

    f_mean = (K1.fx + K1.fy + K2.fx + K2.fy) / 4.0
    threshold = threshold_px / f_mean
    eye = np.eye(3)
    if method == "usac":
        order = np.arange(n)
        x1, x2 = _normalise(pts1, K1), _normalise(pts2, K2)
        params = cv2.UsacParams()
        params.sampler = cv2.SAMPLING_UNIFORM
        params.score = cv2.SCORE_METHOD_MSAC
        params.loMethod = cv2.LOCAL_OPTIM_INNER_AND_ITER_LO
        params.final_polisher = cv2.LSQ_POLISHER
        params.confidence = prob
        params.threshold = threshold
        params.maxIterations = int(max_iters)
        params.randomGeneratorState = int(seed) & 0xFFFFFFFF
        E, mask = cv2.findEssentialMat(x1, x2, eye, eye, np.zeros(5), np.zeros(5), params)
    else:
        order = np.random.default_rng(seed).permutation(n)
        x1 = np.ascontiguousarray(_normalise(pts1, K1)[order])
        x2 = np.ascontiguousarray(_normalise(pts2, K2)[order])
        E, mask = cv2.findEssentialMat(
            x1, x2, eye, method=cv2.RANSAC, prob=prob, threshold=threshold, maxIters=int(max_iters)
        )
    if E is None or mask is None or E.shape[0] < 3 or E.shape[0] % 3:
        raise PoseError(f"no essential matrix fits the {n} matches")

    best: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
    for candidate in np.split(E, E.shape[0] // 3):  # the 5-point solver can return several
        count, R, t, cheiral, _ = cv2.recoverPose(candidate, x1, x2, eye, distanceThresh=1e9, mask=mask.copy())
        if best is None or count > best[0]:
            best = (int(count), R, t, cheiral)
    assert best is not None
    count, R, t, cheiral = best
    if count == 0:
        raise PoseError(f"no pose puts the {n} matches in front of both cameras")

    inliers = np.zeros(n, dtype=bool)
    inliers[order] = cheiral.ravel() > 0
    t = t.ravel().astype(np.float64)
    return PoseResult(
        R=np.asarray(R, dtype=np.float64),
        t=t / np.linalg.norm(t),
        inliers=inliers,
        n_inliers=int(inliers.sum()),
        K1=K1,
        K2=K2,
    )


def shared_intrinsics(K1: Intrinsics, K2: Intrinsics) -> Intrinsics:
    """One K for two images known to come from the same camera at the same size.

    Focal lengths are averaged geometrically, principal points arithmetically. Independent
    per-image estimates that differ by a few percent look, to the essential matrix, like a zoom,
    i.e. motion along the optical axis: the translation direction suffers far more from a focal
    *mismatch* between the views than from a common focal error. When both photos are known to
    share a camera, give both this K.

    Raises:
        ValueError: the image sizes differ.
    """
    if K1.size != K2.size:
        raise ValueError(f"a shared camera needs images of one size, got {K1.size} and {K2.size}")
    return Intrinsics(
        math.sqrt(K1.fx * K2.fx), math.sqrt(K1.fy * K2.fy), 0.5 * (K1.cx + K2.cx), 0.5 * (K1.cy + K2.cy), *K1.size
    )


# ---------------------------------------------------------------------------------- evaluation
def rotation_angle_deg(R: Any) -> float:
    """Rotation angle of a ``(3, 3)`` rotation matrix in degrees, in ``[0, 180]``."""
    R = np.asarray(R, dtype=np.float64)
    cos = (np.trace(R) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def pose_error(R_est: Any, t_est: Any, R_gt: Any, t_gt: Any) -> tuple[float, float]:
    """Angular errors of an estimated relative pose, in degrees.

    Args:
        R_est, R_gt: ``(3, 3)`` rotations.
        t_est, t_gt: ``(3,)`` translations (any length; only directions matter).

    Returns:
        ``(err_R, err_t)``: the angle of ``R_est^T @ R_gt`` in ``[0, 180]``, and the angle
        between ``t_est`` and ``t_gt`` folded to ``[0, 90]`` (``min(e, 180 - e)``, the
        SuperGlue / LoFTR convention that forgives the sign of ``t``).

    Raises:
        ValueError: a translation of zero length (its direction is undefined).
    """
    err_R = rotation_angle_deg(np.asarray(R_est, dtype=np.float64).T @ np.asarray(R_gt, dtype=np.float64))
    t_est, t_gt = np.asarray(t_est, dtype=np.float64).ravel(), np.asarray(t_gt, dtype=np.float64).ravel()
    norms = np.linalg.norm(t_est) * np.linalg.norm(t_gt)
    if not norms > 0:
        raise ValueError("translation has zero length: its direction is undefined")
    cos = float(np.dot(t_est, t_gt) / norms)
    err_t = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
    return err_R, min(err_t, 180.0 - err_t)


def pose_auc(errors: Iterable[float], thresholds: Sequence[float] = (5.0, 10.0, 20.0)) -> dict[float, float]:
    """Area under the cumulative error curve up to each threshold, normalised to ``[0, 1]``.

    The SuperGlue definition: sort the per-pair errors (usually ``max(err_R, err_t)`` in
    degrees), take the recall curve ``recall(e) = #{errors <= e} / N`` from ``(0, 0)``, and
    integrate it (trapezoids) over ``[0, threshold]``, divided by the threshold. Failed pairs
    count as infinite errors (give ``inf`` or ``nan``): they stay in ``N``.

    Returns:
        ``{threshold: auc}``; multiply by 100 for the percentages papers print.
    """
    values = np.asarray(list(errors), dtype=np.float64)
    if values.size == 0:
        raise ValueError("pose_auc needs at least one error")
    values = np.sort(np.where(np.isnan(values), np.inf, values))
    if (values < 0).any():
        raise ValueError("errors must be non-negative")
    recall = np.arange(1, values.size + 1) / values.size
    values = np.concatenate([[0.0], values])
    recall = np.concatenate([[0.0], recall])
    out: dict[float, float] = {}
    for threshold in thresholds:
        if not threshold > 0:
            raise ValueError(f"thresholds must be positive, got {threshold}")
        last = int(np.searchsorted(values, threshold))
        e = np.concatenate([values[:last], [threshold]])
        r = np.concatenate([recall[:last], [recall[last - 1]]])
        area = float(np.sum(np.diff(e) * (r[1:] + r[:-1]) / 2.0))
        out[threshold] = area / threshold
    return out
