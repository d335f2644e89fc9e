"""Rendering of the ``store-separation`` frames: lens model, exact polygon coverage, markers.

Pixel coordinates follow DESIGN.md (origin at the centre of the top-left pixel), which is
also OpenCV's convention for K. Pixel (row i, column j) is the square [j-0.5, j+0.5] x
[i-0.5, i+0.5].

* Lens: pinhole K with OpenCV's radial-tangential model (k1, k2, p1, p2, k3). ``distort``
  maps normalised ray coordinates to pixels (what cv2.projectPoints does);
  ``undistort_pixels`` inverts it by Newton's method to machine precision. A per-pixel ray
  map (the undistorted normalised coordinates of every pixel centre, with a one-pixel
  border) is computed once per camera.
* Surfaces (wing panel, pylon faces, store silhouette) are polygons: clipped in 3-D
  against a frustum slightly larger than the image, projected with the distortion after
  subdividing their edges to <= 2 px, and rasterised with their EXACT box-filter coverage
  (signed-area accumulation along rows, the method of font rasterisers), so edges are
  anti-aliased exactly and polygons sharing an edge tile without seams.
* Markers: within each marker's bounding box, an S x S supersampled grid (sample k of
  pixel j at x = j + (k + 0.5)/S - 0.5); each sample's ray is the ray map bilinearly
  interpolated (within 1e-4 px of the exact inverse, see tests); the ray meets the
  sticker's plane through a homography, giving the sticker coordinates (u, v); the sample
  is inside iff u^2 + v^2 <= r^2, dark iff u v > 0. The S^2 samples of a pixel average to
  its coverage and grey.
* Layers are composited back to front per pixel (painter's order wing, pylon, store).
  Where a body drawn later crosses a marker's box, that body's exact coverage of every
  supersample square removes the hidden part of the sticker and the marker's pixel
  coverage is rescaled so that it adds exactly its visible area (``_occluded_pool``): a
  hidden marker leaves no trace, a partly hidden one shows exactly its visible part.
* The background is evaluated exactly every 8 px and bilinearly interpolated (it is
  smooth); the store's smooth shade is computed per pixel once per frame.
* All per-pixel arithmetic is float32/float64 additions, multiplications, divisions and
  square roots (correctly rounded everywhere); transcendental functions only touch
  per-object scalars or are evaluated in float64, so the bytes agree across machines.
"""

from __future__ import annotations

import math

import numpy as np

from markerbench.datasets.synthetic.lens import distort, undistort_pixels  # noqa: F401 - re-exported

_F32 = np.float32


# -- lens ------------------------------------------------------------------------------------

class Lens:
    """K, distortion and the per-pixel ray map of one frame size."""

    def __init__(self, k: np.ndarray, dist: np.ndarray, width: int, height: int) -> None:
        self.k = np.asarray(k, np.float64)
        self.dist = np.asarray(dist, np.float64)
        self.width, self.height = int(width), int(height)
        self.f = float(self.k[0, 0])
        # Ray map over pixel centres -1..W, -1..H (a one-pixel border for interpolation).
        us = np.arange(-1, self.width + 1, dtype=np.float64)
        vs = np.arange(-1, self.height + 1, dtype=np.float64)
        xn, yn = undistort_pixels(us[None, :], vs[:, None], self.k, self.dist)
        self.map_x, self.map_y = xn, yn  # (H + 2, W + 2) float64
        border_x = np.concatenate([xn[:, 0], xn[:, -1], xn[0, :], xn[-1, :]])
        border_y = np.concatenate([yn[:, 0], yn[:, -1], yn[0, :], yn[-1, :]])
        mx = 0.05 * (border_x.max() - border_x.min())
        my = 0.05 * (border_y.max() - border_y.min())
        self.limits = (border_x.min() - mx, border_x.max() + mx, border_y.min() - my, border_y.max() + my)

    def project(self, xc: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3), z > 0, -> pixels (N, 2)."""
        u, v = distort(xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2], self.k, self.dist)
        return np.stack([u, v], axis=1)

    def rays(self, x0: int, y0: int, w: int, h: int, s: int) -> tuple[np.ndarray, np.ndarray]:
        """Normalised rays of the s x s supersampled grid of pixels [x0, x0+w) x [y0, y0+h)."""
        off = (np.arange(s) + 0.5) / s - 0.5
        xs = (x0 + np.arange(w)[:, None] + off[None, :]).reshape(-1) + 1.0  # +1: map border
        ys = (y0 + np.arange(h)[:, None] + off[None, :]).reshape(-1) + 1.0
        ix = np.floor(xs).astype(np.intp)
        iy = np.floor(ys).astype(np.intp)
        fx = (xs - ix)[None, :]
        fy = (ys - iy)[:, None]
        out = []
        for m in (self.map_x, self.map_y):
            a = m[np.ix_(iy, ix)]
            b = m[np.ix_(iy, ix + 1)]
            c = m[np.ix_(iy + 1, ix)]
            d = m[np.ix_(iy + 1, ix + 1)]
            top = a + fx * (b - a)
            bot = c + fx * (d - c)
            out.append(top + fy * (bot - top))
        return out[0], out[1]

    def frustum_planes(self, near: float = 0.05) -> np.ndarray:
        """(5, 4) planes (n, c) with n . X >= c inside: near plane and the four sides."""
        ax0, ax1, ay0, ay1 = self.limits
        return np.array([[0, 0, 1.0, near], [1.0, 0, -ax0, 0], [-1.0, 0, ax1, 0], [0, 1.0, -ay0, 0],
                         [0, -1.0, ay1, 0]])


# -- polygons ------------------------------------------------------------------------------------

def clip_polygon(p: np.ndarray, normal: np.ndarray, c: float) -> np.ndarray:
    """Sutherland-Hodgman: the part of polygon p (n, d) with normal . x >= c."""
    if len(p) == 0:
        return p
    s = p @ normal - c
    inside = s >= 0
    if inside.all():
        return p
    if not inside.any():
        return p[:0]
    q = np.concatenate([p[1:], p[:1]])
    sq = np.concatenate([s[1:], s[:1]])
    cross = inside != (sq >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(cross, s / (s - sq), 0.0)
    inter = p + a[:, None] * (q - p)
    pts = np.stack([p, inter], axis=1)
    keep = np.stack([inside, cross], axis=1)
    return pts[keep]


def clip_to_frustum(poly_c: np.ndarray, planes: np.ndarray) -> np.ndarray:
    for pl in planes:
        poly_c = clip_polygon(poly_c, pl[:3], pl[3])
        if len(poly_c) < 3:
            return poly_c[:0]
    return poly_c


def densify(pn: np.ndarray, step: float) -> np.ndarray:
    """Closed polygon pn (n, 2) with every edge cut into pieces no longer than ``step``."""
    q = np.roll(pn, -1, axis=0)
    length = np.hypot(*(q - pn).T)
    cuts = np.maximum(1, np.ceil(length / step).astype(np.intp))
    edge = np.repeat(np.arange(len(pn)), cuts)
    frac = (np.arange(cuts.sum()) - np.repeat(np.cumsum(cuts) - cuts, cuts)) / np.repeat(cuts, cuts)
    return pn[edge] + frac[:, None] * (q[edge] - pn[edge])


def convex_hull(p: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain; (n, 2) -> hull vertices counter-clockwise (x right, y up)."""
    order = np.lexsort((p[:, 1], p[:, 0]))
    pts = [tuple(v) for v in p[order]]

    def half(seq):
        out: list[tuple[float, float]] = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def project_polygon(lens: Lens, poly_c: np.ndarray, planes: np.ndarray, step_px: float = 2.0) -> np.ndarray:
    """A camera-frame planar polygon -> its distorted outline in pixels ((0, 2) if unseen)."""
    poly_c = clip_to_frustum(poly_c, planes)
    if len(poly_c) < 3:
        return np.zeros((0, 2))
    pn = poly_c[:, :2] / poly_c[:, 2:3]
    return outline_pixels(lens, pn, step_px)


def outline_pixels(lens: Lens, pn: np.ndarray, step_px: float = 2.0) -> np.ndarray:
    dense = densify(pn, step_px / lens.f)
    u, v = distort(dense[:, 0], dense[:, 1], lens.k, lens.dist)
    return np.stack([u, v], axis=1)


def polygon_bbox(polys: list[np.ndarray], width: int, height: int) -> tuple[int, int, int, int] | None:
    """Integer pixel box [x0, x1) x [y0, y1) covering the polygons, clipped to the image."""
    pts = [p for p in polys if len(p)]
    if not pts:
        return None
    allp = np.concatenate(pts)
    x0 = max(0, int(math.floor(allp[:, 0].min() + 0.5)))
    y0 = max(0, int(math.floor(allp[:, 1].min() + 0.5)))
    x1 = min(width, int(math.floor(allp[:, 0].max() + 0.5)) + 1)
    y1 = min(height, int(math.floor(allp[:, 1].max() + 0.5)) + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def coverage(polys: list[np.ndarray], weights: list[float] | None, box: tuple[int, int, int, int]
             ) -> tuple[np.ndarray, np.ndarray | None]:
    """Exact box-filter coverage of polygons over the pixels of ``box``.

    Returns (sum of coverages, sum of weight x coverage or None if ``weights`` is None),
    each (h, w) float64, for non-overlapping simple polygons in pixel-centre coordinates
    (either orientation).
    Method: in cell coordinates (pixel (i, j) = [j, j+1) x [i, i+1)) every edge is cut at
    the grid lines; a piece of height dy at mean abscissa xm inside cell (r, c) adds
    dy (c + 1 - xm) to cell c and dy (xm - c) to cell c + 1 of row r; a running sum along
    the row gives each cell's covered area.
    """
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    cols = w + 4  # cells -1 .. w + 2
    pieces_e: list[np.ndarray] = []
    for k, poly in enumerate(polys):
        wt = 1.0 if weights is None else float(weights[k])
        if len(poly) < 3:
            continue
        p = poly + np.array([0.5 - x0, 0.5 - y0])
        lo, hi = p.min(axis=0), p.max(axis=0)
        inside = lo[0] >= -1 and hi[0] <= w + 1 and lo[1] >= 0 and hi[1] <= h
        for axis, c, sgn in (() if inside else ((0, -1.0, 1.0), (0, w + 1.0, -1.0), (1, 0.0, 1.0),
                                                (1, float(h), -1.0))):
            n = np.zeros(2)
            n[axis] = sgn
            p = clip_polygon(p, n, sgn * c)
            if len(p) < 3:
                break
        if len(p) < 3:
            continue
        q = np.concatenate([p[1:], p[:1]])
        area2 = float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))
        if area2 == 0:
            continue
        sign = -1.0 if area2 > 0 else 1.0
        e = np.column_stack([p, q, np.full(len(p), sign), np.full(len(p), sign * wt)])
        pieces_e.append(e)
    cov = np.zeros((h, w))
    wsum = None if weights is None else np.zeros((h, w))
    if not pieces_e:
        return cov, wsum
    e = np.concatenate(pieces_e)
    ax, ay, bx, by = e[:, 0], e[:, 1], e[:, 2], e[:, 3]
    fax, fbx = np.floor(ax), np.floor(bx)
    fay, fby = np.floor(ay), np.floor(by)
    ts = [np.zeros(len(e)), np.ones(len(e))]
    ids = [np.arange(len(e)), np.arange(len(e))]
    for fa, fb, a, b in ((fax, fbx, ax, bx), (fay, fby, ay, by)):
        n = np.abs(fb - fa).astype(np.intp)
        tot = int(n.sum())
        if tot:
            eid = np.repeat(np.arange(len(e)), n)
            j = np.arange(tot) - np.repeat(np.cumsum(n) - n, n)
            k = np.repeat(np.minimum(fa, fb) + 1, n) + j
            ts.append((k - a[eid]) / (b - a)[eid])
            ids.append(eid)
    t = np.concatenate(ts)
    eid = np.concatenate(ids)
    order = np.lexsort((t, eid))
    t, eid = t[order], eid[order]
    same = eid[1:] == eid[:-1]
    ta, tb, ei = t[:-1][same], t[1:][same], eid[:-1][same]
    dx, dy = (bx - ax)[ei], (by - ay)[ei]
    tm = 0.5 * (ta + tb)
    xm = ax[ei] + tm * dx
    ym = ay[ei] + tm * dy
    hgt = (tb - ta) * dy
    c = np.clip(np.floor(xm), -1, w + 1).astype(np.intp)
    r = np.clip(np.floor(ym), 0, h - 1).astype(np.intp)
    left = hgt * (c + 1 - xm)
    right = hgt - left
    base = r * cols + c + 1
    idx = np.concatenate([base, base + 1])
    size = h * cols
    for out, f in ((cov, e[ei, 4]), (wsum, e[ei, 5])):
        if out is None:
            continue
        acc = np.bincount(idx, weights=np.concatenate([left * f, right * f]), minlength=size)[:size]
        out[:] = np.cumsum(acc.reshape(h, cols), axis=1)[:, 1 : w + 1]
    np.clip(cov, 0.0, 1.0, out=cov)
    return cov, wsum


# -- markers -----------------------------------------------------------------------------------

def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def marker_homography(r: np.ndarray, t: np.ndarray, centre: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """3x3 G with G @ (xn, yn, 1) = s (a, b, 1), s > 0 in front, for sticker coordinates (a, b).

    H = [R u, R v, R c + t] maps (a, b, 1) to the ray; G is its adjugate, signed by det H.
    """
    hu, hv, hc = (r @ u).tolist(), (r @ v).tolist(), (r @ centre + t).tolist()
    adj = np.array([_cross(hv, hc), _cross(hc, hu), _cross(hu, hv)])
    det = float(adj[0] @ np.array(hu))
    return adj if det > 0 else -adj


def marker_samples(g: np.ndarray, xn: np.ndarray, yn: np.ndarray, radius: float, s: int) -> np.ndarray:
    """Code of each supersample ray (xn, yn): 0 off the sticker, 1 bright, 1 + (s^2 + 1) dark (uint32)."""
    a = g[0, 0] * xn + g[0, 1] * yn + g[0, 2]
    b = g[1, 0] * xn + g[1, 1] * yn + g[1, 2]
    w = g[2, 0] * xn + g[2, 1] * yn + g[2, 2]
    rr = w * radius
    inside = (a * a + b * b <= rr * rr) & (w > 0)
    code = inside.astype(np.uint32)
    code += (inside & ((a * b) > 0)).astype(np.uint32) * np.uint32(s * s + 1)
    return code


def pool(code: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Sum a (h s, w s) code of marker_samples over s x s blocks: (coverage, dark fraction) float32."""
    hs, ws = code.shape
    tot = code.reshape(hs, ws // s, s).sum(axis=-1, dtype=np.uint32)
    tot = tot.reshape(hs // s, s, ws // s).sum(axis=1, dtype=np.uint32)
    m = np.uint32(s * s + 1)
    inv = _F32(1.0 / (s * s))
    return (tot % m).astype(_F32) * inv, (tot // m).astype(_F32) * inv


# -- frames ------------------------------------------------------------------------------------

#: Sky/ground radiance (before exposure and gamma) against the sine of the ray elevation.
SKY_KNOTS = (np.array([-1.0, -0.25, -0.03, 0.03, 0.25, 1.0]), np.array([0.16, 0.22, 0.34, 1.05, 0.95, 0.80]))
EXPOSURE = 0.75  # radiance scale before the per-sequence exposure_scale and the gamma
BG_GRID = 8  # px between the background's exact samples (bilinear in between)


class FrameRenderer:
    """Renders one frame (grey, uint8) of the store-separation scene; see store_separation."""

    def __init__(self, lens: Lens, supersample: int = 4) -> None:
        from markerbench.datasets.synthetic import store_scene as sc

        self.sc = sc
        self.lens = lens
        self.s = int(supersample)
        self.bodies = sc.make_bodies()
        self.markers = sc.make_markers()
        self.planes = lens.frustum_planes()
        # Painter's order: the wing is above everything and the camera below it; the plane
        # z = PYLON_DEPTH separates pylon and store, so whichever is on the camera's side of
        # it is in front.
        below = sc.CAMERA_POSITION[2] > sc.PYLON_DEPTH
        self.order = ["wing", "pylon", "store"] if below else ["wing", "store", "pylon"]
        w, h = lens.width, lens.height
        self.gx = ((np.arange(w) - 0.5 * (w - 1)) / w).astype(np.float64)
        self.gy = ((np.arange(h) - 0.5 * (h - 1)) / w).astype(np.float64)
        # Background samples every BG_GRID px (unit rays), and the bilinear weights in between.
        g = BG_GRID
        uc = np.arange((w - 1) // g + 2, dtype=np.float64) * g
        vc = np.arange((h - 1) // g + 2, dtype=np.float64) * g
        xn, yn = undistort_pixels(uc[None, :], vc[:, None], lens.k, lens.dist)
        nrm = np.sqrt(xn * xn + yn * yn + 1)
        self.bg_rays = (xn / nrm, yn / nrm, 1 / nrm)
        self.bg_jx = np.arange(w) // g
        self.bg_fx = ((np.arange(w) % g) / g).astype(_F32)
        self.bg_jy = np.arange(h) // g
        self.bg_fy = ((np.arange(h) % g) / g).astype(_F32)[:, None]

    @staticmethod
    def encode(p, radiance):
        """Encoded grey (0-255, float64) of linear radiance: exposure, clip, gamma."""
        lin = np.clip(np.asarray(radiance, np.float64) * (EXPOSURE * p["exposure_scale"]), 0.0, 1.0)
        return 255.0 * lin ** (1.0 / p["gamma"])

    @staticmethod
    def gain(p, t: float) -> float:
        """Global gain (on the encoded image) at time t: slow drift plus a linear trend."""
        return 1.0 + p["gain_drift_amp"] * math.sin(2 * math.pi * p["gain_drift_hz"] * t + p["gain_phase"]) \
            + p["gain_slope_per_s"] * t

    def light_field(self, p, t: float, gain: float) -> np.ndarray:
        """(H, W) float32 multiplier: gain x exp(gx X + gy Y), a slow exponential gradient."""
        g = p["gradient_per_frame"] + p["gradient_rate_per_s"] * t
        row = (np.exp(g[0] * self.gx) * gain).astype(_F32)
        col = np.exp(g[1] * self.gy).astype(_F32)
        return col[:, None] * row[None, :]

    def background(self, p, r_ca: np.ndarray) -> np.ndarray:
        """Sky/ground by the sine of each ray's elevation in the airframe (z down)."""
        x, y, z = self.bg_rays
        s = -(r_ca[0, 2] * x + r_ca[1, 2] * y + r_ca[2, 2] * z)
        coarse = np.interp(s, SKY_KNOTS[0], self.encode(p, SKY_KNOTS[1])).astype(_F32)
        a = coarse[:, self.bg_jx]
        ex = a + self.bg_fx * (coarse[:, self.bg_jx + 1] - a)
        top = ex[self.bg_jy]
        out = ex[self.bg_jy + 1]
        out -= top
        out *= self.bg_fy
        out += top
        return out

    def store_shade(self, p, r_cs: np.ndarray, t_cs: np.ndarray, r_as: np.ndarray, box) -> np.ndarray:
        """Smooth shading of the store over ``box`` (its silhouette decides where it shows).

        Each pixel's ray meets the store's (infinite) cylinder; the radial normal there,
        tilted on the nose cone and replaced by the base normal behind the tail, is lit.
        """
        sc, lens = self.sc, self.lens
        x0, y0, x1, y1 = box
        xn = lens.map_x[y0 + 1 : y1 + 1, x0 + 1 : x1 + 1]
        yn = lens.map_y[y0 + 1 : y1 + 1, x0 + 1 : x1 + 1]
        rsc = r_cs.T
        o = -rsc @ t_cs
        dx = rsc[0, 0] * xn + rsc[0, 1] * yn + rsc[0, 2]
        dy = rsc[1, 0] * xn + rsc[1, 1] * yn + rsc[1, 2]
        dz = rsc[2, 0] * xn + rsc[2, 1] * yn + rsc[2, 2]
        a = dy * dy + dz * dz
        b = o[1] * dy + o[2] * dz
        c = o[1] ** 2 + o[2] ** 2 - sc.STORE_RADIUS ** 2
        tt = (-b - np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.maximum(a, 1e-12)
        px = o[0] + tt * dx
        py = o[1] + tt * dy
        pz = o[2] + tt * dz
        rho = np.maximum(np.sqrt(py * py + pz * pz), 1e-9)
        ny, nz = py / rho, pz / rho
        beta = math.atan2(sc.STORE_RADIUS - sc.STORE_TIP_RADIUS, sc.STORE_TIP_X - sc.STORE_NOSE_X)
        cone = px > sc.STORE_NOSE_X
        tail = px < sc.STORE_TAIL_X
        nx = np.where(cone, math.sin(beta), 0.0)
        ny = np.where(cone, math.cos(beta) * ny, ny)
        nz = np.where(cone, math.cos(beta) * nz, nz)
        nx = np.where(tail, -1.0, nx)
        ny = np.where(tail, 0.0, ny)
        nz = np.where(tail, 0.0, nz)
        # Light in the airframe, written out (no BLAS on per-pixel data): n_a = R_as n.
        ra = r_as
        sun = sc.sun_direction(p)
        lz = ra[2, 0] * nx + ra[2, 1] * ny + ra[2, 2] * nz
        sl = sun @ ra  # sun in store coordinates: n_a . sun = n . (R_as^T sun)
        direct = np.maximum(sl[0] * nx + sl[1] * ny + sl[2] * nz, 0.0)
        irr = p["sky_ambient"] * (1 - lz) / 2 + p["ground_ambient"] * (1 + lz) / 2 + p["sun_strength"] * direct
        return self.encode(p, sc.ALBEDO["store"] * irr).astype(_F32)

    def _front(self, name: str, r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        body = self.bodies[name]
        return body.vertices @ r.T + t, body.offsets + (body.normals @ r.T) @ t < 0

    def _face_polys(self, name: str, r: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
        """Pixel outlines of the front faces of a body (camera-from-body r, t)."""
        vc, front = self._front(name, r, t)
        return [project_polygon(self.lens, vc[f], self.planes)
                for i, f in enumerate(self.bodies[name].faces) if front[i]]

    def _silhouette(self, name: str, r: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Pixel outline of a convex body: the hull of its (clipped) front faces, projected."""
        vc, front = self._front(name, r, t)
        pl = self.planes
        if np.all(vc @ pl[:, :3].T >= pl[:, 3]):
            pts = [vc[:, :2] / vc[:, 2:3]]  # all in view: the hull of every vertex
        else:
            pts = []
            for i, f in enumerate(self.bodies[name].faces):
                if front[i]:
                    q = clip_to_frustum(vc[f], pl)
                    if len(q):
                        pts.append(q[:, :2] / q[:, 2:3])
        if not pts:
            return np.zeros((0, 2))
        hull = convex_hull(np.concatenate(pts))
        if len(hull) < 3:
            return np.zeros((0, 2))
        return outline_pixels(self.lens, hull)

    def _marker_jobs(self, p, poses: list[dict], state, n_sub: int) -> dict[str, list]:
        """Per body: (marker, box, sample rays, dark, bright) of every marker that may show."""
        sc, lens, w, h = self.sc, self.lens, self.lens.width, self.lens.height
        jobs: dict[str, list] = {b: [] for b in self.order}
        ang = np.linspace(0, 2 * np.pi, 33)[:-1]
        for m in self.markers:
            r_ab = state.rotation if m.body == "store" else np.eye(3)
            irr = float(sc.irradiance(p, (r_ab @ m.normal)[None, :])[0])
            dark, bright = self.encode(p, [sc.ALBEDO["marker_dark"] * irr, sc.ALBEDO["marker_bright"] * irr])
            rim = m.centre + m.radius * (np.cos(ang)[:, None] * m.u + np.sin(ang)[:, None] * m.v)
            outlines = []
            for kk in sorted({0, n_sub - 1}):  # the box spans the first and last sub-frame
                r, tv = poses[kk][m.body]
                if (r @ m.normal) @ (r @ m.centre + tv) >= 0:
                    break  # facing away
                rc = rim @ r.T + tv
                if (rc[:, 2] <= 0.05).any():
                    break
                outlines.append(lens.project(rc))
            else:
                box = polygon_bbox([np.concatenate(outlines)], w, h)
                if box is None:
                    continue
                x0, y0, x1, y1 = max(0, box[0] - 1), max(0, box[1] - 1), min(w, box[2] + 1), min(h, box[3] + 1)
                xn, yn = lens.rays(x0, y0, x1 - x0, y1 - y0, self.s)
                jobs[m.body].append((m, (x0, y0, x1, y1), xn, yn, _F32(dark), _F32(bright)))
        return jobs

    def render(self, p, t: float, exposure_s: float, subframes: int, shake: float, noise: float,
               frame_rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
        """Frame at time t: ``subframes`` renders over the exposure, averaged; light, noise, uint8."""
        sc, lens, S = self.sc, self.lens, self.s
        w, h = lens.width, lens.height
        n_sub = 1 if exposure_s <= 0 else int(subframes)
        times = [t] if n_sub == 1 else list(t + exposure_s * ((np.arange(n_sub) + 0.5) / n_sub - 0.5))
        # Per-frame draws in a fixed order: the flicker, then the noise field.
        flicker = 1.0 + sc.DISTRIBUTION["flicker_sigma"] * float(frame_rng.standard_normal())
        poses = [{b: sc.camera_from_body(p, tk, b, shake) for b in self.order} for tk in times]
        state = sc.store_state(p, t)
        r_ca, _ = sc.camera_from_airframe(p, t, shake)
        bg = self.background(p, r_ca)
        # Flat shades of the wing and the pylon's faces, lit at t (they do not turn).
        shades = {b: self.encode(p, sc.ALBEDO[b] * sc.irradiance(p, self.bodies[b].normals)) for b in ("wing", "pylon")}
        jobs = self._marker_jobs(p, poses, state, n_sub)
        store_sil = [self._silhouette("store", *pk["store"]) for pk in poses]
        store_box = polygon_bbox(store_sil, w, h)
        if store_box is not None:
            shade_field = self.store_shade(p, *sc.camera_from_body(p, t, "store", shake), state.rotation, store_box)

        acc = None
        for k, pk in enumerate(poses):
            # Outlines of every body at this sub-frame: (pixel polygons, flat shades or None, box).
            outl: dict[str, tuple[list[np.ndarray], list[float] | None, tuple | None]] = {}
            for b in self.order:
                if b == "store":
                    polys, wts = [store_sil[k]], None
                else:
                    polys = self._face_polys(b, *pk[b])
                    wts = list(shades[b][self._front(b, *pk[b])[1]])
                outl[b] = (polys, wts, polygon_bbox(polys, w, h))
            img = bg.copy() if n_sub > 1 else bg
            for bi, b in enumerate(self.order):
                polys, wts, box = outl[b]
                if box is not None and b == "store":
                    cov, _ = coverage(polys, None, box)
                    ox, oy = box[0] - store_box[0], box[1] - store_box[1]
                    shade = shade_field[oy : oy + box[3] - box[1], ox : ox + box[2] - box[0]]
                    _blend(img, box, cov.astype(_F32), shade)
                elif box is not None and len(polys) == 1:
                    cov, _ = coverage(polys, None, box)
                    _blend(img, box, cov.astype(_F32), _F32(wts[0]))
                elif box is not None:
                    cov, wsum = coverage(polys, wts, box)
                    x0, y0, x1, y1 = box
                    region = img[y0:y1, x0:x1]
                    region *= _F32(1) - cov.astype(_F32)
                    region += wsum.astype(_F32)
                later = [outl[lb] for lb in self.order[bi + 1 :]]
                for m, mbox, xn, yn, dark, bright in jobs[b]:
                    code = marker_samples(marker_homography(*pk[b], m.centre, m.u, m.v), xn, yn, m.radius, S)
                    front = [o[0] for o in later if o[2] is not None and _overlap(o[2], mbox)]
                    if front:
                        c, d = _occluded_pool(code, S, front, mbox)
                    else:
                        c, d = pool(code, S)
                    x0, y0, x1, y1 = mbox
                    region = img[y0:y1, x0:x1]
                    region *= _F32(1) - c
                    region += d * (dark - bright) + c * bright
            if acc is None:
                acc = img
            else:
                acc += img
        gain = self.gain(p, t) * flicker
        out = acc
        out *= self.light_field(p, t, gain * (1.0 / n_sub))
        sigma = p["noise_sigma_grey"] * noise
        if sigma > 0:
            out += _F32(sigma) * frame_rng.standard_normal((h, w), dtype=_F32)
        np.clip(out, 0, 255, out=out)
        np.rint(out, out=out)
        return out.astype(np.uint8), {"gain": gain, "noise": sigma}


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _occluded_pool(code: np.ndarray, s: int, fronts: list[list[np.ndarray]], box) -> tuple[np.ndarray, np.ndarray]:
    """Marker coverage and dark fraction per pixel, excluding what bodies drawn later hide.

    ``fronts``: the pixel outlines of each body drawn after the marker. Their exact
    coverage of every supersample square (the rasteriser on the s-times finer grid, whose
    sample (j, k) is centred at x = (j + 0.5) / s - 0.5) removes the hidden part of the
    sticker: c' = mean(inside (1 - occ)). Those bodies are then composited per pixel over
    the result, multiplying it by A = prod(1 - c_body); dividing c' by A makes the marker
    add exactly c' (M - under) to the final pixel, as the disjoint areas require.
    """
    x0, y0, x1, y1 = box
    sbox = (x0 * s, y0 * s, x1 * s, y1 * s)
    hs, ws = (y1 - y0) * s, (x1 - x0) * s
    free = np.ones((hs, ws))
    through = np.ones((y1 - y0, x1 - x0))
    for polys in fronts:
        fine = [(p + 0.5) * s - 0.5 for p in polys]
        cov, _ = coverage(fine, None, sbox)
        free *= 1.0 - cov
        through *= 1.0 - cov.reshape(y1 - y0, s, x1 - x0, s).mean(axis=(1, 3))
    m = np.uint32(s * s + 1)
    inside = (code > 0) * free
    dark = (code // m) * free
    inv = 1.0 / (s * s)
    c = inside.reshape(y1 - y0, s, x1 - x0, s).sum(axis=(1, 3)) * inv
    d = dark.reshape(y1 - y0, s, x1 - x0, s).sum(axis=(1, 3)) * inv
    ok = through > 1e-6
    scale = np.where(ok, 1.0 / np.where(ok, through, 1.0), 0.0)
    return np.clip(c * scale, 0, 1).astype(_F32), np.clip(d * scale, 0, 1).astype(_F32)


def _blend(img: np.ndarray, box, cov: np.ndarray, value) -> None:
    """img[box] += cov * (value - img[box]) (value a scalar or an array of the box's shape)."""
    x0, y0, x1, y1 = box
    region = img[y0:y1, x0:x1]
    d = value - region
    d *= cov
    region += d
