"""The physical limit: a per-sample Cramér–Rao lower bound on the marker centre.

For a sample whose noiseless image ``mu(theta)`` (B, H, W) is known as a function of
parameters ``theta`` (B, P) — the centre (x, y) first, then every nuisance (shape,
rotations, grey levels, light gradient, blur) — and whose pixels carry independent
noise of variance ``v`` (per image or per pixel), the Fisher information is

    J = sum_pixels grad(mu) grad(mu)^T / v                          (P, P)

and no unbiased estimator of (x, y) has a smaller variance than the (x, y) block of
J^-1, with every nuisance unknown. That block is the inverse of the *efficient*
information ``A_t^T (I - P_n) A_t`` (the Schur complement): ``A`` is the whitened
Jacobian (pixels x parameters, each row divided by sqrt(v)), ``A_t`` its x, y columns and
``P_n`` the projector onto the span of the nuisance columns. Computing it as a projection
(an SVD of the column-scaled nuisance block with a rank tolerance) rather than by
inverting J keeps it finite when a nuisance does not act on the image at all (the
background of a disc larger than the patch, the semi-diameters of a disc whose rim lies
outside it) or several act alike (a rim seen in two pixels only): such a nuisance is
unidentifiable but irrelevant, and the bound on x, y is still that of the estimable
quantity. A sample whose x, y columns lie (numerically) inside the nuisance span is not
identifiable: NaN. The noise variance itself, were it unknown too, would change nothing:
for Gaussian noise its information is orthogonal to that of the mean parameters.

Noise model (``effective_noise_var``): the dataset's own per-pixel noise variance
plus 1/12 grey^2 for the rounding to integers, raised per pixel where clipping at 0 or
255 censors the observation. Two approximations, both stated where they are used:

* Rounding as additive uniform noise U(-1/2, 1/2), independent of the signal. Exact only
  when the noise before rounding dithers it (noise sd of at least about half a grey
  level); with little noise the rounding error is a deterministic function of the grey
  level. The Gaussian is the noise of least Fisher information for a given variance,
  so for noise that is not Gaussian (uniform dither, rounding) the true Cramér–Rao
  bound is LOWER than the one computed from the variance alone: the figure here errs
  high, i.e. it is the limit of every estimator that uses the pixels linearly (the
  Gauss–Markov / least-squares limit, which a maximum-likelihood fit under a Gaussian
  model attains), not a strict bound for estimators that exploit the shape of a
  uniform noise density (whose moving support makes the regular Cramér–Rao theory
  inapplicable in the first place). With Gaussian noise of sd >> 1 (synthetic-controlled
  at noise 10, 20) it is the Cramér–Rao bound to within Sheppard's correction.
* Clipping at 0 and 255 (applied before rounding by every synthetic dataset) censors a
  pixel. It is handled as a censored (Tobit) Gaussian observation of the same variance:
  the pixel's information is multiplied by ``censoring_factor`` (1 far from the limits,
  about 0.82 with the mean on a limit, 0 deep beyond it), i.e. its variance divided.
  Rare in synthetic-easy (dark >= 1 grey, noise <= 2.55); common at high contrast in
  synthetic-controlled, where saturated pixels then carry nothing.

Use: a dataset whose image model is known implements ``crlb_per_sample(chunk)``
returning (B, 2) bounds (NaN for negatives) or None; ``summarise`` turns them into the
dataset's ``crlb_axis_px`` and ``efficiency`` gives a detector row's efficiency from the
bounds and errors of its true positives.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from types import ModuleType

import numpy as np

from markerbench.datasets.synthetic import render as _render_module
from markerbench.datasets.synthetic.bayer import channel_map
from markerbench.datasets.synthetic.distributions import gradient_overlay
from markerbench.datasets.synthetic.geometry import MarkerParams

#: A model of the noiseless image: (B, P) float64 parameters -> (B, H, W) grey levels.
RenderFn = Callable[[np.ndarray], np.ndarray]

#: Variance of rounding to whole grey levels, treated as additive U(-1/2, 1/2) noise.
QUANTISATION_VAR = 1.0 / 12.0

#: The marker parameters of ``marker_model``; the centre comes first. The shape is not
#: taken as ``MarkerParams``' (sx, sy, r1, r2) but as the affine map A = R(r2) S R(r1)
#: itself, through its columns A e1 = length1 (cos angle1, sin angle1) and A e2 = length2
#: (cos angle2, sin angle2): the image directions of the two quadrant lines and the
#: conjugate semi-diameters of the disc's ellipse. The same family of images (any A with
#: det > 0), but a chart without singularities: (sx, sy, r1, r2) loses a dimension at a
#: circle (r1 and r2 then act alike), whereas here a disc whose rim lies outside the patch
#: has exactly null length columns (the lines do not depend on them) instead of two
#: combinations that cancel only to the truncation error of the differences.
MARKER_FIELDS = ("x", "y", "angle1", "angle2", "length1", "length2", "dark", "bright", "background")

# Central-difference steps (px, px, rad, rad, px, px, grey x3).
# The derivatives use the renderer in float64 (``render64``): the datasets' float32 bulk
# path rounds coordinates to ~5e-6 px, i.e. ~1e-3 grey on an edge pixel, which over a
# 2e-3 px difference is ~0.5 grey/px of noise: small against the x, y slopes (60-165
# grey/px) but the size of the weak nuisance columns, whose directions it would scramble.
# In float64 the rounding is ~1e-10 relative and the step is set by truncation: the pixel
# coverage of a straight line is quadratic in its offset (the trapezoid CDF), so a
# central difference is exact except for pixels within h of a kink (a fraction O(h) of
# the edge pixels); at 1e-3 px halving or doubling the step moves a pooled bound by
# ~1e-5 relative and a single sample's by <~1e-3 (tests check it). Line angles: 1e-4 rad moves a point at the patch corner
# (<= 17 px from the centre) by 1.7e-3 px, the same displacement. The image is affine in
# the grey levels, so any step is exact there; one grey level.
MARKER_STEPS = np.array([1e-3, 1e-3, 1e-4, 1e-4, 1e-3, 1e-3, 1.0, 1.0, 1.0])
# Extra nuisances. The overlay opacity is o = a * clip(u, 0, 1) with u independent of
# the opacity a, so the image is affine in a and any step is exact; the gradient angle
# (rad) moves the overlay smoothly (trigonometric), 1e-3 rad keeps the truncation O(h^2).
# Blur sigma (px): smooth in sigma with the taps held fixed (``blur_fixed_taps``), 1e-3.
GRADIENT_STEPS = np.array([1e-2, 1e-3])
BLUR_STEP = 1e-3

#: Relative singular value (of unit-norm nuisance columns) below which a nuisance
#: direction is merged away. What is left of exact degeneracies after ``NULL_EFFECT_GREY``
#: (e.g. a disc rim seen in only two pixels, where both lengths and the background act on
#: the same two values) comes out at the float64 rounding of the differences, <~1e-7 and
#: growing as the step shrinks; the weakest real directions in the synthetic sets are
#: ~1e-4 and do not depend on the step.
RANK_TOL = 1e-6
#: x, y count as not identifiable when the smallest eigenvalue of their efficient
#: information falls below this fraction of their information with nuisances known.
IDENTIFIABLE_TOL = 1e-9
#: A parameter whose step changes no pixel by more than this many grey levels has no
#: effect on the image (a background the disc hides, an absent overlay): its column is
#: float64 rounding (~1e-13 grey per step) and is set to exactly zero, so that it cannot
#: pass as a direction once columns are normalised. Steps move edges by ~1e-3 px, i.e.
#: ~0.1 grey, so a real effect is many orders above it.
NULL_EFFECT_GREY = 1e-8
#: The bound is a local, small-error result: once a sample's bound is a sizeable part of
#: the 4 px match radius (a marker of contrast ~0, seen only by its faint rim), the errors
#: of any detector are shaped by the matching and by ambiguity, not by the curvature of
#: the likelihood, and one such sample would dominate an RMS over thousands. Bounds
#: beyond a tenth of the radius are reported apart.
LOCAL_LIMIT_PX = 0.4
_SUB_BATCH = 256  # samples per Jacobian: (b, H*W, P) float64 stays ~ tens of MB


def central_jacobian(render: RenderFn, theta: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """d mu / d theta by central differences: (B, H*W, P) float64.

    Args:
        render: the image model, (B, P) -> (B, H, W).
        theta: (B, P) parameters.
        steps: (P,) step per parameter (each side), in the parameter's unit.
    """
    theta = np.asarray(theta, dtype=np.float64)
    b, p = theta.shape
    cols = []
    for k in range(p):
        up, down = theta.copy(), theta.copy()
        up[:, k] += steps[k]
        down[:, k] -= steps[k]
        diff = np.asarray(render(up), dtype=np.float64) - np.asarray(render(down), dtype=np.float64)
        cols.append(diff.reshape(b, -1) / (2 * steps[k]))
    return np.stack(cols, axis=-1)


def fisher_bound(render: RenderFn, theta: np.ndarray, noise_var: np.ndarray | float,
                 eps: np.ndarray | Sequence[float] | float, interest: Sequence[int] = (0, 1),
                 rank_tol: float = RANK_TOL) -> np.ndarray:
    """Per-sample Cramér–Rao standard-deviation bounds on the parameters ``interest``.

    Every other parameter is an unknown nuisance (see the module docstring for the
    projection that handles nuisances the image does not determine). A parameter whose
    step changes no pixel by more than ``NULL_EFFECT_GREY`` counts as having no effect,
    so ``render`` should return grey levels (or units of that order).

    Args:
        render: the noiseless image model, (B, P) float64 -> (B, H, W).
        theta: (B, P) true parameters; by default columns 0 and 1 are x and y.
        noise_var: per-pixel noise variance, a scalar, (B,) or (B, H, W); ``inf`` marks a
            pixel that carries no information.
        eps: central-difference step, (P,) per parameter or one scalar for all.
        interest: indices of the parameters bounded, in output order.
        rank_tol: see ``RANK_TOL``.

    Returns:
        (B, len(interest)) float64: sqrt of the diagonal of the inverse efficient
        information, in the parameters' units; NaN rows where the parameters of interest
        are not identifiable.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    b, p = theta.shape
    steps = np.broadcast_to(np.asarray(eps, dtype=np.float64), (p,))
    interest = list(interest)
    nuisance = [k for k in range(p) if k not in interest]
    out = np.full((b, len(interest)), np.nan)
    for s in range(0, b, _SUB_BATCH):
        th = theta[s : s + _SUB_BATCH]
        jac = central_jacobian(render, th, steps)  # (n, N, P)
        n, npix = jac.shape[:2]
        null = np.abs(jac).max(axis=1) * steps < NULL_EFFECT_GREY  # (n, P)
        jac[np.broadcast_to(null[:, None, :], jac.shape)] = 0.0
        var = np.broadcast_to(_per_sample(noise_var, b, s, len(th)), (n, npix))
        with np.errstate(divide="ignore"):
            weight = np.where(np.isfinite(var), 1.0 / np.sqrt(var), 0.0)
        a = jac * weight[:, :, None]
        out[s : s + len(th)] = _efficient_bound(a[:, :, interest], a[:, :, nuisance], rank_tol)
    return out


def _per_sample(noise_var: np.ndarray | float, b: int, s: int, n: int) -> np.ndarray:
    """The rows s..s+n of ``noise_var`` as (n, 1) or (n, H*W)."""
    v = np.asarray(noise_var, dtype=np.float64)
    if v.ndim == 0:
        return np.full((n, 1), float(v))
    if v.shape[0] != b:
        raise ValueError(f"noise_var has {v.shape[0]} rows for {b} samples")
    return v[s : s + n].reshape(n, -1)


def _efficient_bound(at: np.ndarray, an: np.ndarray, rank_tol: float) -> np.ndarray:
    """sqrt(diag((A_t^T (I - P_n) A_t)^-1)) per sample; at (n, N, k), an (n, N, m) -> (n, k)."""
    if an.shape[-1]:
        # Unit-norm nuisance columns: the rank decision does not depend on their units.
        norm = np.linalg.norm(an, axis=1, keepdims=True)
        u, sv, _ = np.linalg.svd(an / np.where(norm > 0, norm, 1.0), full_matrices=False)
        keep = sv > rank_tol * np.maximum(sv[:, :1], np.finfo(float).tiny)
        u = u * keep[:, None, :]
        perp = at - u @ (np.swapaxes(u, 1, 2) @ at)
    else:
        perp = at
    info = np.swapaxes(perp, 1, 2) @ perp  # (n, k, k)
    known = np.einsum("nik,nik->n", at, at)  # trace of the information with nuisances known
    lam = np.linalg.eigvalsh(info)
    ok = lam[:, 0] > IDENTIFIABLE_TOL * np.maximum(known, np.finfo(float).tiny)
    out = np.full(at.shape[::2], np.nan)
    if ok.any():
        cov = np.linalg.inv(info[ok])
        out[ok] = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    return out


def crlb_axis(bounds: np.ndarray) -> float:
    """The per-axis bound of a set of samples: sqrt(mean over samples and both axes of sigma^2).

    Pooled as ``rmse_axis_px`` pools errors (sqrt of the mean squared error over samples
    and axes), so ``crlb_axis(bounds[tp]) / rmse_axis`` on the same true positives ``tp``
    is the detector's efficiency (``efficiency`` does that). Rows with a NaN (negatives,
    unidentifiable samples) are left out; ``summarise`` counts them.

    Args:
        bounds: (B, 2) per-sample standard-deviation bounds on x and y, px.

    Returns:
        The pooled bound in px; NaN when no row is finite.
    """
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2)
    good = np.isfinite(b).all(axis=1)
    if not good.any():
        return math.nan
    return float(np.sqrt(np.mean(b[good] ** 2)))


def _local(bounds: np.ndarray, local_limit_px: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(finite rows, rows within the local regime) of (B, 2) bounds."""
    finite = np.isfinite(bounds).all(axis=1)
    if local_limit_px is None:
        return finite, finite
    with np.errstate(invalid="ignore"):
        return finite, finite & (bounds.max(axis=1) <= local_limit_px)


def summarise(bounds: np.ndarray, positive: np.ndarray,
              local_limit_px: float | None = LOCAL_LIMIT_PX) -> dict[str, float | int]:
    """The dataset figure ``crlb_axis_px`` over its positives, and what it leaves out.

    Args:
        bounds: (B, 2) as from a dataset's ``crlb_per_sample``.
        positive: (B,) bool, the samples holding a marker.
        local_limit_px: positives whose bound exceeds it are left out (see
            ``LOCAL_LIMIT_PX``); None keeps every finite one.

    Returns:
        ``crlb_axis_px`` (RMS, see ``crlb_axis``), ``median_axis_px`` (median over the
        samples kept of the per-sample RMS of the two axes), ``n_positive``,
        ``n_unidentifiable`` (NaN bound) and ``n_nonlocal`` (bound beyond the limit).
    """
    b = np.asarray(bounds, dtype=np.float64)[np.asarray(positive, dtype=bool)]
    finite, keep = _local(b, local_limit_px)
    per_sample = np.sqrt(np.mean(b[keep] ** 2, axis=1))
    return {"crlb_axis_px": crlb_axis(b[keep]),
            "median_axis_px": float(np.median(per_sample)) if per_sample.size else math.nan,
            "n_positive": len(b), "n_unidentifiable": int((~finite).sum()), "n_nonlocal": int((finite & ~keep).sum())}


def efficiency(bounds: np.ndarray, errors: np.ndarray,
               local_limit_px: float | None = LOCAL_LIMIT_PX) -> dict[str, float | int]:
    """A detector row's efficiency: bound over RMSE per axis, on the same samples.

    Args:
        bounds: (N, 2) per-sample bounds of the row's true positives (the samples its
            ``rmse_axis_px`` is taken over).
        errors: (N, 2) its signed errors (prediction - truth) on them, px.
        local_limit_px: samples whose bound exceeds it, or is NaN, are left out of both
            the bound and the RMSE (so the two stay on the same samples).

    Returns:
        ``efficiency`` (1 = at the limit; NaN when no sample is left), the
        ``crlb_axis_px`` and ``rmse_axis_px`` it divides, ``n`` and ``n_excluded``.
    """
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2)
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 2)
    _, keep = _local(b, local_limit_px)
    rmse = float(np.sqrt(np.mean(e[keep] ** 2))) if keep.any() else math.nan
    bound = crlb_axis(b[keep]) if keep.any() else math.nan
    return {"efficiency": bound / rmse if rmse > 0 else math.nan, "crlb_axis_px": bound, "rmse_axis_px": rmse,
            "n": int(keep.sum()), "n_excluded": int((~keep).sum())}


# --- noise model -------------------------------------------------------------------------

def _phi(z: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)


_erfc = np.vectorize(math.erfc, otypes=[np.float64])


def censoring_factor(mean: np.ndarray, var: np.ndarray | float, low: float = 0.0,
                     high: float = 255.0) -> np.ndarray:
    """Fisher information about the mean of a Gaussian observation clipped to [low, high],
    relative to the unclipped 1/var: the Tobit factor, in [0, 1], shape of ``mean``.

    With a = (low - mean)/sd, b = (high - mean)/sd, the clipped value's score is
    e/sd inside and -+phi/(sd Phi) at a clip, so the factor is
    ``Phi(b) - Phi(a) - (b phi(b) - a phi(a)) + phi(a)^2/Phi(a) + phi(b)^2/(1 - Phi(b))``.
    Evaluated only within 8 sd of a limit (1 or 0 beyond, to double precision).
    """
    mean = np.asarray(mean, dtype=np.float64)
    sd = np.sqrt(np.broadcast_to(np.asarray(var, dtype=np.float64), mean.shape))
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (low - mean) / sd
        b = (high - mean) / sd
    out = np.where((a >= 8) | (b <= -8), 0.0, 1.0)
    near = (np.abs(a) < 8) | (np.abs(b) < 8)
    if near.any():
        an, bn = a[near], b[near]
        lo_cdf = 0.5 * _erfc(-an / math.sqrt(2))  # Phi(a)
        hi_sf = 0.5 * _erfc(bn / math.sqrt(2))  # 1 - Phi(b)
        pa, pb = _phi(an), _phi(bn)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = (1 - hi_sf - lo_cdf) - (bn * pb - an * pa)
            f += np.where(lo_cdf > 0, pa * pa / lo_cdf, 0.0)
            f += np.where(hi_sf > 0, pb * pb / hi_sf, 0.0)
        out[near] = np.clip(f, 0.0, 1.0)
    return out


def effective_noise_var(mean: np.ndarray, noise_var: np.ndarray | float, low: float = 0.0,
                        high: float = 255.0) -> np.ndarray:
    """Per-pixel variance for ``fisher_bound``: (noise + rounding) / censoring factor.

    Args:
        mean: (B, H, W) noiseless grey levels, before clipping and rounding.
        noise_var: the dataset's noise variance before rounding, scalar or (B,).
        low, high: the clip limits.

    Returns:
        (B, H, W) float64; ``inf`` where a pixel is clipped for certain.
    """
    mean = np.asarray(mean, dtype=np.float64)
    v = np.asarray(noise_var, dtype=np.float64)
    v = (v.reshape(-1, *([1] * (mean.ndim - 1))) if v.ndim else v) + QUANTISATION_VAR
    v = np.broadcast_to(v, mean.shape)
    f = censoring_factor(mean, v, low, high)
    with np.errstate(divide="ignore"):
        return np.where(f > 0, v / f, np.inf)


# --- the Secchi-disk model of the synthetic datasets -------------------------------------

@lru_cache(maxsize=1)
def _float64_renderer() -> ModuleType:
    """A private copy of ``markerbench.datasets.synthetic.render`` whose bulk path is float64.

    Loaded from the same source file under another module name with its ``_F32`` set to
    float64, so the algorithm is the datasets' own and the datasets' module is untouched
    (their bytes cannot change). See ``MARKER_STEPS`` for why the derivatives need it.
    """
    spec = importlib.util.spec_from_file_location("markerbench.scoring._render64", _render_module.__file__)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    module._F32 = np.float64
    return module


def render64(params: MarkerParams, shape: tuple[int, int], gradient: np.ndarray | None = None) -> np.ndarray:
    """``render.render_batch`` computed in float64: (B, H, W) float64 grey levels."""
    return _float64_renderer().render_batch(params, shape, gradient)


def marker_theta(params: MarkerParams) -> np.ndarray:
    """(B, 9) parameters in ``MARKER_FIELDS`` order from ``MarkerParams``."""
    a = np.linalg.inv(params.inverse_affine())  # (B, 2, 2): disc -> image offset
    cols = [params.x, params.y, np.arctan2(a[:, 1, 0], a[:, 0, 0]), np.arctan2(a[:, 1, 1], a[:, 0, 1]),
            np.hypot(a[:, 0, 0], a[:, 1, 0]), np.hypot(a[:, 0, 1], a[:, 1, 1]),
            params.dark, params.bright, params.background]
    return np.stack(cols, axis=1)


def marker_params(theta: np.ndarray) -> MarkerParams:
    """``MarkerParams`` of (B, >= 9) parameters in ``MARKER_FIELDS`` order (the inverse of
    ``marker_theta``: A's SVD with both rotations proper, A = R(r2) diag(sx, sy) R(r1))."""
    theta = np.asarray(theta, dtype=np.float64)
    a = np.empty((len(theta), 2, 2))
    a[:, :, 0] = theta[:, 4, None] * np.stack([np.cos(theta[:, 2]), np.sin(theta[:, 2])], axis=1)
    a[:, :, 1] = theta[:, 5, None] * np.stack([np.cos(theta[:, 3]), np.sin(theta[:, 3])], axis=1)
    u, sv, vt = np.linalg.svd(a)
    flip = np.linalg.det(u) < 0  # det A > 0, so U and V^T are both proper or both not
    u[flip, :, 1] *= -1
    vt[flip, 1, :] *= -1
    return MarkerParams(x=theta[:, 0], y=theta[:, 1], sx=sv[:, 0], sy=sv[:, 1],
                        r1=np.arctan2(vt[:, 1, 0], vt[:, 0, 0]), r2=np.arctan2(u[:, 1, 0], u[:, 0, 0]),
                        dark=theta[:, 6], bright=theta[:, 7], background=theta[:, 8])


def blur_fixed_taps(images: np.ndarray, sigma: np.ndarray, radius: int) -> np.ndarray:
    """Separable Gaussian blur with per-image sigma and a fixed tap radius, float64.

    The same operator as ``controlled.gaussian_blur`` (reflecting borders, weights
    normalised to 1, the same sum order) when ``radius = max(1, ceil(3 sigma))``; holding
    the radius fixed makes the image a smooth function of sigma, so sigma can be
    differentiated (the dataset's radius jumps where 3 sigma crosses an integer, as at
    sigma = 1 and 2).

    Args:
        images: (B, H, W) grey levels.
        sigma: (B,) blur sd in px, > 0.
        radius: taps -radius..radius.
    """
    taps = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (taps[None, :] / np.asarray(sigma, dtype=np.float64)[:, None]) ** 2)
    w /= w.sum(axis=1, keepdims=True)
    x = np.asarray(images, dtype=np.float64)
    for axis in (1, 2):
        pad = [(0, 0)] * 3
        pad[axis] = (radius, radius)
        xp = np.pad(x, pad, mode="symmetric")
        n = x.shape[axis]
        out = np.zeros_like(x)
        for k in range(w.shape[1]):
            out += w[:, k, None, None] * np.take(xp, np.arange(k, k + n), axis=axis)
        x = out
    return x


def marker_model(shape: tuple[int, int], gradient: bool = False,
                 blur_radius: int | None = None) -> tuple[RenderFn, np.ndarray]:
    """The synthetic datasets' image model and its central-difference steps.

    Parameters, in order: ``MARKER_FIELDS`` (angles in radians); then, with ``gradient``,
    the light overlay's opacity and angle (radians) as in ``distributions.gradient_overlay``;
    then, with ``blur_radius``, the Gaussian blur sigma (px), applied after the render
    and the overlay with that fixed tap radius.

    Returns:
        ``(render, steps)``: render maps (B, P) -> (B, H, W) float64; steps is (P,).
    """
    steps = [MARKER_STEPS]
    if gradient:
        steps.append(GRADIENT_STEPS)
    if blur_radius is not None:
        steps.append(np.array([BLUR_STEP]))
    p_marker = len(MARKER_FIELDS)

    def render(theta: np.ndarray) -> np.ndarray:
        overlay = None
        if gradient:
            g = theta[:, p_marker : p_marker + 2]
            overlay = gradient_overlay(g[:, 0], np.rad2deg(g[:, 1]), shape)
        img = render64(marker_params(theta), shape, overlay)
        if blur_radius is not None:
            img = blur_fixed_taps(img, theta[:, -1], blur_radius)
        return img

    return render, np.concatenate(steps)


def marker_bound(theta: np.ndarray, noise_var: np.ndarray | float, shape: tuple[int, int],
                 gradient: bool = False, blur_radius: int | None = None,
                 step_scale: float = 1.0) -> np.ndarray:
    """Cramér–Rao bounds on (x, y) of synthetic markers, every nuisance unknown: (B, 2) px.

    Args:
        theta: (B, P) parameters as laid out by ``marker_model``.
        noise_var: the dataset's pixel-noise variance before rounding, scalar or (B,);
            rounding and clipping are added by ``effective_noise_var``.
        shape: (H, W) of the patches.
        gradient, blur_radius: see ``marker_model``.
        step_scale: factor on every difference step (to check convergence).
    """
    render, steps = marker_model(shape, gradient, blur_radius)
    return model_bound(render, steps, theta, noise_var, step_scale)


def scatter_positives(chunk_len: int, positive: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(chunk_len, 2) with ``bounds`` (P, 2) at the positive rows and NaN elsewhere."""
    out = np.full((chunk_len, 2), np.nan)
    out[np.asarray(positive, dtype=bool)] = bounds
    return out


def marker_params_from_meta(meta: dict[str, np.ndarray], rows: np.ndarray) -> MarkerParams:
    """The ``MarkerParams`` of ``rows`` from the metadata columns that synthetic-easy,
    -medium and -bayer record (x, y, sx, sy, r1_deg, r2_deg, dark, bright, background)."""
    col = {k: np.asarray(v, dtype=np.float64)[rows] for k, v in meta.items()}
    return MarkerParams(x=col["x"], y=col["y"], sx=col["sx"], sy=col["sy"], r1=np.deg2rad(col["r1_deg"]),
                        r2=np.deg2rad(col["r2_deg"]), dark=col["dark"], bright=col["bright"],
                        background=col["background"])


#: Parameter order of ``mosaic_model``: the geometry, then RGB of dark, bright, background.
MOSAIC_COLOURS = tuple(f"{region}_{ch}" for region in ("dark", "bright", "background")
                       for ch in ("red", "green", "blue"))


def mosaic_model(shape: tuple[int, int]) -> tuple[RenderFn, np.ndarray]:
    """The raw RGGB model of synthetic-bayer: the 6 geometry parameters of
    ``MARKER_FIELDS``, then the nine colour levels of ``MOSAIC_COLOURS``; returns
    ``(render, steps)`` as ``marker_model``. The raw image is affine in the colours, so
    their step is exact."""
    cmap = channel_map(shape)  # (H, W) channel index of each raw site

    def render(theta: np.ndarray) -> np.ndarray:
        # As bayer.render_mosaic: area fractions from the box filter, colours per site.
        one, zero = np.ones((len(theta), 1)), np.zeros((len(theta), 1))
        fd = render64(marker_params(np.hstack([theta[:, :6], one, zero, zero])), shape)
        fb = render64(marker_params(np.hstack([theta[:, :6], zero, one, zero])), shape)
        dark, bright, bg = (theta[:, k : k + 3][:, cmap] for k in (6, 9, 12))
        return fd * (dark - bg) + fb * (bright - bg) + bg

    return render, np.concatenate([MARKER_STEPS[:6], np.ones(9)])


def model_bound(render: RenderFn, steps: np.ndarray, theta: np.ndarray, noise_var: np.ndarray | float,
                step_scale: float = 1.0) -> np.ndarray:
    """``fisher_bound`` on (x, y) with the noise of ``effective_noise_var``: (B, 2) px.

    Args:
        render, steps: an image model, e.g. from ``marker_model`` or ``mosaic_model``.
        theta: (B, P) true parameters.
        noise_var: pixel-noise variance before rounding, scalar or (B,).
        step_scale: factor on every difference step (to check convergence).
    """
    theta = np.asarray(theta, dtype=np.float64)
    out = np.empty((len(theta), 2))
    for s in range(0, len(theta), _SUB_BATCH):
        th = theta[s : s + _SUB_BATCH]
        nv = noise_var if np.ndim(noise_var) == 0 else np.asarray(noise_var)[s : s + _SUB_BATCH]
        var = effective_noise_var(render(th), nv)
        out[s : s + len(th)] = fisher_bound(render, th, var, steps * step_scale)
    return out
