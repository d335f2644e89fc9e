"""The fast renderer against exact areas, the supersampled reference, and the convention.

Coordinates: (x, y) px, origin at the centre of the top-left pixel; pixel (i, j) is the
square [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5].
"""

from __future__ import annotations

import numpy as np
import pytest

from markerbench.datasets.synthetic.distributions import gradient_overlay, sample_easy, sample_medium
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.reference import render_reference
from markerbench.datasets.synthetic.render import apply_gradient, render_batch

SHAPE = (24, 24)


def marker(**kw) -> MarkerParams:
    base = dict(x=11.5, y=11.5, sx=8.0, sy=8.0, r1=0.0, r2=0.0, dark=40.0, bright=200.0, background=100.0)
    base.update(kw)
    return MarkerParams(**base)


def _draw(kind: str, n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    if kind == "easy":
        params, _ = sample_easy(rng, n)
        return params, None
    params, meta = sample_medium(rng, n)
    return params, gradient_overlay(meta["gradient"], meta["gradient_angle_deg"], SHAPE)


@pytest.mark.parametrize("kind", ["easy", "medium"])
def test_fast_matches_supersampled_reference(kind):
    params, grad = _draw(kind, 300)
    fast = render_batch(params, SHAPE, grad)
    ref = render_reference(params, SHAPE, ss=16)
    if grad is not None:
        apply_gradient(ref, grad)
    diff = np.abs(np.rint(fast).astype(int) - np.rint(ref).astype(int))
    # ss=16 point sampling quantises an edge near-parallel to the sample grid to 1/16 of
    # a pixel: up to 1/32 x contrast (165) ~ 5 grey levels off the true box integral on
    # a few pixels. The bulk must agree; the worst markers are checked at ss=64 below.
    assert diff.max() <= 6
    assert (diff > 2).mean() < 1e-3
    assert (diff > 1).mean() < 5e-3
    worst = np.argsort(np.abs(fast - ref).reshape(len(params), -1).max(axis=1))[-3:]
    fine = render_reference(params[worst], SHAPE, ss=64)
    if grad is not None:
        apply_gradient(fine, grad[worst])
    # ss=64 is within 0.5/64 x 165 ~ 1.3 of exact even on aligned edges.
    assert np.abs(fast[worst] - fine).max() < 1.3


@pytest.mark.parametrize("sx,sy,r1,r2", [(5, 5, 0, 0), (9, 4, 0.3, 1.1), (12, 3.5, 2.0, 0.4), (6, 7, 0.0, 0.785)])
def test_exact_areas(sx, sy, r1, r2):
    # Whole ellipse inside the patch: the coverages add up to its area exactly, and the
    # two dark quadrants (an affine image of half the disc) to half of it.
    p = marker(x=11.3, y=11.8, sx=sx, sy=sy, r1=r1, r2=r2, dark=1.0, bright=1.0, background=0.0)
    assert render_batch(p, SHAPE).sum() == pytest.approx(np.pi * sx * sy, abs=2e-3)
    p = marker(x=11.3, y=11.8, sx=sx, sy=sy, r1=r1, r2=r2, dark=1.0, bright=0.0, background=0.0)
    assert render_batch(p, SHAPE).sum() == pytest.approx(np.pi * sx * sy / 2, abs=2e-3)


def test_axis_aligned_marker_pixel_fractions():
    # A huge axis-aligned marker: the quadrant lines are x = 11.3 and y = 11.6.
    p = marker(x=11.3, y=11.6, sx=1e3, sy=1e3, dark=1.0, bright=0.0, background=0.0)
    img = render_batch(p, SHAPE)[0]
    # Pixel (11, 11) spans x in [10.5, 11.5]: 0.8 left of the line, above y = 11.6: dark.
    assert img[11, 11] == pytest.approx(0.8, abs=1e-5)
    # Pixel (12, 11): 0.1 above the line; dark = left&above + right&below.
    assert img[12, 11] == pytest.approx(0.8 * 0.1 + 0.2 * 0.9, abs=1e-5)
    assert img[12, 12] == pytest.approx(0.9, abs=1e-5)
    assert img[0, 0] == 1.0 and img[0, 23] == 0.0


def test_centre_convention_symmetric_marker():
    # (11.5, 11.5) is between the four middle pixels: the image is point-symmetric.
    for r in (0.0, 0.37):
        p = marker(r1=r, r2=0.2 * r)
        fast = render_batch(p, SHAPE)[0]
        assert np.abs(fast - fast[::-1, ::-1]).max() < 1e-3
        ref = render_reference(p, SHAPE, ss=16)[0]
        assert np.abs(ref - ref[::-1, ::-1]).max() < 1e-6
        assert np.abs(fast - ref).max() < 2.0


def test_quarter_pixel_shift_moves_the_edge():
    # Marker at x = 11.75: column 12 spans [11.5, 12.5], a quarter of it left of the line.
    p = marker(x=11.75, sx=1e3, sy=1e3, dark=0.0, bright=100.0, background=0.0)
    img = render_batch(p, SHAPE)[0]
    # Above the centre, left of the line is dark (qx < 0, qy < 0), right is bright.
    assert img[5, 11] == pytest.approx(0.0, abs=1e-4)
    assert img[5, 12] == pytest.approx(75.0, abs=1e-3)
    # The bright mass of a row measures the edge from the patch's right border (x = 23.5).
    edge = 23.5 - img[5].astype(np.float64).sum() / 100.0
    assert edge == pytest.approx(11.75, abs=1e-4)


def test_gradient_overlay_matches_authors_ramp():
    # Angle 0: opacity a at the top edge (y = -0.5), a/2 at the bottom edge (y = 23.5).
    g = gradient_overlay(np.array([0.4]), np.array([0.0]), SHAPE)
    o0, ox, oy, omax = g[0]
    assert ox == pytest.approx(0.0) and omax == 0.4
    assert o0 + oy * -0.5 == pytest.approx(0.4)
    assert o0 + oy * 23.5 == pytest.approx(0.2)
    img = np.zeros((1, 24, 24), dtype=np.float32)
    apply_gradient(img, g)
    assert img[0, 0, 0] == pytest.approx(255 * (0.4 - 0.4 / 48 / 2 * 1), rel=1e-4)


def test_output_dtype_and_shape():
    params, _ = _draw("easy", 5)
    out = render_batch(params, (20, 30))
    assert out.shape == (5, 20, 30) and out.dtype == np.float32
    assert np.isfinite(out).all()
