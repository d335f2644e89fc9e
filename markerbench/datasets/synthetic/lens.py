"""OpenCV's lens distortion model, both ways (the store-separation scene and its renderer share it)."""

from __future__ import annotations

import numpy as np


def distort(x: np.ndarray, y: np.ndarray, k: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted coordinates -> pixel coordinates (OpenCV's model)."""
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]


def undistort_pixels(u: np.ndarray, v: np.ndarray, k: np.ndarray, dist: np.ndarray,
                     iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates -> normalised undistorted ray coordinates, by Newton's method."""
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    xt = (np.asarray(u, np.float64) - k[0, 2]) / k[0, 0]
    yt = (np.asarray(v, np.float64) - k[1, 2]) / k[1, 1]
    x, y = xt.copy(), yt.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d rad / d r2
        fx = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xt
        fy = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yt
        jxx = rad + 2 * x * x * dr + 2 * p1 * y + 6 * p2 * x
        jyy = rad + 2 * y * y * dr + 6 * p1 * y + 2 * p2 * x
        jxy = 2 * x * y * dr + 2 * p1 * x + 2 * p2 * y
        det = jxx * jyy - jxy * jxy
        x = x - (jyy * fx - jxy * fy) / det
        y = y - (jxx * fy - jxy * fx) / det
    return x, y
