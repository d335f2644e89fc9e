"""Secchi-disk geometry shared by the fast renderer and the supersampled reference.

A marker is the unit disc cut into four quadrants by its x and y axes, mapped to the
image by ``p = centre + R(r2) @ S(sx, sy) @ R(r1) @ q`` (the authors' translate ·
rotate · scale · rotate). The disc becomes an ellipse and the quadrant lines are
sheared, as on a tilted or curved surface. Quadrants with ``qx * qy > 0`` are dark.
The centre is in markerbench's convention: (x, y), origin at the centre of the
top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass
class MarkerParams:
    """Per-marker parameters of a batch; every field is a (B,) float64 array.

    Attributes:
        x, y: centre in pixels (DESIGN convention).
        sx, sy: semi-axes of the disc before the second rotation, in pixels.
        r1, r2: the inner and outer rotation, radians.
        dark, bright, background: grey levels (0-255, float) of the regions.
    """

    x: np.ndarray
    y: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    dark: np.ndarray
    bright: np.ndarray
    background: np.ndarray

    def __post_init__(self) -> None:
        for f in fields(self):
            setattr(self, f.name, np.atleast_1d(np.asarray(getattr(self, f.name), dtype=np.float64)))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def __getitem__(self, idx: slice | np.ndarray) -> "MarkerParams":
        return MarkerParams(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def inverse_affine(self) -> np.ndarray:
        """(B, 2, 2) matrices taking ``p - centre`` to disc coordinates q."""
        c1, s1 = np.cos(self.r1), np.sin(self.r1)
        c2, s2 = np.cos(self.r2), np.sin(self.r2)
        # R(-r1) @ S^-1 @ R(-r2)
        rm2 = np.stack([np.stack([c2, s2], -1), np.stack([-s2, c2], -1)], -2)
        rm1 = np.stack([np.stack([c1, s1], -1), np.stack([-s1, c1], -1)], -2)
        sinv = np.zeros((len(self), 2, 2))
        sinv[:, 0, 0] = 1.0 / self.sx
        sinv[:, 1, 1] = 1.0 / self.sy
        return rm1 @ sinv @ rm2


def region_colour(qx: np.ndarray, qy: np.ndarray, params: MarkerParams) -> np.ndarray:
    """Grey level at disc coordinates (qx, qy), broadcasting params over leading axis 0."""
    shape = (-1,) + (1,) * (qx.ndim - 1)
    dark = params.dark.reshape(shape)
    bright = params.bright.reshape(shape)
    bg = params.background.reshape(shape)
    inside = qx * qx + qy * qy <= 1.0
    quad = np.where(qx * qy > 0, dark, bright)
    return np.where(inside, quad, bg)
