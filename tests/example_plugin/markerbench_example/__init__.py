"""Example third-party plugin: a saddle-point detector in plain numpy.

An X-corner is a saddle of the (smoothed) image: the determinant of the Hessian is
strongly negative there. We take the most negative determinant and refine it to
sub-pixel precision with a quadratic fit of its 3x3 neighbourhood.
"""

from __future__ import annotations

import numpy as np

from markerbench import Detections, Detector, Option, hookimpl

__version__ = "0.1.0"


def _smooth(image: np.ndarray, sigma: float) -> np.ndarray:
    r = max(1, int(round(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(image, r, mode="edge")
    rows = np.apply_along_axis(lambda v: np.convolve(v, k, "valid"), 1, pad)
    return np.apply_along_axis(lambda v: np.convolve(v, k, "valid"), 0, rows)


class HessianSaddle(Detector):
    name = "example-saddle"
    description = "most negative Hessian determinant of the smoothed image, quadratic sub-pixel fit"
    options = {"sigma": Option(1.5, "Gaussian smoothing in px", float, low=0.3, high=5.0)}
    position_tolerance_px = 0.5

    def detect(self, image: np.ndarray) -> Detections:
        if min(image.shape) < 5:
            return Detections.empty()
        g = _smooth(image.astype(np.float64) / 255.0, self.config["sigma"])
        gyy, gyx = np.gradient(np.gradient(g, axis=0), axis=(0, 1))
        gxx = np.gradient(np.gradient(g, axis=1), axis=1)
        det = -(gxx * gyy - gyx * gyx)
        inner = det[2:-2, 2:-2]
        y, x = np.unravel_index(int(np.argmax(inner)), inner.shape)
        y, x = y + 2, x + 2
        patch = det[y - 1 : y + 2, x - 1 : x + 2]
        dx = 0.5 * (patch[1, 2] - patch[1, 0]) / min(-1e-12, patch[1, 2] - 2 * patch[1, 1] + patch[1, 0])
        dy = 0.5 * (patch[2, 1] - patch[0, 1]) / min(-1e-12, patch[2, 1] - 2 * patch[1, 1] + patch[0, 1])
        return Detections.single(x - float(np.clip(dx, -1, 1)), y - float(np.clip(dy, -1, 1)), float(det[y, x]))


@hookimpl
def register_detectors() -> list[type]:
    return [HessianSaddle]
