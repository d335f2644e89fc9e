"""The detector body shared by every refiner: validate, pad, call the library, map back."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from markerbench import Detections, Detector, UsageError

from ._library import auto_pad, guarded_detect, make_detector, min_side
from ._padding import pad_images, unpad


def as_gray_u8(image: np.ndarray, owner: str) -> np.ndarray:
    """``image`` as a 2-D uint8 array; ValueError naming ``owner`` otherwise."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"{owner}: expected a 2-D grayscale image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"{owner}: expected a uint8 image, got dtype {arr.dtype}")
    return arr


class ChessCornersDetector(Detector):
    """chess-corners' ChESS detector with the refiner named by ``refiner``; subclasses set it.

    Every candidate the library returns is a detection (frame mode), the strongest first;
    in patch mode the runner keeps the top-scoring one. Score = the raw ChESS response
    (grey levels, higher = more corner-like). Images are padded by ``pad`` px (``pad_mode``)
    so corners near the border can be found; candidates that land in the padding are dropped.
    Points are (x, y) float64, origin at the centre of the top-left pixel, as the library's.
    """

    #: The library's name of the refiner (``ChessRefiner.<refiner>()``).
    refiner: ClassVar[str] = ""
    modes = frozenset({"patch", "frame"})

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self.pad = auto_pad(self.refiner, c) if c["pad"] < 0 else int(c["pad"])
        self.min_side = min_side(c)
        self._pad_mode = str(c["pad_mode"])
        try:
            self._lib = make_detector(self.refiner, c)
        except ValueError as exc:  # chess_corners.ConfigError is a ValueError
            raise UsageError(f"{self.name}: chess-corners rejected the options: {exc}") from None

    def _run(self, padded: np.ndarray, shape: tuple[int, int]) -> Detections:
        xy, score = guarded_detect(self._lib, padded)
        xy, score = unpad(xy, score, self.pad, shape)
        return Detections(xy, score)

    def detect(self, image: np.ndarray) -> Detections:
        """Candidates in one (H, W) uint8 image: (N, 2) xy and (N,) ChESS response, strongest first."""
        img = as_gray_u8(image, self.name)
        if min(img.shape) < self.min_side:  # no pixel's ring fits; the library may panic
            return Detections.empty()
        return self._run(pad_images(img, self.pad, self._pad_mode), img.shape)

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        """Candidates per image of a (B, H, W) uint8 batch (or a list of (H, W) images).

        A (B, H, W) array is padded in one call (per-image np.pad costs about as much as
        the library's detection of a 24x24 patch); the library itself has no batch call.
        """
        arr = images if isinstance(images, np.ndarray) else None
        if arr is None or arr.ndim != 3 or arr.dtype != np.uint8 or min(arr.shape[1:]) < self.min_side:
            return [self.detect(im) for im in images]
        shape = (int(arr.shape[1]), int(arr.shape[2]))
        return [self._run(p, shape) for p in pad_images(arr, self.pad, self._pad_mode)]
