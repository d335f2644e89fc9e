"""Marker-free negatives: random crops of real photos, and constant images.

The photos are 8-bit grey PNGs in ``datasets/negatives/`` (see its SOURCE.md), decoded
once per process. Each is offered at two scales, 1x and 0.5x (the 0.5x one is the
exact mean of 2x2 blocks, computed here in float so it is the same on every machine).
A crop's top-left corner is uniform over every valid position of every scaled photo,
so larger photos give proportionally more crops.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from markerbench.errors import DatasetError
from markerbench.paths import data_dir

PHOTOS = ("board.png", "building.png", "fruits.png", "home.png", "left.png", "rubberwhale1.png",
          "sudoku.png", "text_defocus.png")
SCALES = (1.0, 0.5)
SUBDIR = "negatives"


def photo_paths() -> list[Path]:
    folder = data_dir() / SUBDIR
    return [folder / name for name in PHOTOS]


def photo_checksums() -> dict[str, str]:
    """sha256 of every photo file, for manifests."""
    return {p.name: hashlib.sha256(_read_bytes(p)).hexdigest() for p in photo_paths()}


@lru_cache(maxsize=1)
def photo_sources() -> tuple[np.ndarray, ...]:
    """The scaled photos as float32 arrays, in source-index order (decoded once per process)."""
    import cv2

    images = []
    for path in photo_paths():
        raw = np.frombuffer(_read_bytes(path), dtype=np.uint8)
        img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2 or img.dtype != np.uint8:
            raise DatasetError(f"negative photo {path} is not an 8-bit grey PNG (re-copy it from the repository)")
        full = img.astype(np.float32)
        images.append(full)
        h2, w2 = full.shape[0] // 2 * 2, full.shape[1] // 2 * 2
        f = full[:h2, :w2]
        images.append((f[0::2, 0::2] + f[1::2, 0::2] + f[0::2, 1::2] + f[1::2, 1::2]) * np.float32(0.25))
    return tuple(images)


def crop_photos(rng: np.random.Generator, n: int, shape: tuple[int, int] = (24, 24)) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random crops; returns (n, H, W) float32 grey levels and (n,) int64 source index.

    The source index is ``2 * photo + scale`` (photo in ``PHOTOS`` order, scale 0 = 1x,
    1 = 0.5x).
    """
    images = photo_sources()
    h, w = shape
    counts = np.array([(im.shape[0] - h + 1) * (im.shape[1] - w + 1) for im in images], dtype=np.int64)
    pos = rng.integers(0, counts.sum(), n)  # one draw picks photo, scale and corner together
    edges = np.cumsum(counts)
    src = np.searchsorted(edges, pos, side="right")
    local = pos - np.concatenate([[0], edges[:-1]])[src]
    out = np.empty((n, h, w), dtype=np.float32)
    for k in np.unique(src):
        sel = np.flatnonzero(src == k)
        im = images[k]
        cols = im.shape[1] - w + 1
        y0, x0 = np.divmod(local[sel], cols)
        win = np.lib.stride_tricks.sliding_window_view(im, shape)
        out[sel] = win[y0, x0]
    return out, src


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DatasetError(f"negative photo {path} could not be read: {exc.strerror or exc}") from None
