"""The shared body of the Harris and Shi-Tomasi detectors: cv2.goodFeaturesToTrackWithQuality.

goodFeaturesToTrack returns whole-pixel corners (local maxima of the corner response), in
OpenCV's convention, which is markerbench's: (x, y), origin at the centre of the top-left
pixel. The score is the corner response OpenCV returns with each corner (the minimal
eigenvalue of the structure tensor, or the Harris response) - an absolute value, so the
runner's F1-tuned threshold on it is meaningful across images.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from markerbench import Detections, Detector, Option

from ._common import as_gray_u8, border_mask


def gftt_options() -> dict[str, Option]:
    """Options common to both goodFeaturesToTrack detectors."""
    return {
        "max_corners": Option(
            1, "corners returned, strongest first (notebook: 1; patch mode uses only the top one)",
            type=int, low=1, high=1000, search=[1, 4, 16],
        ),
        "quality_level": Option(
            0.01,
            "OpenCV qualityLevel: corners weaker than this fraction of the image's best are dropped; "
            "relative, so it never drops the top corner and the accept/reject decision is left to the "
            "runner's tuned threshold on the score (notebook: 0.01)",
            type=float, low=1e-12, high=1.0, search=[1e-4, 1e-2, 0.1],
        ),
        "min_distance": Option(
            10.0, "minimum distance in px between returned corners (notebook: 10)",
            type=float, low=0.0, high=1000.0, search=[1, 3, 10],
        ),
        "block_size": Option(
            3,
            "side of the window summing the structure tensor; odd sizes are centred on the pixel, "
            "even ones (the notebook's 4) bias the corner by half a pixel (default 3: best RMSE and F1 "
            "in the plugin's sanity check, see README)",
            type=int, low=2, high=31, search=[3, 4, 5, 7],
        ),
        "gradient_size": Option(
            3, "Sobel aperture for the derivatives (OpenCV default 3)",
            type=int, choices=(1, 3, 5, 7), search=[3, 5],
        ),
        "border": Option(
            4,
            "ignore corners within this many px of the edge (notebook: 4, the generator's padding); "
            "shrinks on images too small for it",
            type=int, low=0, high=64, search=[0, 2, 3, 4],
        ),
    }


class GoodFeaturesDetector(Detector):
    """Base of ``harris`` and ``shi-tomasi``; subclasses set ``use_harris``."""

    use_harris: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._args = dict(
            maxCorners=int(c["max_corners"]), qualityLevel=float(c["quality_level"]),
            minDistance=float(c["min_distance"]), blockSize=int(c["block_size"]),
            gradientSize=int(c["gradient_size"]), useHarrisDetector=self.use_harris,
            k=float(c.get("k", 0.04)),
        )
        self._border = int(c["border"])

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        h, w = img.shape
        if h < 3 or w < 3:
            return Detections.empty()
        a = self._args
        corners, quality = cv2.goodFeaturesToTrackWithQuality(
            img, a["maxCorners"], a["qualityLevel"], a["minDistance"], border_mask(h, w, self._border),
            blockSize=a["blockSize"], gradientSize=a["gradientSize"],
            useHarrisDetector=a["useHarrisDetector"], k=a["k"],
        )
        if corners is None or len(corners) == 0:
            return Detections.empty()
        return Detections(corners.reshape(-1, 2).astype(np.float64), quality.reshape(-1).astype(np.float64))
