"""Helpers shared by the OpenCV detectors: input checks, masks, the patch centre."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def as_gray_u8(image: np.ndarray, owner: str) -> np.ndarray:
    """``image`` as a C-contiguous 2-D uint8 array; ValueError naming ``owner`` otherwise."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"{owner}: expected a 2-D grayscale image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"{owner}: expected a uint8 image, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr)


def patch_centre(shape: tuple[int, ...]) -> np.ndarray:
    """The geometric centre ((w-1)/2, (h-1)/2) of an image, in markerbench's (x, y) convention."""
    h, w = shape[:2]
    return np.array([(w - 1) / 2.0, (h - 1) / 2.0])


@lru_cache(maxsize=64)
def border_mask(h: int, w: int, border: int) -> np.ndarray | None:
    """A uint8 mask that is 255 except within ``border`` pixels of the edge (None: no mask).

    The border shrinks on images too small for it, so there is always an inside.
    """
    b = min(int(border), (min(h, w) - 1) // 2)
    if b <= 0:
        return None
    mask = np.zeros((h, w), np.uint8)
    mask[b : h - b, b : w - b] = 255
    mask.setflags(write=False)
    return mask


def subpix_window(h: int, w: int, half: int) -> int:
    """The largest half-window <= ``half`` that cv2.cornerSubPix accepts on an h x w image.

    cornerSubPix asserts ``cols >= 2*win + 5`` and ``rows >= 2*win + 5``; 0 means too small.
    """
    return max(0, min(int(half), (min(h, w) - 5) // 2))
