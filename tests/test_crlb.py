"""The Cramér–Rao bound on the marker centre: closed forms, numerics, dataset hooks, and
a maximum-likelihood fit that reaches (and does not beat) it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markerbench.datasets.synthetic.controlled import SyntheticControlled, gaussian_blur
from markerbench.datasets.synthetic.datasets import SyntheticEasy, SyntheticMedium
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard
from markerbench.datasets.synthetic.render import render_batch
from markerbench.scoring import crlb

_erf = np.vectorize(math.erf, otypes=[np.float64])


def _id(ds) -> str:
    """A dataset's name and the options it sets away from their defaults."""
    moved = [f"{k}={v:g}" for k, v in ds.config.items() if v != ds.options[k].default]
    return ",".join([ds.name, *moved])


def _positives(ds, n: int):
    chunk = next(ds.iter_chunks("test", n, n))
    return chunk, chunk.has_marker


# --- closed forms ------------------------------------------------------------------------

def test_box_filtered_step_edge_matches_the_closed_form():
    """A vertical edge a + c H(x - x0), each pixel the exact covered fraction: only the
    pixel holding x0 in each row depends on x0, with slope -c, so with a and c known the
    bound is sigma_n / (|c| sqrt(H)); with a and c unknown it is the inverse of the
    analytic efficient information d^T (I - P) d, P the projector onto (1, f)."""
    h, w, a, c, sigma = 10, 12, 40.0, 120.0, 3.0
    x0 = np.array([4.3, 6.71, 8.05])
    cols = np.arange(w, dtype=np.float64)

    def cover(x):  # (B,) -> (B, W): the bright fraction of each column
        return np.clip(cols[None, :] + 0.5 - x[:, None], 0.0, 1.0)

    known = crlb.fisher_bound(lambda t: np.repeat((a + c * cover(t[:, 0]))[:, None, :], h, axis=1),
                              x0[:, None], sigma**2, 1e-3, interest=(0,))
    np.testing.assert_allclose(known[:, 0], sigma / (c * math.sqrt(h)), rtol=1e-2)

    theta = np.column_stack([x0, np.full(3, a), np.full(3, c)])
    unknown = crlb.fisher_bound(lambda t: np.repeat((t[:, 1:2] + t[:, 2:3] * cover(t[:, 0]))[:, None, :], h, axis=1),
                                theta, sigma**2, np.array([1e-3, 1.0, 1.0]), interest=(0,))
    for k, x in enumerate(x0):
        f = np.tile(cover(np.array([x]))[0], h)
        d = np.tile(-c * ((cols + 0.5 - x > 0) & (cols + 0.5 - x < 1)), h)
        basis = np.column_stack([np.ones_like(f), f])
        perp = d - basis @ np.linalg.lstsq(basis, d, rcond=None)[0]
        assert unknown[k, 0] == pytest.approx(sigma / math.sqrt(perp @ perp), rel=1e-2)
    assert (unknown[:, 0] > known[:, 0]).all()  # unknown levels cost information here


def test_gaussian_blurred_edge_matches_the_analytic_fisher_information():
    """mu = a + c Phi((x - x0) / s) at pixel centres, iid noise sigma_n: the bound on x0 is
    sigma_n / sqrt(H sum_j (c phi_j / s)^2) with a, c, s known, and the (x0, x0) element of
    the inverse analytic information matrix with a, c, s unknown."""
    h, w, sigma = 8, 16, 2.0
    theta = np.array([[7.3, 30.0, 100.0, 1.2], [9.9, 80.0, -60.0, 0.7]])  # x0, a, c, s
    xs = np.arange(w, dtype=np.float64)

    def render(t):
        z = (xs[None, :] - t[:, 0:1]) / t[:, 3:4]
        return np.repeat((t[:, 1:2] + t[:, 2:3] * 0.5 * (1 + _erf(z / math.sqrt(2))))[:, None, :], h, axis=1)

    steps = np.array([1e-3, 1.0, 1.0, 1e-3])
    known = crlb.fisher_bound(lambda t: render(np.column_stack([t, theta[:, 1:]])), theta[:, :1], sigma**2, 1e-3,
                              interest=(0,))
    unknown = crlb.fisher_bound(render, theta, sigma**2, steps, interest=(0,))
    for k, (x0, a, c, s) in enumerate(theta):
        z = (xs - x0) / s
        pdf = np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
        grad = np.stack([-c * pdf / s, np.ones(w), 0.5 * (1 + _erf(z / math.sqrt(2))), -c * pdf * z / s])
        info = h * grad @ grad.T / sigma**2  # every row of the image is the same
        assert known[k, 0] == pytest.approx(1 / math.sqrt(info[0, 0]), rel=1e-2)
        assert unknown[k, 0] == pytest.approx(math.sqrt(np.linalg.inv(info)[0, 0]), rel=1e-2)


def test_bound_scales_with_the_noise_sd():
    ds = SyntheticEasy()
    chunk, pos = _positives(ds, 60)
    theta = crlb.marker_theta(crlb.marker_params_from_meta(chunk.meta, pos))
    render, steps = crlb.marker_model(ds.shape)
    one = crlb.fisher_bound(render, theta, 1.5, steps)
    two = crlb.fisher_bound(render, theta, 4 * 1.5, steps)
    np.testing.assert_allclose(two, 2 * one, rtol=1e-9)


def test_derivative_steps_are_converged():
    """Halving (and doubling) every difference step leaves the bounds where they were."""
    ds = SyntheticEasy()
    chunk, pos = _positives(ds, 600)
    theta = crlb.marker_theta(crlb.marker_params_from_meta(chunk.meta, pos))
    var = chunk.meta["noise"][pos] ** 2 / 3
    ref = crlb.marker_bound(theta, var, ds.shape)
    for scale in (0.5, 2.0):
        other = crlb.marker_bound(theta, var, ds.shape, step_scale=scale)
        assert crlb.crlb_axis(other) == pytest.approx(crlb.crlb_axis(ref), rel=1e-4)
        # Per sample: a pixel within a step of a coverage kink makes the last digits move.
        assert np.quantile(np.abs(other / ref - 1), 0.99) < 1e-3
        assert np.abs(other / ref - 1).max() < 1e-2


def test_float64_render_and_parameter_chart_reproduce_the_datasets_renderer():
    ds = SyntheticEasy()
    chunk, pos = _positives(ds, 200)
    params = crlb.marker_params_from_meta(chunk.meta, pos)
    render, _ = crlb.marker_model(ds.shape)
    img64 = render(crlb.marker_theta(params))
    assert img64.dtype == np.float64
    np.testing.assert_allclose(img64, render_batch(params, ds.shape), atol=1e-3)  # float32 rounding only
    np.testing.assert_allclose(img64, crlb.render64(params, ds.shape), atol=1e-9)  # the chart round trip


def test_blur_with_fixed_taps_is_the_datasets_blur():
    rng = np.random.default_rng(1)
    images = rng.uniform(0, 255, (3, 24, 24))
    for sigma in (0.6, 1.0, 2.0):
        r = max(1, math.ceil(3 * sigma))
        np.testing.assert_allclose(crlb.blur_fixed_taps(images, np.full(3, sigma), r), gaussian_blur(images, sigma),
                                   atol=1e-9)


def test_censoring_factor_and_effective_variance():
    # Mean on a limit: Phi(0) + phi(0)^2 / Phi(0) = 1/2 + 1/pi.
    f = crlb.censoring_factor(np.array([0.0, 255.0, 128.0, -50.0, 300.0]), 4.0)
    np.testing.assert_allclose(f, [0.5 + 1 / math.pi, 0.5 + 1 / math.pi, 1.0, 0.0, 0.0], atol=1e-9)
    # Monotone in the distance from the limit, and between the two extremes.
    g = crlb.censoring_factor(np.linspace(-6, 6, 49), 1.0)
    assert (np.diff(g) > 0).all() and g[0] < 1e-6 and g[-1] > 1 - 1e-6
    v = crlb.effective_noise_var(np.array([[[128.0, -50.0]]]), np.array([3.0]))
    assert v[0, 0, 0] == pytest.approx(3.0 + 1 / 12) and np.isinf(v[0, 0, 1])


def test_pooling_and_unidentifiable_samples():
    assert crlb.crlb_axis(np.array([[3.0, 4.0], [np.nan, np.nan]])) == pytest.approx(math.sqrt(12.5))
    bounds = np.array([[0.01, 0.01], [0.02, 0.02], [5.0, 5.0], [np.nan, np.nan]])
    summary = crlb.summarise(bounds, np.ones(4, bool))
    assert summary == {"crlb_axis_px": pytest.approx(math.sqrt(2.5e-4)), "median_axis_px": pytest.approx(0.015),
                       "n_positive": 4, "n_unidentifiable": 1, "n_nonlocal": 1}
    # The efficiency takes bound and RMSE over the same samples: the local, finite ones.
    errors = np.array([[0.01, -0.01], [0.04, 0.0], [3.0, 3.0], [1.0, 1.0]])
    eff = crlb.efficiency(bounds, errors)
    assert eff["n"] == 2 and eff["n_excluded"] == 2
    assert eff["rmse_axis_px"] == pytest.approx(math.sqrt(4.5e-4))
    assert eff["efficiency"] == pytest.approx(math.sqrt(2.5 / 4.5))
    # Contrast 0: no marker to see, the centre is not identifiable.
    ds = SyntheticControlled(contrast=0.0)
    chunk, pos = _positives(ds, 20)
    bounds = ds.crlb_per_sample(chunk)
    summary = crlb.summarise(bounds, pos)
    assert summary["n_unidentifiable"] == summary["n_positive"] == 10
    assert math.isnan(summary["crlb_axis_px"])


# --- dataset hooks -----------------------------------------------------------------------

HOOKED = [SyntheticEasy(), SyntheticMedium(), SyntheticControlled(blur=2.0, perspective=60.0, contrast=0.5),
          SyntheticControlled(scale=0.5, angle=0.0), SyntheticBayer()]


def _model(ds, chunk, pos):
    """The parameters and model of the positives, rebuilt here independently of the hooks."""
    m = {k: np.asarray(v, dtype=np.float64)[pos] for k, v in chunk.meta.items()}
    if isinstance(ds, SyntheticControlled):
        phi = np.deg2rad(m["tilt_axis_deg"])
        params = MarkerParams(x=m["x"], y=m["y"], sx=m["radius"], sy=m["radius"] * np.cos(np.deg2rad(m["perspective_deg"])),
                              r1=np.deg2rad(m["angle_deg"]) - phi, r2=phi, dark=m["dark"], bright=m["bright"],
                              background=m["background"])
        theta = crlb.marker_theta(params)
        sigma = ds.config["blur"]
        if sigma > 0:
            theta = np.column_stack([theta, np.full(len(theta), sigma)])
            render, steps = crlb.marker_model(ds.shape, blur_radius=max(1, math.ceil(3 * sigma)))
        else:
            render, steps = crlb.marker_model(ds.shape)
        return render, steps, theta, np.full(len(theta), ds.config["noise"] ** 2)
    theta = crlb.marker_theta(crlb.marker_params_from_meta(chunk.meta, pos))
    var = m["noise"] ** 2 / 3
    if isinstance(ds, SyntheticMedium):
        render, steps = crlb.marker_model(ds.shape, gradient=True)
        return render, steps, np.column_stack([theta, m["gradient"], np.deg2rad(m["gradient_angle_deg"])]), var
    if isinstance(ds, SyntheticBayer):
        render, steps = crlb.mosaic_model(ds.shape)
        return render, steps, np.column_stack([theta[:, :6]] + [m[c] for c in crlb.MOSAIC_COLOURS]), var
    render, steps = crlb.marker_model(ds.shape)
    return render, steps, theta, var


@pytest.mark.parametrize("ds", HOOKED, ids=_id)
def test_hook_model_reproduces_the_samples(ds):
    """The rebuilt noiseless image is within the noise amplitude plus rounding of every
    positive's bytes, so the hook bounds the images the detectors see; negatives get NaN."""
    chunk, pos = _positives(ds, 40)
    render, _, theta, var = _model(ds, chunk, pos)
    resid = np.abs(chunk.images[pos].astype(np.float64) - render(theta))
    if isinstance(ds, SyntheticControlled):
        allowed = np.full(len(theta), 0.5)  # noise 0 in these settings: rounding only
    else:
        allowed = np.sqrt(3 * var) + 0.5  # U(-a, a) then rounding
    assert (resid.max(axis=(1, 2)) <= allowed + 2e-3).all()
    bounds = ds.crlb_per_sample(chunk)
    assert bounds.shape == (len(chunk), 2)
    assert np.isnan(bounds[~pos]).all() and np.isfinite(bounds[pos]).all() and (bounds[pos] > 0).all()


def test_hard_dataset_has_no_bound():
    ds = SyntheticHard()
    chunk = next(ds.iter_chunks("test", 4))
    assert ds.crlb_per_sample(chunk) is None


def _two_line_bound(theta: np.ndarray, var: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(B, 2) bound from the two quadrant lines alone, each line's angle unknown.

    A straight edge of contrast c and unit normal n gives, per unit length, information
    c^2 kappa / v about its offset, kappa = integral of the squared trapezoid density =
    (w1 - w2 / 3) / w1^2 with w1 >= w2 the |components| of n (1 for an axis-aligned line,
    0.94 at 45 degrees). With its angle unknown, a segment t in [t1, t2] along the line
    (t = 0 at the centre) keeps the share var(t) / (var(t) + mean(t)^2) of it (the
    intercept of a line fit). Each line bounds n . centre; the two sum to a 2x2 matrix.
    """
    h, w = shape
    x, y, a1, a2, l1, l2, dark, bright = theta[:, :8].T
    info = np.zeros((len(theta), 2, 2))
    for ang, length in ((a1, l1), (a2, l2)):
        u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        lo, hi = -length, length.copy()  # inside the disc, then inside the patch
        for k, (p, size) in enumerate(((x, w), (y, h))):
            with np.errstate(divide="ignore"):
                ta, tb = (-0.5 - p) / u[:, k], (size - 0.5 - p) / u[:, k]
            lo, hi = np.maximum(lo, np.minimum(ta, tb)), np.minimum(hi, np.maximum(ta, tb))
        seg = np.clip(hi - lo, 0, None)
        share = (seg**2 / 12) / (seg**2 / 12 + ((lo + hi) / 2) ** 2)
        w1, w2 = np.abs(n).max(axis=1), np.abs(n).min(axis=1)
        per_length = (bright - dark) ** 2 * (w1 - w2 / 3) / w1**2 / var
        info += (per_length * seg * share)[:, None, None] * n[:, :, None] * n[:, None, :]
    return np.sqrt(np.diagonal(np.linalg.inv(info), axis1=1, axis2=2))


def test_easy_bound_agrees_with_the_two_line_approximation():
    """synthetic-easy's crlb_axis lies within 10 % of the two-line approximation.

    What the approximation leaves out moves the bound both ways by a few per cent each:
    the disc's rim (visible when a semi-axis is short) adds information, the unknown
    grey levels and the pixel grid near the centre remove some. For scale: contrast
    U(60, 165) (E[1/c^2] = 1/(60 * 165)), v = E[a^2]/3 + 1/12 = 0.81 grey^2, two lines of
    ~24 px with ~half their length kept by the unknown angles give ~2e-3 px.
    """
    ds = SyntheticEasy()
    chunk, pos = _positives(ds, 600)
    bounds = ds.crlb_per_sample(chunk)[pos]
    theta = crlb.marker_theta(crlb.marker_params_from_meta(chunk.meta, pos))
    approx = _two_line_bound(theta, chunk.meta["noise"][pos] ** 2 / 3 + crlb.QUANTISATION_VAR, ds.shape)
    assert 1.5e-3 < crlb.crlb_axis(bounds) < 3.5e-3
    assert crlb.crlb_axis(bounds) == pytest.approx(crlb.crlb_axis(approx), rel=0.1)
    assert np.median(bounds / approx) == pytest.approx(1.0, abs=0.1)


# --- a maximum-likelihood fit reaches the bound ------------------------------------------

def _ml_fit(render, steps, theta0: np.ndarray, images: np.ndarray, var: np.ndarray, iters: int = 8) -> np.ndarray:
    """Levenberg–Marquardt fit of every parameter to ``images`` (B, H, W), weighted by
    1/var (B, H, W), started from ``theta0`` (B, P): the Gaussian maximum-likelihood
    estimate near the truth. Parameters with no effect on the image are left alone."""
    th = theta0.astype(np.float64).copy()
    n, p = th.shape
    wt = np.where(np.isfinite(var), 1 / np.sqrt(var), 0.0).reshape(n, -1)
    y = images.reshape(n, -1).astype(np.float64)

    def cost(t):
        return (((y - render(t).reshape(n, -1)) * wt) ** 2).sum(axis=1)

    c, lam, eye = cost(th), np.full(n, 1e-3), np.eye(p)
    for _ in range(iters):
        jac = crlb.central_jacobian(render, th, steps) * wt[:, :, None]
        r = (y - render(th).reshape(n, -1)) * wt
        hess, grad = np.swapaxes(jac, 1, 2) @ jac, np.einsum("bnp,bn->bp", jac, r)
        diag = np.diagonal(hess, axis1=1, axis2=2)
        live = diag > 1e-12 * diag.max(axis=1, keepdims=True)
        hess = np.where(live[:, :, None] & live[:, None, :], hess, 0.0)
        for _ in range(6):  # raise the damping until the cost falls
            a = hess + eye * np.where(live, lam[:, None] * diag, 1.0)[:, None, :]
            d = np.linalg.solve(a, np.where(live, grad, 0.0)[..., None])[..., 0]
            new = cost(th + d)
            ok = new < c
            th[ok] += d[ok]
            c[ok] = new[ok]
            lam = np.where(ok, lam / 10, lam * 10)
            if ok.all():
                break
    return th


def _chi_ratio_quantile(k: float, z: float) -> float:
    """sqrt(chi2_k quantile / k) at the standard-normal quantile z (Wilson–Hilferty)."""
    return math.sqrt(max(0.0, 1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3)


def _efficiency_check(ds, n: int) -> dict[str, float]:
    """How the ML fit's errors on the positives among n samples compare with the bound.

    ``z_rms``: RMS over samples and axes of the normalised errors e / sigma (sigma the
    per-sample bound): ~ 1 for an efficient estimator, and its sample value over N
    positives has sd <= 1/sqrt(2N) (the mean of 2N squared unit normals, x and y of a
    sample possibly correlated), so 1 - 3/sqrt(2N) is a 3-sigma low limit.
    ``ratio``: the pooled RMSE over ``crlb_axis``, the efficiency the scorer reports. Its
    mean square is ~ chi2_k / k times the bound's with k = (sum s_i)^2 / sum s_i^2 over
    s_i = sigma_x^2 + sigma_y^2 (Satterthwaite, one degree per sample, the wide side):
    the bounds spread over more than 10x, so k is far below 2N and ``low``, ``high``
    (its 3-sigma limits) are wider than 1 -+ 3/sqrt(2N).
    """
    chunk, pos = _positives(ds, n)
    render, steps, theta, var = _model(ds, chunk, pos)
    eff_var = crlb.effective_noise_var(render(theta), var)
    est = _ml_fit(render, steps, theta, chunk.images[pos], eff_var)
    bounds = ds.crlb_per_sample(chunk)[pos]
    err = est[:, :2] - theta[:, :2]
    s = (bounds**2).sum(axis=1)
    k = s.sum() ** 2 / (s**2).sum()
    return {"n": int(pos.sum()), "z_rms": float(np.sqrt(np.mean((err / bounds) ** 2))),
            "ratio": math.sqrt(np.mean(err**2)) / crlb.crlb_axis(bounds),
            "low": _chi_ratio_quantile(k, -3.0), "high": _chi_ratio_quantile(k, 3.0)}


@pytest.mark.parametrize("ds", [SyntheticEasy(), SyntheticMedium(), SyntheticControlled(blur=1.0, noise=10.0,
                                                                                           perspective=60.0),
                                SyntheticBayer()], ids=_id)
def test_ml_fit_reaches_but_does_not_beat_the_bound(ds):
    """100 positives: normalised errors' RMS >= 1 - 3/sqrt(200) = 0.79 and <= 1.5; the
    pooled efficiency within the chi band (low ~0.4-0.75 here) and <= 1.5 x its high."""
    got = _efficiency_check(ds, 200)
    assert 1 - 3 / math.sqrt(2 * got["n"]) <= got["z_rms"] <= 1.5, got
    assert got["low"] <= got["ratio"] <= 1.5 * got["high"], got


@pytest.mark.slow
def test_ml_fit_reaches_but_does_not_beat_the_bound_on_many_samples():
    """synthetic-easy, 2,000 positives: normalised errors' RMS >= 1 - 3/sqrt(4000) = 0.95,
    pooled RMSE >= bound x its chi low limit (~0.92), both within 1.5 x."""
    got = _efficiency_check(SyntheticEasy(), 4000)
    assert 1 - 3 / math.sqrt(2 * got["n"]) <= got["z_rms"] <= 1.5, got
    assert got["low"] <= got["ratio"] <= 1.5, got
