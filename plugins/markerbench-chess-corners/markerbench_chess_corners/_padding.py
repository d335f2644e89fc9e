"""Border padding: pad so the library can place a peak near the border, then map back.

The library searches peaks only ``ring + NMS + refiner`` px (9 for the defaults) inside
the image, so a marker near the edge of a 24x24 patch is never found without padding.
"""

from __future__ import annotations

import numpy as np


def pad_images(images: np.ndarray, pad: int, mode: str) -> np.ndarray:
    """Pad the last two axes of (H, W) or (B, H, W) uint8 ``images`` by ``pad`` px.

    Always returns a new C-contiguous array, so the caller's images are never touched.
    """
    if pad <= 0:
        return np.array(images, dtype=np.uint8, order="C", copy=True)
    widths = [(0, 0)] * (images.ndim - 2) + [(pad, pad), (pad, pad)]
    return np.pad(images, widths, mode=mode)


def unpad(xy: np.ndarray, score: np.ndarray, pad: int, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Shift (N, 2) padded-image points back by ``pad``; drop those outside the (H, W) image.

    A point is inside when it lies on one of the image's pixels: -0.5 <= x <= W - 0.5 and
    -0.5 <= y <= H - 0.5 (pixel centres at integers). Returns the kept points and their
    (N,) scores, in their original order.
    """
    h, w = shape
    xy = xy - float(pad)
    inside = (xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5)
    return xy[inside], score[inside]
