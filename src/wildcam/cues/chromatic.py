"""The principal point from lateral chromatic aberration.

A lens bends red, green and blue light by slightly different amounts, so a colour photo's red
and blue images are the green one scaled about the lens's optical centre, the principal point
(lateral chromatic aberration)::

    d_c(p) = alpha_c (p - c)      (pixels; c = (cx, cy), alpha_c ~ 1e-4 .. 1e-3)

where ``d_c(p)`` is how far channel ``c``'s image of a point at ``p`` lies from green's. The
fringe is a fraction of a pixel, yet measurable on sharp edges, and it is a property of the lens,
not of the scene. An enlargement by ``s`` scales it (``alpha`` stays, ``c`` moves with the
pixels) and a crop moves ``c`` with the crop, so in a cropped photo it says where the principal
point went: the question the paper's restoration (appendix A) leaves to the learned field.

The fit (:func:`chromatic_centre`):

1. Per channel (red, blue) and block of ``block`` x ``block`` pixels, a least-squares fit of the
   channel from green: ``I_c = a I_g + b + a grad(I_g) . d`` (Lucas-Kanade with a gain and an
   offset; :func:`block_shifts`). Blocks without contrast, with clipped pixels, or where green
   does not explain the channel (a coloured edge, not a fringe) are dropped. Each block keeps its
   shift ``d`` with the information matrix of the gradient (a straight edge fixes ``d`` only
   across itself). The shifts come out up to a third too long (central differences soften a
   sharp edge's gradient), alike in every block, so the centre, a ratio, is not biased.
2. Per channel, a robust (Cauchy-weighted) least-squares fit of ``d = alpha (p - o) + beta``
   to the blocks' shifts, weighted by those matrices, its covariance scaled by the fit's own
   residuals (:func:`fit_radial_shift`).
3. One centre for both channels, which may also be shifted by opposite constants (a demosaicing
   that ignores where a Bayer mosaic's red and blue sites lie):
   ``c = o - (beta_r + beta_b) / (alpha_r + alpha_b)``, with its covariance by the delta method
   plus :data:`OFFSET_SIGMA` over ``alpha_r + alpha_b`` for a constant shift the model misses.
   The red-only centre of the Strecha photos was off by 50-130 px in y, the joint one by 0-60.
   No answer when ``alpha_r + alpha_b`` is within :data:`MIN_ALPHA_Z` standard errors of zero
   (a corrected lens, a monochrome photo, a small one), nor when red and blue scale in opposite
   directions (more than :data:`MAX_CANCELLATION` of ``|alpha_r| + |alpha_b|`` cancels in the
   sum): then the centre rests on a small difference of two large scales, and every measured
   case of it was wrong (below).

Measured on the genuine photos of ``shared/data`` (12 per folder; the worse axis's error in
half-sides, against the calibrated principal point; docs/model_history.md, session 19):

- Strecha (1600 px, a DSLR): all 12 answer, red ``alpha`` about -4e-4, error 0.075 (median
  0.053), sigma about 65 px;
- eth3d_office (640 px, a downsized DSLR): 8 of 8, 0.24; exif_consumer: 4 of 12, 0.16;
- hololens, KITTI (grey), phone_fox, the 640-px OpenCV webcam: none;
- **the Kinect-type cameras of the TUM and SLAM-book folders misled** before the opposite-scale
  rule: 2-6 of 12 answered, off by 0.4-1.7 half-sides at about twice their sigma. All 10 of those
  answers had red and blue scaled in opposite directions (red about -6e-4, blue +1e-4 to +8e-4),
  with 35-71 % of ``|alpha_r| + |alpha_b|`` cancelling in their sum for 9 of them (one SLAM-book
  photo: 20 %). The 24 right answers above had one sign, but the *enlarged* copies of the Strecha
  photos, whose centres are still right (0.03-0.3 half-sides), cancel up to 30 % (their blue
  scale, near 0, turns slightly positive), so the rule's bound, a third, lies between the two
  groups (session 20).

It costs about 45 ms on a 640 x 480 photo and 150-280 ms at 1600 x 1067 on the 2-core CPU;
photos of more than :data:`MAX_BLOCKS` blocks are sampled by rows of blocks (10.7 MP: 0.3 s, no
extra memory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MAX_CANCELLATION",
    "MIN_ALPHA_Z",
    "SIGMA_INFLATION",
    "OFFSET_SIGMA",
    "ChromaticCentre",
    "RadialShift",
    "block_shifts",
    "cancellation",
    "chromatic_centre",
    "fit_radial_shift",
]

#: a channel's radial scale must be this many standard errors from zero for its centre to count
MIN_ALPHA_Z = 6.0
#: no answer when more than this share of ``|alpha_r| + |alpha_b|`` cancels in ``alpha_r + alpha_b``
#: (red and blue scaled in opposite directions; see the module docstring: the misleading answers
#: measured 0.35-0.71 but for one at 0.20, right answers up to 0.30 on enlarged copies)
MAX_CANCELLATION = 1.0 / 3.0
#: the centre's standard deviations are widened by this factor. On ``bench_restore.py`` (30 per
#: folder, seeds 0 / 1; mIoU of Case 1) 0.7 / 1 / 1.4 measured 0.739 / 0.736 / 0.733 and
#: 0.700 / 0.696 / 0.693 (without the cue 0.723 / 0.671): flat, so 1
SIGMA_INFLATION = 1.0
#: the standard deviation (pixels) of a constant shift between the channels that the model
#: misses; it moves the centre by itself over ``alpha_r + alpha_b``. The Strecha photos' fitted
#: offsets are 0.02-0.04 px. On the measurement above 0.015 / 0.03 / 0.06 gave 0.741 / 0.736 /
#: 0.730 and 0.700 / 0.696 / 0.689: flat too
OFFSET_SIGMA = 0.03
#: block size (pixels) of the per-block shift fit
BLOCK = 24
#: at most about this many blocks are fitted (a larger photo gives every k-th row of blocks)
MAX_BLOCKS = 6000
#: a block needs this standard deviation of green (0-255 scale) to carry an edge
_MIN_CONTRAST = 6.0
#: and green must explain this share of the channel's variance in the block
_MIN_EXPLAINED = 0.9
#: pixel values at or over this are clipped highlights, whose fringes are not the lens's
_CLIPPED = 250.0
#: a block's shift beyond this many pixels is not a fringe
_MAX_SHIFT = 3.0
#: coordinates of the radial fit are in units of this many pixels (conditioning)
_UNIT = 1000.0
_IRLS_STEPS = 12
#: fewer usable blocks than this give no centre
_MIN_BLOCKS = 30
#: the photo is taken as monochrome when its channels differ by less than this on average (a
#: grey photo decoded as RGB has identical channels; a colour photo of a grey scene still has
#: its chroma noise and its fringes)
_MONOCHROME = 0.01


@dataclass(frozen=True)
class ChromaticCentre:
    """The principal point measured from lateral chromatic aberration (photo pixels).

    Attributes:
        cx, cy: the centre.
        sigma_x, sigma_y: its standard deviations (pixels): the fit's, the offset term
            (:data:`OFFSET_SIGMA`) and :data:`SIGMA_INFLATION` included.
        alpha_red, alpha_blue: the channels' radial scales relative to green (dimensionless).
        offset: ``(x, y)`` pixels, red's constant shift relative to green (blue's is its
            opposite; see :func:`chromatic_centre`).
        blocks: ``(red, blue)``, how many blocks each channel's fit used.
    """

    cx: float
    cy: float
    sigma_x: float
    sigma_y: float
    alpha_red: float
    alpha_blue: float
    offset: tuple[float, float]
    blocks: tuple[int, int]

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"centre": [self.cx, self.cy], "sigma": [self.sigma_x, self.sigma_y],
                "alpha": {"red": self.alpha_red, "blue": self.alpha_blue}, "offset": list(self.offset),
                "blocks": list(self.blocks)}


@dataclass(frozen=True)
class RadialShift:
    """One channel's shift relative to green, ``d(p) = alpha (p - origin) + beta`` (pixels).

    Attributes:
        parameters: ``(alpha, beta_x, beta_y)``.
        covariance: their ``(3, 3)`` covariance.
        blocks: how many blocks the fit used.
    """

    parameters: np.ndarray
    covariance: np.ndarray
    blocks: int


def _block_sums(a: np.ndarray, ny: int, nx: int, block: int) -> np.ndarray:
    """``(ny * nx,)`` sums of ``a`` over the blocks (the one-pixel border left out)."""
    a = a[1:1 + ny * block, 1:1 + nx * block]
    return a.reshape(ny, block, nx, block).sum(axis=(1, 3), dtype=np.float64).ravel()


def _strip_sums(channel: np.ndarray, green: np.ndarray, ny: int, nx: int, block: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For ``ny`` rows of ``nx`` blocks of a strip (``ny * block + 2`` rows: a one-pixel margin
    above and below for the gradient), the per-block normal equations of the fit
    ``c = a g + b + a (gx dx + gy dy)`` (regressors ``[g, 1, gx, gy]``): ``(normal (N, 4, 4),
    rhs (N, 4), sum of c^2 (N,), clipped (N,) bool)``."""
    green = green.astype(np.float32)
    channel = channel.astype(np.float32)
    gx = np.zeros_like(green)
    gy = np.zeros_like(green)
    gx[:, 1:-1] = (green[:, 2:] - green[:, :-2]) / 2.0
    gy[1:-1, :] = (green[2:, :] - green[:-2, :]) / 2.0
    regressors = (green, None, gx, gy)
    normal = np.empty((ny * nx, 4, 4))
    rhs = np.empty((ny * nx, 4))
    for i, ri in enumerate(regressors):
        rhs[:, i] = _block_sums(channel if ri is None else ri * channel, ny, nx, block)
        for j in range(i, 4):
            rj = regressors[j]
            if ri is None and rj is None:
                value = np.full(ny * nx, float(block * block))
            elif ri is None or rj is None:
                value = _block_sums(rj if ri is None else ri, ny, nx, block)
            else:
                value = _block_sums(ri * rj, ny, nx, block)
            normal[:, i, j] = normal[:, j, i] = value
    total = _block_sums(channel * channel, ny, nx, block)
    clipped = _block_sums((np.maximum(green, channel) >= _CLIPPED).astype(np.float32), ny, nx, block) > 0
    return normal, rhs, total, clipped


def block_shifts(channel: np.ndarray, green: np.ndarray, block: int = BLOCK, max_blocks: int = MAX_BLOCKS
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-block shift of ``channel`` relative to ``green`` (both ``(H, W)``, 0-255, any real
    dtype).

    Returns ``(centres, shifts, information)``: ``(N, 2)`` block centres ``(x, y)`` in pixels,
    ``(N, 2)`` shifts ``d`` (pixels; the channel at ``p`` shows what green shows at ``p + d``)
    and ``(N, 2, 2)`` their information matrices (inverse covariances, pixels^-2), for the
    blocks that pass the contrast, clipping and colour tests. Blocks touching the image border
    are left out (the gradient there is one-sided). A photo of more than ``max_blocks`` blocks
    gives every k-th row of blocks only (time and memory stay bounded; the fit needs far fewer)."""
    h, w = green.shape
    ny, nx = (h - 2) // block, (w - 2) // block
    if ny < 1 or nx < 1:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))
    step = max(1, math.ceil(ny * nx / max_blocks))
    rows = np.arange(0, ny, step)
    run = 16 if step == 1 else 1  # consecutive rows of blocks make one strip
    chunks = [rows[i:i + run] for i in range(0, len(rows), run)]
    parts = []
    for chunk in chunks:
        top, count = int(chunk[0]) * block, len(chunk)
        rows_slice = slice(top, top + count * block + 2)
        parts.append(_strip_sums(channel[rows_slice], green[rows_slice], count, nx, block))
    normal, rhs, total, clipped = (np.concatenate(p) for p in zip(*parts, strict=True))
    block_row = np.repeat(rows, nx)
    block_col = np.tile(np.arange(nx), len(rows))
    n = block * block
    mean_g, mean_c = normal[:, 0, 1] / n, rhs[:, 1] / n
    contrast = np.sqrt(np.maximum(normal[:, 0, 0] / n - mean_g**2, 0.0))
    variance = np.maximum(total - n * mean_c**2, 0.0)
    ok = (contrast >= _MIN_CONTRAST) & ~clipped
    ok[ok] = np.linalg.cond(normal[ok]) < 1e12
    index = np.flatnonzero(ok)
    if index.size == 0:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))
    normal, rhs, total, variance = normal[ok], rhs[ok], total[ok], variance[ok]
    solution = np.linalg.solve(normal, rhs[..., None])[..., 0]
    residual = np.maximum(total - np.einsum("ni,ni->n", solution, rhs), 0.0)
    explained = 1.0 - residual / np.maximum(variance, 1e-9)
    gain = solution[:, 0]
    keep = (explained >= _MIN_EXPLAINED) & (gain > 0.3) & (gain < 3.0)
    shifts = solution[:, 2:] / gain[:, None]
    keep &= (np.abs(shifts) <= _MAX_SHIFT).all(axis=1)
    # information of the shift: the Schur complement of the gain/offset block, times a^2 / noise
    nuisance, cross, own = normal[:, :2, :2], normal[:, :2, 2:], normal[:, 2:, 2:]
    schur = own - np.einsum("nji,njk->nik", cross, np.linalg.solve(nuisance, cross))
    noise = np.maximum(residual / max(n - 4, 1), 1e-2)
    information = schur * (gain**2 / noise)[:, None, None]
    keep &= np.isfinite(information).all(axis=(1, 2)) & np.isfinite(shifts).all(axis=1)
    index = index[keep]
    row, col = block_row[index], block_col[index]
    centres = np.stack([1 + col * block + (block - 1) / 2.0, 1 + row * block + (block - 1) / 2.0], axis=1)
    return centres, shifts[keep], information[keep]


def fit_radial_shift(centres: np.ndarray, shifts: np.ndarray, information: np.ndarray, origin: tuple[float, float]
                     ) -> RadialShift | None:
    """Robust fit of ``shift = alpha (p - origin) + beta`` to the blocks of :func:`block_shifts`.

    ``origin``: where the coordinates are centred (pixels; the image centre). None with fewer than
    the minimum of blocks or a singular fit."""
    if len(centres) < _MIN_BLOCKS:
        return None
    p = (centres - np.asarray(origin, dtype=np.float64)) / _UNIT
    # parameters theta = (alpha * _UNIT, beta_x, beta_y)
    jac = np.zeros((len(p), 2, 3))
    jac[:, 0, 0], jac[:, 1, 0] = p[:, 0], p[:, 1]
    jac[:, 0, 1] = 1.0
    jac[:, 1, 2] = 1.0
    weights = np.ones(len(p))
    theta = np.zeros(3)
    hessian = np.eye(3)
    mahalanobis = np.zeros(len(p))
    for _ in range(_IRLS_STEPS):
        weighted = information * weights[:, None, None]
        jt_info = np.einsum("nki,nkl->nil", jac, weighted)
        hessian = np.einsum("nil,nlj->ij", jt_info, jac)
        gradient = np.einsum("nil,nl->i", jt_info, shifts)
        if np.linalg.cond(hessian) > 1e14:
            return None
        theta = np.linalg.solve(hessian, gradient)
        residual = np.einsum("nki,i->nk", jac, theta) - shifts
        mahalanobis = np.einsum("nk,nkl,nl->n", residual, information, residual)
        scale = 2.0 * float(np.median(mahalanobis)) + 1e-12
        weights = 1.0 / (1.0 + mahalanobis / scale)
    # the parameters' covariance, scaled by the weighted residuals (the information matrices
    # count only the pixel noise, not the model's misfit)
    dof = max(2 * len(p) - 3, 1)
    misfit = float(np.sum(weights * mahalanobis) / dof)
    covariance = np.linalg.inv(hessian) * max(misfit, 1.0)
    units = np.diag([1.0 / _UNIT, 1.0, 1.0])  # to (alpha, beta_x, beta_y)
    return RadialShift(units @ theta, units @ covariance @ units, len(p))


def cancellation(alpha_red: float, alpha_blue: float) -> float:
    """The share of ``|alpha_red| + |alpha_blue|`` that cancels in ``alpha_red + alpha_blue``, in
    ``[0, 1]``: 0 when both scale one way, 1 when they are opposite and equal (0 for two zeros).

    >>> cancellation(-4e-4, -1e-4), round(cancellation(-6e-4, 2e-4), 3)
    (0.0, 0.5)
    """
    total = abs(alpha_red) + abs(alpha_blue)
    return 0.0 if total == 0 else 1.0 - abs(alpha_red + alpha_blue) / total


def chromatic_centre(pixels: np.ndarray, block: int = BLOCK) -> ChromaticCentre | None:
    """The principal point of ``pixels`` (``(H, W, 3)`` uint8 RGB) from its lateral chromatic
    aberration, or None when the photo shows no significant one (see the module docstring).

    Both channels are scaled about one centre, and each may also be shifted by a constant (a
    demosaicing that ignores where a Bayer mosaic's red and blue sites lie, which are diagonally
    opposite about its green ones): ``d_red = alpha_r (p - c) + delta``,
    ``d_blue = alpha_b (p - c) - delta``. The two channels' fits
    (``d = alpha (p - o) + beta`` each) then give ``c = o - (beta_r + beta_b) / (alpha_r + alpha_b)``.
    A constant shift the model misses moves that by itself over ``alpha_r + alpha_b``, so that
    term (:data:`OFFSET_SIGMA`) is part of the sigma, and red and blue scaled in opposite
    directions (:func:`cancellation` over :data:`MAX_CANCELLATION`) give no answer.

    >>> chromatic_centre(np.zeros((64, 64, 3), np.uint8)) is None
    True
    """
    if pixels.ndim != 3 or pixels.shape[2] < 3 or min(pixels.shape[:2]) < 3 * block:
        return None
    green = pixels[..., 1]
    h, w = green.shape
    sample = pixels[::4, ::4, :3].astype(np.float32)
    origin = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    fits = []
    for index in (0, 2):
        channel = pixels[..., index]
        if float(np.abs(sample[..., index] - sample[..., 1]).mean()) < _MONOCHROME:
            return None
        fit = fit_radial_shift(*block_shifts(channel, green, block), (float(origin[0]), float(origin[1])))
        if fit is None:
            return None
        fits.append(fit)
    red, blue = fits
    alpha = red.parameters[0] + blue.parameters[0]
    beta = red.parameters[1:] + blue.parameters[1:]
    alpha_sigma = math.sqrt(red.covariance[0, 0] + blue.covariance[0, 0])
    if not (alpha_sigma > 0 and abs(alpha) >= MIN_ALPHA_Z * alpha_sigma):
        return None
    if cancellation(red.parameters[0], blue.parameters[0]) > MAX_CANCELLATION:
        return None
    centre = origin - beta / alpha
    # delta method on (theta_red, theta_blue): c = o - beta / alpha
    jac = np.array([[beta[0] / alpha**2, -1.0 / alpha, 0.0], [beta[1] / alpha**2, 0.0, -1.0 / alpha]])
    covariance = jac @ (red.covariance + blue.covariance) @ jac.T + np.eye(2) * (OFFSET_SIGMA / alpha) ** 2
    sx, sy = (SIGMA_INFLATION * math.sqrt(max(v, 0.0)) for v in np.diag(covariance))
    offset = red.parameters[1:] + red.parameters[0] * (centre - origin)
    return ChromaticCentre(float(centre[0]), float(centre[1]), sx, sy, float(red.parameters[0]),
                           float(blue.parameters[0]), (float(offset[0]), float(offset[1])), (red.blocks, blue.blocks))
