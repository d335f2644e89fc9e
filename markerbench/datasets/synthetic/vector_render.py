"""A second Secchi-disk renderer, written independently of ``render.py``: matplotlib's Agg rasteriser.

It exists to test detectors, not to replace the exact renderer: a detector that learned
markers should not care which of the two drew them, while one that learned the exact
renderer's quirks will. It shares only ``MarkerParams`` (the parameter container) with
``render.py``; no pixel-coverage code.

Geometry, from ``MarkerParams``' documented meaning: a point q of the unit disc maps to
the image at ``p = centre + A q`` with ``A = R(r2) @ diag(sx, sy) @ R(r1)``; the quadrants
with ``qx * qy > 0`` are dark, the others bright, outside the disc is background.
Coordinates follow DESIGN.md: (x, y) in pixels, origin at the CENTRE of the top-left
pixel, so output pixel (row i, column j) is the square [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5].

How:

* The disc is a regular polygon of ``4 * arc_vertices`` vertices whose radius is set so
  that its area is exactly pi (the inscribed polygon would lose area); the dark pair of
  quadrants is two wedges of that polygon. Both are mapped to the image by A, then to
  Agg's device space of an ``s``-times supersampled canvas: device x = s (x + 1/2),
  matplotlib's display y (up from the bottom) = s (H - y - 1/2). Agg device pixel (row u
  from the top, column v) covers display [v, v + 1] x [sH - u - 1, sH - u]; snapping and
  path simplification are turned off so no vertex is moved.
* Each path is filled alone on a transparent canvas: Agg's anti-aliasing gives the exact
  covered area of every device pixel (vertices on a 1/256 px grid, coverage in 1/256
  steps), read from the alpha channel. Box-averaging s x s device pixels gives each
  output pixel's coverage ``E`` of the ellipse and ``D`` of the dark wedges, and the grey
  level is ``bg + (bright - bg) E + (dark - bright) D`` in float. Coverage layers rather
  than painting the regions in their colours, because Agg's colour buffer is 8-bit (the
  grey levels are real numbers) and painting adjacent regions over each other leaves
  seams on their shared edges.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import RendererAgg
from matplotlib.path import Path
from matplotlib.transforms import IdentityTransform

from markerbench.datasets.synthetic.geometry import MarkerParams

SUPERSAMPLE = 4
ARC_VERTICES = 128  # per quadrant: a chord sags r (pi / 512)^2 / 2, under 1e-3 px at r = 30 px
_WHITE = (1.0, 1.0, 1.0, 1.0)


def forward_affine(params: MarkerParams) -> np.ndarray:
    """(B, 2, 2) matrices ``A = R(r2) @ diag(sx, sy) @ R(r1)`` taking disc coordinates to ``p - centre``."""
    c1, s1 = np.cos(params.r1), np.sin(params.r1)
    c2, s2 = np.cos(params.r2), np.sin(params.r2)
    rot1 = np.stack([np.stack([c1, -s1], -1), np.stack([s1, c1], -1)], -2)
    rot2 = np.stack([np.stack([c2, -s2], -1), np.stack([s2, c2], -1)], -2)
    scale = np.zeros((len(params), 2, 2))
    scale[:, 0, 0] = params.sx
    scale[:, 1, 1] = params.sy
    return rot2 @ scale @ rot1


def disc_polygon(arc_vertices: int = ARC_VERTICES) -> np.ndarray:
    """(4 * arc_vertices, 2) vertices of a regular polygon of area pi, the first on the +x axis.

    Vertex k is at angle ``k * pi / (2 arc_vertices)``, so vertices ``k * arc_vertices``
    lie on the quadrant lines and each quadrant's wedge is a run of the polygon.
    """
    n = 4 * arc_vertices
    # Area of a regular n-gon of circumradius rho: n/2 rho^2 sin(2 pi / n); set it to pi.
    rho = np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
    t = np.arange(n) * (2 * np.pi / n)
    return rho * np.column_stack([np.cos(t), np.sin(t)])


def _closed(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and codes of one closed subpath (the CLOSEPOLY vertex is ignored by Agg)."""
    verts = np.vstack([vertices, vertices[:1]])
    codes = np.full(len(verts), Path.LINETO, dtype=Path.code_type)
    codes[0] = Path.MOVETO
    codes[-1] = Path.CLOSEPOLY
    return verts, codes


class _Canvas:
    """One reusable Agg canvas of (s H) x (s W) device pixels for coverage masks."""

    def __init__(self, shape: tuple[int, int], supersample: int) -> None:
        self.h, self.w = shape
        self.s = supersample
        self.renderer = RendererAgg(self.w * supersample, self.h * supersample, 72)
        self.gc = self.renderer.new_gc()
        self.gc.set_antialiased(True)
        self.gc.set_snap(False)  # snapping would move vertices to pixel centres
        self.gc.set_linewidth(0.0)  # fill only: a stroke would widen the region
        self.identity = IdentityTransform()

    def to_display(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) image points (DESIGN convention) -> matplotlib display coordinates of the canvas."""
        s = self.s
        return np.column_stack([s * (xy[:, 0] + 0.5), s * (self.h - 0.5 - xy[:, 1])])

    def coverage(self, subpaths: list[np.ndarray]) -> np.ndarray:
        """(H, W) float64 share of each output pixel covered by the union of the given polygons.

        ``subpaths`` are (N_k, 2) polygons in image coordinates, filled with the non-zero
        rule; they must not overlap (their coverages would not add up otherwise).
        """
        parts = [_closed(self.to_display(p)) for p in subpaths]
        path = Path(np.vstack([v for v, _ in parts]), np.concatenate([c for _, c in parts]))
        path.should_simplify = False  # would drop vertices closer than 1/9 px to a line
        self.renderer.clear()  # transparent: alpha is then exactly Agg's coverage
        self.renderer.draw_path(self.gc, path, self.identity, _WHITE)
        alpha = np.asarray(self.renderer.buffer_rgba())[:, :, 3]
        s = self.s
        return alpha.reshape(self.h, s, self.w, s).mean(axis=(1, 3), dtype=np.float64) / 255.0


def render_vector_batch(
    params: MarkerParams,
    shape: tuple[int, int] = (24, 24),
    supersample: int = SUPERSAMPLE,
    arc_vertices: int = ARC_VERTICES,
) -> np.ndarray:
    """Render a batch of markers with Agg; returns (B, H, W) float32 grey levels, not rounded.

    Args:
        params: B markers; centres in pixel-centre coordinates (see module docstring).
        shape: (H, W) of every patch.
        supersample: device pixels per output pixel along each axis (box-downsampled).
        arc_vertices: polygon vertices per quadrant of the disc.

    Returns:
        Grey levels 0-255 as float32 (add noise, then round).
    """
    h, w = shape
    out = np.empty((len(params), h, w), dtype=np.float32)
    if len(params) == 0:
        return out
    canvas = _Canvas(shape, supersample)
    disc = disc_polygon(arc_vertices)
    origin = np.zeros((1, 2))
    k = arc_vertices
    wedges = [np.vstack([origin, disc[0 : k + 1]]),  # qx > 0, qy > 0
              np.vstack([origin, disc[2 * k : 3 * k + 1]])]  # qx < 0, qy < 0
    affine = forward_affine(params)
    centre = np.column_stack([params.x, params.y])
    for b in range(len(params)):
        a, c = affine[b], centre[b]
        ellipse = canvas.coverage([disc @ a.T + c])
        dark = canvas.coverage([wg @ a.T + c for wg in wedges])
        bg, dk, br = params.background[b], params.dark[b], params.bright[b]
        out[b] = bg + (br - bg) * ellipse + (dk - br) * dark
    return out
