"""Synthetic whole frames with Secchi markers at exactly known sub-pixel centres.

For the whole-frame detectors' tests, the export's accuracy figures and the throughput
benchmark (numpy + markerbench's exact box-filter renderer; no torch).

Every marker is rendered into the full frame by ``markerbench.datasets.synthetic.render_batch``
twice, over a background of 0 and of 255: the difference is the marker's exact pixel
coverage, so it is composited exactly over any background (a constant grey or a crop of
one of the negative photos). Markers do not overlap and their centres keep
``margin`` px from the frame border, so each is seen whole by the 24x24 windows around it.
Colours follow the easy generator (dark U(0, 90), bright = dark + U(60, 165)); the
semi-axes are drawn from ``radius`` (a 24x24 window must be able to see the X-corner
and part of the disc around it, as in the training patches).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch


def place_markers(rng: np.random.Generator, shape: tuple[int, int], n: int, radius: tuple[float, float],
                  margin: float = 12.0, tries: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` non-overlapping (centre, max semi-axis) pairs; returns (k, 2) centres, (k,) radii."""
    h, w = shape
    centres: list[tuple[float, float]] = []
    radii: list[float] = []
    for _ in range(tries):
        if len(centres) == n:
            break
        r = float(rng.uniform(*radius))
        lo = margin
        if w - 1 - 2 * lo <= 0 or h - 1 - 2 * lo <= 0:
            break
        c = (float(rng.uniform(lo, w - 1 - lo)), float(rng.uniform(lo, h - 1 - lo)))
        if all(np.hypot(c[0] - p[0], c[1] - p[1]) > r + q + 4.0 for p, q in zip(centres, radii)):
            centres.append(c)
            radii.append(r)
    return np.array(centres, dtype=np.float64).reshape(-1, 2), np.array(radii, dtype=np.float64)


def render_markers(params: MarkerParams, background: np.ndarray) -> np.ndarray:
    """Composite the markers exactly over a float ``background`` (H, W); returns float64 grey."""
    shape = background.shape
    out = background.astype(np.float64).copy()
    if len(params) == 0:
        return out
    p0 = replace(params, background=np.zeros(len(params)))
    p1 = replace(params, background=np.full(len(params), 255.0))
    on0 = render_batch(p0, shape).astype(np.float64)  # premultiplied marker over black
    on1 = render_batch(p1, shape).astype(np.float64)
    for a, b in zip(on0, on1):
        uncovered = (b - a) / 255.0  # 1 - coverage of this marker's disc
        out = a + uncovered * out
    return out


def random_frame(rng: np.random.Generator, shape: tuple[int, int] = (120, 160), n: int = 4,
                 radius: tuple[float, float] = (9.0, 16.0), background: str = "flat", noise: float = 0.0,
                 margin: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """One uint8 frame with up to ``n`` markers; returns (image (H, W), centres (k, 2)).

    ``background``: "flat" (one grey, dark + U(0, 60) of the first marker's dark, as the
    easy generator) or "photo" (a crop of a negative photo, tiled if the frame is larger).
    ``noise``: Gaussian noise sigma in grey levels, added before rounding.
    """
    centres, radii = place_markers(rng, shape, n, radius, margin)
    k = len(centres)
    ratio = rng.uniform(0.75, 1.0, k)
    swap = rng.random(k) < 0.5
    sx = np.where(swap, radii * ratio, radii)
    sy = np.where(swap, radii, radii * ratio)
    dark = rng.uniform(0.0, 90.0, k)
    bright = dark + rng.uniform(60.0, 165.0, k)
    params = MarkerParams(x=centres[:, 0], y=centres[:, 1], sx=sx, sy=sy, r1=rng.uniform(0, np.pi, k),
                          r2=rng.uniform(0, np.pi, k), dark=dark, bright=bright, background=np.zeros(k))
    h, w = shape
    if background == "photo":
        from markerbench.datasets.synthetic.negatives import photo_sources

        src = photo_sources()[int(rng.integers(len(photo_sources())))]
        reps = (-(-h // src.shape[0]), -(-w // src.shape[1]))
        big = np.tile(src, reps)
        y0 = int(rng.integers(big.shape[0] - h + 1))
        x0 = int(rng.integers(big.shape[1] - w + 1))
        bg = big[y0 : y0 + h, x0 : x0 + w].astype(np.float64)
    elif background == "flat":
        base = float(dark[0]) if k else 60.0
        bg = np.full(shape, base + rng.uniform(0.0, 60.0))
    else:
        raise ValueError(f"background must be 'flat' or 'photo', got {background!r}")
    img = render_markers(params, bg)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), centres
