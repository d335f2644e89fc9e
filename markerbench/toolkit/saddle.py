"""Saddle-point refinement of X-corner positions from any seed, vectorised over the seeds.

An X-corner (a Secchi-disk centre, a chessboard corner) is a saddle of the smoothed
image: two opposite sectors dark, two bright. Around it the image is, to second order,
``f(u, v) = a u^2 + b u v + c v^2 + d u + e v + g`` with an indefinite Hessian
``H = [[2a, b], [b, 2c]]`` (``det H = 4ac - b^2 < 0``). The refiner

1. smooths the image with a separable Gaussian (``sigma``),
2. samples a (2k+1) x (2k+1) window (``k = half_window``) centred on the current point
   by bilinear interpolation, so the window sits at the sub-pixel point itself,
3. fits the quadratic to it by least squares weighted by a Gaussian window
   (``window_sigma``),
4. accepts the fit only if its Hessian is indefinite (a saddle), and moves to its
   stationary point ``-H^-1 (d, e)``,
5. repeats from 2 until the step is shorter than ``tol``.

Why the fixed point is the centre: an X-corner's intensity is point-symmetric about its
centre (also when the marker is sheared or seen in perspective, locally), so in a
symmetric window centred there the odd terms ``d, e`` of the fit vanish and the step is
zero. Because every sample of one window shares the same fractional offset, bilinear
sampling changes an exact quadratic by a constant only: the stationary point of a
quadratic image is recovered exactly.

The window positions are fixed integer offsets from the point, so the weighted least
squares fit is one fixed (6, M) linear map applied to every window: a fit is a matrix
product over all seeds at once, and each iteration costs one gather and one product for
every seed still moving; bilinear interpolation is linear too, so it is folded into the
same matrix. Nothing loops over seeds in Python.

Coordinates are markerbench's: (x, y) in pixels, x right, y down, origin at the CENTRE of
the top-left pixel (a marker centred between the four middle pixels of a 24x24 patch is
at (11.5, 11.5)). Outside the image, the image is continued by repeating its border
pixels before smoothing (OpenCV's BORDER_REPLICATE), so a window may overhang the border;
its fit is then biased towards the replicated pixels, and so is the point.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

#: Defaults: a light blur and a 7x7 window weighted by a Gaussian of sigma 2 px, chosen on
#: tune splits only (the opencv plugin's README has the grid): on synthetic-easy, 48
#: settings behind Shi-Tomasi and hsmt4ft-s2 seeds put seven within 10 % of the best
#: rmse_axis (0.0098-0.0107 px, inside the noise); of those, this one had the lowest
#: error on synthetic-controlled at blur 2 and at noise 20 (larger windows and weaker
#: smoothing suffer near the patch border when blurred, smaller ones under noise).
DEFAULT_SIGMA = 0.7
DEFAULT_HALF_WINDOW = 3
DEFAULT_WINDOW_SIGMA = 2.0
DEFAULT_ITERATIONS = 10
DEFAULT_TOL = 1e-3
DEFAULT_MAX_STEP = 1.0
#: Rejects only round-off: a flat image's fit has |det H| ~ 1e-28, while a marker with 2
#: grey levels of contrast still has ~ 0.05 (easy-set markers 20-400), and ~ 1e-6 in
#: [0, 1] units.
DEFAULT_DET_MARGIN = 1e-9


class SaddleResult(NamedTuple):
    """What :func:`saddle_refine` returns, one row per seed (N = number of seeds).

    Attributes:
        xy: (N, 2) float64 refined (x, y); where ``ok`` is False, the point where the
            iteration stopped (the seed itself when its first fit was not a saddle).
        ok: (N,) bool: every fit on the way was a saddle, a step shorter than ``tol``
            came within ``iterations`` steps without leaving the image or ``max_shift``
            of the seed, and the fit at the returned point is a saddle
            (``det H < -det_margin``).
        residual: (N,) float64 weighted RMS residual of the fit at the returned point, in
            the image's grey levels after smoothing: how far the window is from a
            quadratic (NaN for a seed off its image).
        strength: (N,) float64 ``sqrt(max(-det H, 0))`` of the fit at the returned
            point, grey levels per px^2: the geometric mean of the magnitudes of the
            two principal second derivatives (H's eigenvalues), 0 for anything that is
            not a saddle. It grows with contrast and sharpness, so as a confidence it ranks
            points of one image better than points of different images.
    """

    xy: np.ndarray
    ok: np.ndarray
    residual: np.ndarray
    strength: np.ndarray


#: Images per smoothing call: OpenCV filters up to 128 interleaved channels at once, and a
#: (H, W, 128) layout gives its row filter long rows instead of one short row per patch.
_CHANNELS = 128


def _smooth_padded(stack: np.ndarray, sigma: float, pad: int) -> np.ndarray:
    """Smooth each image of a (B, H, W) stack and pad it by ``pad`` px on every side.

    Returns a new (B, H + 2 pad, W + 2 pad) array, float64 for float64 input, float32
    otherwise. The border is replicated before smoothing, so inside the image this is
    OpenCV's BORDER_REPLICATE blur of each image on its own.
    """
    b, h, w = stack.shape
    dtype = np.float64 if stack.dtype == np.float64 else np.float32
    depth = cv2.CV_64F if dtype == np.float64 else cv2.CV_32F
    if stack.dtype not in (np.uint8, np.float32, np.float64):
        stack = stack.astype(dtype)
    out = np.empty((b, h + 2 * pad, w + 2 * pad), dtype)
    kernel = None
    if sigma > 0:
        r = max(1, int(np.ceil(3.0 * sigma)))
        kernel = cv2.getGaussianKernel(2 * r + 1, float(sigma), depth)
    for lo in range(0, b, _CHANNELS):  # one call per 128 images, not per seed
        part = stack[lo : lo + _CHANNELS]
        layer = np.ascontiguousarray(part.transpose(1, 2, 0))  # images as interleaved channels
        if pad:
            layer = cv2.copyMakeBorder(layer, pad, pad, pad, pad, cv2.BORDER_REPLICATE).reshape(
                h + 2 * pad, w + 2 * pad, len(part))
        if kernel is not None:
            layer = cv2.sepFilter2D(layer, depth, kernel, kernel, borderType=cv2.BORDER_REPLICATE)
        # back to one image after the other: a window's rows are then contiguous to gather
        out[lo : lo + len(part)] = layer.reshape(layer.shape[0], layer.shape[1], len(part)).transpose(2, 0, 1)
    return out


def gaussian_smooth(images: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of each image of a (B, H, W) stack, borders replicated.

    Args:
        images: (B, H, W) or (H, W) array of real grey levels.
        sigma: standard deviation in px; taps out to ceil(3 sigma). 0 = no blur.

    Returns:
        A new array of the input's shape (the input is never modified): float64 for
        float64 input, float32 otherwise. Each image is blurred on its own (OpenCV's
        BORDER_REPLICATE), so the result does not depend on the rest of the batch.
    """
    arr = np.asarray(images)
    if arr.ndim not in (2, 3):
        raise ValueError(f"gaussian_smooth: expected (B, H, W) or (H, W) images, got shape {arr.shape}")
    return _smooth_padded(arr.reshape((-1,) + arr.shape[-2:]), sigma, 0).reshape(arr.shape)


@lru_cache(maxsize=32)
def _fit_operators(half_window: int, window_sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The weighted least-squares quadratic fit over a (2k+1)^2 window, as fixed matrices.

    The window's samples are at offsets u = column - k, v = row - k from the point.

    Returns ``(Q, P, A, w)``:
        Q (L^2, 24), L = 2k + 2: maps the (L, L) integer-pixel grid around the point
            (rows floor(y) - k .. floor(y) + k + 1, columns likewise), flattened, to
            four 6-vectors q0, q1, q2, q3 such that the fit at fractional offset
            (fx, fy) is q0 + fx q1 + fy q2 + fx fy q3: bilinear interpolation and the
            fit are both linear, so they compose into one matrix.
        P (6, M): window samples -> (a, b, c, d, e, g); A (M, 6) the design matrix
            [u^2, uv, v^2, u, v, 1]; w (M,) the normalised Gaussian weights.
    """
    k = int(half_window)
    n = 2 * k + 1
    v, u = np.mgrid[-k : k + 1, -k : k + 1].astype(np.float64)
    u, v = u.ravel(), v.ravel()
    a = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1)
    w = np.exp(-0.5 * (u * u + v * v) / float(window_sigma) ** 2) if window_sigma > 0 else np.ones_like(u)
    w /= w.sum()
    p = np.linalg.solve(a.T @ (w[:, None] * a), (w[:, None] * a).T)
    big = 2 * k + 2

    def select(dy: int, dx: int) -> np.ndarray:  # (M, L^2): the window's pixels shifted by (dy, dx)
        s = np.zeros((n * n, big * big))
        rows, cols = np.mgrid[0:n, 0:n]
        s[np.arange(n * n), ((rows + dy) * big + cols + dx).ravel()] = 1.0
        return s

    s00, s01, s10, s11 = select(0, 0), select(0, 1), select(1, 0), select(1, 1)
    # W = S00 G + fx (S01 - S00) G + fy (S10 - S00) G + fx fy (S11 - S10 - S01 + S00) G
    q = np.concatenate([p @ s00, p @ (s01 - s00), p @ (s10 - s00), p @ (s11 - s10 - s01 + s00)]).T
    for m in (q, p, a, w):
        m.setflags(write=False)
    return np.ascontiguousarray(q), p, a, w


class _Grid:
    """Gathers the (2k+2)^2 integer-pixel grid around points of a padded, smoothed (B, Hp, Wp) stack."""

    def __init__(self, padded: np.ndarray, pad: int, half_window: int) -> None:
        big = 2 * int(half_window) + 2
        self.windows = sliding_window_view(padded, (big, big), axis=(1, 2))  # a view: nothing copied
        self.first = pad - int(half_window)  # grid row/column 0 sits k px before floor(y) / floor(x)

    def __call__(self, image: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) image indices and (n, 2) points on their images -> ((n, L^2) grids, (n, 2) fractions)."""
        base = np.floor(xy)
        frac = xy - base
        col = base[:, 0].astype(np.int64) + self.first
        row = base[:, 1].astype(np.int64) + self.first
        grid = self.windows[image, row, col]  # (n, L, L)
        return grid.reshape(len(xy), -1).astype(np.float64), frac


#: Rows per matrix product. OpenBLAS spreads a product over its threads above about
#: 262,144 multiply-adds (m n k); waking them costs more than this small product itself
#: (2-4x the whole refinement on a loaded 2-core machine), so blocks stay below that.
_ROWS = 128


def _matmul_rows(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x @ m`` for (n, p) ``x`` and (p, q) ``m``, in blocks of rows on the calling thread."""
    out = np.empty((len(x), m.shape[1]), dtype=np.result_type(x, m))
    for lo in range(0, len(x), _ROWS):  # n / 128 calls: blocks of seeds, not one call per seed
        np.matmul(x[lo : lo + _ROWS], m, out=out[lo : lo + _ROWS])
    return out


def _fit(grid: np.ndarray, frac: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(n, L^2) grids and (n, 2) fractional offsets -> (n, 6) coefficients (a, b, c, d, e, g)."""
    parts = _matmul_rows(grid, q)  # (n, 24)
    fx, fy = frac[:, 0:1], frac[:, 1:2]
    return parts[:, 0:6] + fx * parts[:, 6:12] + fy * parts[:, 12:18] + (fx * fy) * parts[:, 18:24]


def saddle_refine(
    images: np.ndarray,
    seeds: np.ndarray,
    *,
    image_index: np.ndarray | None = None,
    sigma: float = DEFAULT_SIGMA,
    half_window: int = DEFAULT_HALF_WINDOW,
    window_sigma: float = DEFAULT_WINDOW_SIGMA,
    iterations: int = DEFAULT_ITERATIONS,
    tol: float = DEFAULT_TOL,
    max_step: float = DEFAULT_MAX_STEP,
    max_shift: float = np.inf,
    det_margin: float = DEFAULT_DET_MARGIN,
) -> SaddleResult:
    """Refine X-corner seeds to the saddle point of a locally fitted quadratic.

    Two layouts:

    * patch batch: ``images`` (B, H, W), ``seeds`` (B, 2), one seed per image
      (``image_index`` None);
    * many seeds per image: ``seeds`` (N, 2) with ``image_index`` (N,) ints into the
      B images (for one frame, :func:`saddle_refine_points`).

    Each image is smoothed once, however many seeds it has; every image is treated on
    its own, so a seed's result does not depend on the rest of the batch.

    Args:
        images: (B, H, W) stack (or one (H, W) image) of grey levels, uint8 or float.
        seeds: (x, y) start points, float, markerbench's convention (origin at the
            centre of the top-left pixel).
        image_index: (N,) image of each seed; None = seed i belongs to image i.
        sigma: Gaussian smoothing of the image before fitting, px (0 = none).
        half_window: the fit window is (2 half_window + 1)^2 samples around the point.
        window_sigma: standard deviation of the Gaussian weights of the fit, px
            (0 = uniform weights).
        iterations: most fit-and-step rounds per seed.
        tol: a seed has converged when its step is shorter than this, px.
        max_step: a step longer than this, px, is shortened to it (a poor fit far from
            the saddle cannot throw the point away in one go).
        max_shift: a point whose next step would take it farther than this from its
            seed stops where it is, not ok.
        det_margin: a fit is a saddle when ``det H < -det_margin`` ((grey/px^2)^2); the
            default only rejects round-off (a flat image).

    Returns:
        :class:`SaddleResult` with (N, 2) ``xy`` and (N,) ``ok``, ``residual`` and
        ``strength``, the last two from a final fit at the returned point. A point
        whose fit is not a saddle stops where it is; a seed off its image (or not
        finite) is returned as it is; both are not ok.
    """
    k = int(half_window)
    if k < 1:
        raise ValueError(f"saddle_refine: half_window must be >= 1, got {half_window}")
    stack = np.asarray(images)
    if stack.ndim == 2:
        stack = stack[None]
    if stack.ndim != 3:
        raise ValueError(f"saddle_refine: expected (B, H, W) images, got shape {np.shape(images)}")
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    n = len(seeds)
    if image_index is None:
        if n != len(stack):
            raise ValueError(f"saddle_refine: {n} seeds for {len(stack)} images; pass image_index "
                             "for several seeds per image")
        image = np.arange(n, dtype=np.int64)
    else:
        image = np.asarray(image_index, dtype=np.int64).reshape(-1)
        if image.shape != (n,):
            raise ValueError(f"saddle_refine: image_index has shape {image.shape}, expected ({n},)")
        if n and (image.min() < 0 or image.max() >= len(stack)):
            raise ValueError(f"saddle_refine: image_index outside 0..{len(stack) - 1}")

    xy = seeds.copy()
    ok = np.zeros(n, dtype=bool)
    residual = np.full(n, np.nan)
    strength = np.zeros(n)
    _, h, w = stack.shape
    if n == 0 or h == 0 or w == 0:
        return SaddleResult(xy, ok, residual, strength)

    def on_image(p: np.ndarray) -> np.ndarray:  # False for NaN too
        return (p[:, 0] >= -0.5) & (p[:, 0] <= w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] <= h - 0.5)

    live = np.flatnonzero(on_image(seeds))
    if len(live) == 0:
        return SaddleResult(xy, ok, residual, strength)
    used = np.unique(image[live])  # smooth only the images that have seeds
    slot = np.zeros(len(stack), dtype=np.int64)
    slot[used] = np.arange(len(used))
    # A point on the image has floor(x) >= -1, so its grid reaches k + 1 px beyond the border.
    padded = _smooth_padded(stack[used] if len(used) < len(stack) else stack, sigma, k + 1)
    grid_at = _Grid(padded, k + 1, k)
    q, _, a_op, weights = _fit_operators(k, float(window_sigma))
    where = slot[image]

    converged = np.zeros(n, dtype=bool)
    active = live
    for _ in range(max(1, int(iterations))):
        if len(active) == 0:
            break
        grid, frac = grid_at(where[active], xy[active])
        a, b, c, d, e = _fit(grid, frac, q)[:, :5].T
        det = 4.0 * a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # the fit's stationary point: H s = -(d, e), H = [[2a, b], [b, 2c]]
            step = np.stack([(b * e - 2.0 * c * d) / det, (b * d - 2.0 * a * e) / det], axis=1)
            length = np.hypot(step[:, 0], step[:, 1])
            step *= np.minimum(1.0, float(max_step) / length)[:, None]
        moved = xy[active] + step
        shift = np.hypot(*(moved - seeds[active]).T)
        saddle = (det < -float(det_margin)) & np.isfinite(length)
        goes = saddle & (shift <= float(max_shift)) & on_image(moved)
        xy[active[goes]] = moved[goes]
        done = goes & (length < float(tol))
        converged[active[done]] = True
        active = active[goes & ~done]  # the rest stop where they are: not a saddle, or going too far

    # Final fit at the returned points: the confidence of exactly what is returned.
    grid, frac = grid_at(where[live], xy[live])
    coef = _fit(grid, frac, q)
    a, b, c = coef[:, :3].T
    det = 4.0 * a * c - b * b
    fx, fy = frac[:, 0:1], frac[:, 1:2]
    big = 2 * k + 2
    g = grid.reshape(-1, big, big)
    top = g[:, :-1, :-1] + fx[:, :, None] * (g[:, :-1, 1:] - g[:, :-1, :-1])
    bottom = g[:, 1:, :-1] + fx[:, :, None] * (g[:, 1:, 1:] - g[:, 1:, :-1])
    window = (top + fy[:, :, None] * (bottom - top)).reshape(len(live), -1)
    resid = window - _matmul_rows(coef, np.ascontiguousarray(a_op.T))
    residual[live] = np.sqrt(np.einsum("ij,ij,j->i", resid, resid, weights))
    strength[live] = np.sqrt(np.maximum(-det, 0.0))
    ok[live] = converged[live] & (det < -float(det_margin))
    return SaddleResult(xy, ok, residual, strength)


def saddle_refine_points(image: np.ndarray, seeds: np.ndarray, **options: float) -> SaddleResult:
    """:func:`saddle_refine` for many (N, 2) seeds in one (H, W) image (e.g. a whole frame).

    The image is smoothed once; ``options`` are :func:`saddle_refine`'s keywords.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"saddle_refine_points: expected a 2-D image, got shape {img.shape}")
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    return saddle_refine(img[None], seeds, image_index=np.zeros(len(seeds), dtype=np.int64), **options)
