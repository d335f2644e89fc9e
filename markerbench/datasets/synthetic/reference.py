"""A slow, obviously-correct supersampled render: the yardstick for the fast renderer.

Each pixel is the mean of ``ss x ss`` point samples spread evenly over its square,
i.e. a camera integrating light over the pixel with a box filter.
"""

from __future__ import annotations

import numpy as np

from markerbench.datasets.synthetic.geometry import MarkerParams, region_colour


def render_reference(params: MarkerParams, shape: tuple[int, int], ss: int = 16) -> np.ndarray:
    """Render a batch with ``ss x ss`` supersampling; returns (B, H, W) float64 grey levels."""
    h, w = shape
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    # Sample positions (H*ss, W*ss) in pixel coordinates (centre of top-left pixel = 0).
    ys = (np.arange(h)[:, None] + offs[None, :]).reshape(-1)
    xs = (np.arange(w)[:, None] + offs[None, :]).reshape(-1)
    m = params.inverse_affine()
    out = np.empty((len(params), h, w))
    for b in range(len(params)):  # one marker at a time keeps memory small
        dx = xs[None, :] - params.x[b]
        dy = ys[:, None] - params.y[b]
        qx = m[b, 0, 0] * dx + m[b, 0, 1] * dy
        qy = m[b, 1, 0] * dx + m[b, 1, 1] * dy
        col = region_colour(qx[None], qy[None], params[b : b + 1])[0]
        out[b] = col.reshape(h, ss, w, ss).mean(axis=(1, 3))
    return out
