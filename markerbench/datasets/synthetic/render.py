"""Fast, exact box-filtered rendering of Secchi-disk patches, vectorised over a batch.

Coordinates follow DESIGN.md: (x, y) in pixels, origin at the CENTRE of the top-left
pixel, so pixel (row i, column j) is the square [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5].
Each output pixel is the mean grey level over its square, i.e. a camera integrating
light with a box filter; ``reference.render_reference`` approximates the same integral
by point sampling and is the yardstick this module is tested against.

How (per pixel, all in numpy over the whole batch):

* Most pixels are crossed by at most one straight quadrant line and not by the
  ellipse. For a straight line the covered fraction of a square is exact in closed
  form: with ``d`` the signed distance from the pixel centre and ``n`` the unit
  normal, it is the CDF at ``d`` of U(-|nx|/2, |nx|/2) + U(-|ny|/2, |ny|/2), a
  trapezoid. The two line coverages combine multilinearly into the dark fraction.
* Pixels the ellipse may cross, or that both lines cross (the X centre), are gathered
  across the batch and integrated exactly in disc coordinates, where the pixel is a
  parallelogram, the ellipse the unit circle and the quadrant lines the axes: the
  area of a polygon inside the unit disc is a sum over its edges of (triangle from
  the origin) ∩ disc, and clipping each edge to a quadrant gives the quadrant areas
  (the clipped polygon's extra edges lie on rays from the origin and add nothing).

The bulk path is float32; the gathered exact path is float64 so that last-ulp
differences between machines' transcendental functions never flip a rounded byte.
"""

from __future__ import annotations

import numpy as np

from markerbench.datasets.synthetic.geometry import MarkerParams

_F32 = np.float32
# Sub-batch size: keeps the (b, H, W) temporaries in cache.
SUB_BATCH = 256


def render_batch(
    params: MarkerParams,
    shape: tuple[int, int] = (24, 24),
    gradient: np.ndarray | None = None,
) -> np.ndarray:
    """Render a batch of markers exactly (box filter); returns (B, H, W) float32 grey levels.

    Args:
        params: B markers; centres in pixel-centre coordinates (see module docstring).
        shape: (H, W) of every patch.
        gradient: optional (B, 4) light overlay, see ``apply_gradient``.

    Returns:
        Grey levels 0-255 as float32, not rounded (add noise, then round).
    """
    h, w = shape
    out = np.empty((len(params), h, w), dtype=_F32)
    for s in range(0, len(params), SUB_BATCH):
        _render_into(params[s : s + SUB_BATCH], out[s : s + SUB_BATCH])
    if gradient is not None:
        apply_gradient(out, gradient)
    return out


def apply_gradient(images: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """Composite a linear white light overlay onto ``images`` (B, H, W) in place.

    ``gradient[b] = (o0, ox, oy, omax)``: at the pixel CENTRE (x, y) the overlay opacity
    is ``o = clip(o0 + ox * x + oy * y, 0, omax)`` and the grey becomes
    ``g + o * (255 - g)`` (white over the scene with opacity o, the authors' SVG
    linearGradient). Applied per pixel centre after the box filter, in the same way
    for the reference, so fast and reference stay comparable.
    """
    g = np.asarray(gradient, dtype=np.float64).reshape(-1, 4)
    b, h, w = images.shape
    xs = np.arange(w, dtype=np.float64)
    ys = np.arange(h, dtype=np.float64)
    o = g[:, 0, None, None] + g[:, 1, None, None] * xs[None, None, :] + g[:, 2, None, None] * ys[None, :, None]
    o = np.clip(o, 0.0, g[:, 3, None, None]).astype(images.dtype)
    images += o * (images.dtype.type(255) - images)
    return images


def _render_into(p: MarkerParams, out: np.ndarray) -> None:
    b, h, w = out.shape
    m = p.inverse_affine()  # (b, 2, 2): image offset -> disc coordinates
    xs = np.arange(w, dtype=np.float64)[None, :] - p.x[:, None]  # (b, w)
    ys = np.arange(h, dtype=np.float64)[None, :] - p.y[:, None]  # (b, h)
    # q = M (pixel - centre) as a broadcast sum of a column term and a row term.
    qx = (m[:, 0, 0, None] * xs).astype(_F32)[:, None, :] + (m[:, 0, 1, None] * ys).astype(_F32)[:, :, None]
    qy = (m[:, 1, 0, None] * xs).astype(_F32)[:, None, :] + (m[:, 1, 1, None] * ys).astype(_F32)[:, :, None]
    r2 = qx * qx
    r2 += qy * qy

    # Straight lines: exact coverage of {q_k > 0} and whether the line crosses the pixel.
    cover = []
    crosses = []
    for k, q in enumerate((qx, qy)):
        norm = np.hypot(m[:, k, 0], m[:, k, 1])
        ha = np.maximum(np.abs(m[:, k, 0]), np.abs(m[:, k, 1])) / norm / 2  # half-widths of
        hb = np.minimum(np.abs(m[:, k, 0]), np.abs(m[:, k, 1])) / norm / 2  # the trapezoid
        hb = np.maximum(hb, 1e-6)  # avoid 0/0 for axis-aligned lines; error ~1e-6
        d = q * (1.0 / norm).astype(_F32)[:, None, None]  # signed distance in pixels
        c, x = _halfplane_cover(d, ha, hb)
        cover.append(c)
        crosses.append(x)
    c1, c2 = cover
    # Dark where qx * qy > 0: fraction c1 c2 + (1 - c1)(1 - c2), exact when <= 1 line crosses.
    fd = c1 * c2
    fd *= 2
    fd -= c1
    fd -= c2
    fd += 1
    dark = p.dark.astype(_F32)[:, None, None]
    bright = p.bright.astype(_F32)[:, None, None]
    fd *= dark - bright
    fd += bright
    np.copyto(out, np.where(r2 <= 1, fd, p.background.astype(_F32)[:, None, None]))

    # The ellipse may cross the pixel iff 1 - rho < |q| < 1 + rho, with rho the
    # circumradius of the pixel's parallelogram in disc coordinates (conservative).
    rho = np.maximum(np.hypot(m[:, 0, 0] + m[:, 0, 1], m[:, 1, 0] + m[:, 1, 1]),
                     np.hypot(m[:, 0, 0] - m[:, 0, 1], m[:, 1, 0] - m[:, 1, 1])) / 2 + 1e-6
    lo2 = (np.maximum(1 - rho, 0) ** 2).astype(_F32)[:, None, None]
    hi2 = ((1 + rho) ** 2).astype(_F32)[:, None, None]
    near_e = (r2 > lo2) & (r2 < hi2)
    any_line = crosses[0] | crosses[1]
    # Ellipse only: one quadrant colour, exact disc area.
    _exact_fill(p, m, out, np.flatnonzero(near_e & ~any_line), quadrants=False)
    # Ellipse and a line, or both lines: exact quadrant areas.
    _exact_fill(p, m, out, np.flatnonzero((near_e & any_line) | (crosses[0] & crosses[1])), quadrants=True)


def _halfplane_cover(d: np.ndarray, ha: np.ndarray, hb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of each unit pixel on the positive side of a line at signed distance d.

    ``ha >= hb`` are |n_x|/2, |n_y|/2 sorted, (b,) per marker. The tail mass of the
    trapezoid beyond s = |d| (s <= ha + hb) is 1/2 - s/(2 ha) + max(s - ha + hb, 0)^2 / (8 ha hb).
    Also returns whether the line crosses the pixel (s < ha + hb).
    """
    apb = (ha + hb).astype(_F32)[:, None, None]
    amb = (ha - hb).astype(_F32)[:, None, None]
    inv2a = (0.5 / ha).astype(_F32)[:, None, None]
    inv8ab = (0.125 / (ha * hb)).astype(_F32)[:, None, None]
    s = np.abs(d)
    crosses = s < apb
    np.minimum(s, apb, out=s)
    t = s - amb
    np.maximum(t, 0, out=t)
    t *= t
    t *= inv8ab
    s *= inv2a
    t -= s
    t += _F32(0.5)  # t = tail mass T(|d|)
    # Coverage of the positive side: 1 - T where d > 0, else T.
    return np.where(d > 0, _F32(1) - t, t), crosses


def _exact_fill(p: MarkerParams, m: np.ndarray, out: np.ndarray, idx: np.ndarray, quadrants: bool) -> None:
    """Overwrite the pixels ``idx`` (flat indices into ``out``) with their exact mean grey."""
    if idx.size == 0:
        return
    b, h, w = out.shape
    bi, rem = np.divmod(idx, h * w)
    yi, xi = np.divmod(rem, w)
    mm = m[bi]  # (N, 2, 2)
    dx = xi - p.x[bi]
    dy = yi - p.y[bi]
    qx = mm[:, 0, 0] * dx + mm[:, 0, 1] * dy
    qy = mm[:, 1, 0] * dx + mm[:, 1, 1] * dy
    # Parallelogram corners in disc coordinates, in the order of the pixel corners
    # (-,-), (+,-), (+,+), (-,+); its signed area is det(M).
    hx0, hx1 = mm[:, 0, 0] / 2, mm[:, 1, 0] / 2  # M @ (1/2, 0)
    hy0, hy1 = mm[:, 0, 1] / 2, mm[:, 1, 1] / 2  # M @ (0, 1/2)
    sx = np.array([-1, 1, 1, -1], dtype=np.float64)
    sy = np.array([-1, -1, 1, 1], dtype=np.float64)
    vx = qx[:, None] + sx * hx0[:, None] + sy * hy0[:, None]  # (N, 4)
    vy = qy[:, None] + sx * hx1[:, None] + sy * hy1[:, None]
    ax, ay = vx, vy
    bx, by = np.roll(vx, -1, axis=1), np.roll(vy, -1, axis=1)
    det = mm[:, 0, 0] * mm[:, 1, 1] - mm[:, 0, 1] * mm[:, 1, 0]
    bg, dk, br = p.background[bi], p.dark[bi], p.bright[bi]
    if not quadrants:
        disc = _disc_triangle_area(ax, ay, bx, by).sum(axis=1)
        frac = disc / det
        inside = np.where(qx * qy > 0, dk, br)
        col = bg + (inside - bg) * frac
    else:
        # Edges clipped to the two dark quadrants, appended after the unclipped edges.
        pieces = [(ax, ay, bx, by)]
        for sgn in (1.0, -1.0):
            pieces.append(_clip_to_quadrant(ax, ay, bx, by, sgn, sgn))
        allx0 = np.concatenate([q[0] for q in pieces], axis=1)
        ally0 = np.concatenate([q[1] for q in pieces], axis=1)
        allx1 = np.concatenate([q[2] for q in pieces], axis=1)
        ally1 = np.concatenate([q[3] for q in pieces], axis=1)
        areas = _disc_triangle_area(allx0, ally0, allx1, ally1)
        disc = areas[:, :4].sum(axis=1) / det
        dark = areas[:, 4:].sum(axis=1) / det
        col = bg * (1 - disc) + dk * dark + br * (disc - dark)
    out.reshape(-1)[idx] = col


def _clip_to_quadrant(ax, ay, bx, by, sgx: float, sgy: float):
    """Clip segments A->B to the quadrant {sgx * x >= 0, sgy * y >= 0}; empty -> A'=B'."""
    dx, dy = bx - ax, by - ay
    tlo = np.zeros_like(ax)
    thi = np.ones_like(ax)
    with np.errstate(divide="ignore", invalid="ignore"):
        for g0, g1 in ((sgx * ax, sgx * dx), (sgy * ay, sgy * dy)):
            r = -g0 / g1
            lo = np.where(g1 > 0, r, np.where((g1 == 0) & (g0 < 0), np.inf, -np.inf))
            hi = np.where(g1 < 0, r, np.inf)
            np.maximum(tlo, lo, out=tlo)
            np.minimum(thi, hi, out=thi)
    np.maximum(thi, tlo, out=thi)
    np.minimum(tlo, 1.0, out=tlo)
    np.minimum(thi, 1.0, out=thi)
    return ax + tlo * dx, ay + tlo * dy, ax + thi * dx, ay + thi * dy


def _disc_triangle_area(ax, ay, bx, by) -> np.ndarray:
    """Signed area of triangle (origin, A, B) intersected with the unit disc."""
    dx, dy = bx - ax, by - ay
    dd = dx * dx + dy * dy
    dd = np.where(dd == 0, 1.0, dd)  # empty segment: D = 0, every term below is 0
    ad = ax * dx + ay * dy
    aa = ax * ax + ay * ay
    sq = np.sqrt(np.maximum(ad * ad - dd * (aa - 1), 0))
    t1 = np.clip((-ad - sq) / dd, 0, 1)
    t2 = np.clip((-ad + sq) / dd, 0, 1)
    c1x, c1y = ax + t1 * dx, ay + t1 * dy
    c2x, c2y = ax + t2 * dx, ay + t2 * dy
    # Arc from A to C1, the chord C1 C2 inside the disc, arc from C2 to B.
    area = np.arctan2(ax * c1y - ay * c1x, ax * c1x + ay * c1y)
    area += c1x * c2y - c1y * c2x
    area += np.arctan2(c2x * by - c2y * bx, c2x * bx + c2y * by)
    return 0.5 * area
