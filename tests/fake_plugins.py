"""Small plugins used by the tests: a toy dataset, good and misbehaving detectors."""

from __future__ import annotations

import numpy as np

from markerbench import Chunk, Dataset, Detections, Detector, Option, hookimpl
from markerbench.dataset import block_rng


class Dots(Dataset):
    """16x16 patches: positives have one bright pixel on dark noise, negatives none."""

    name = "dots"
    version = "1"
    description = "toy dataset for tests"

    def iter_chunks(self, split, n, chunk_size=None):
        self.check_split(split)
        chunk_size = chunk_size or 64
        for start in range(0, n, chunk_size):
            idx = np.arange(start, min(n, start + chunk_size))
            images = np.empty((len(idx), 16, 16), np.uint8)
            points = []
            for j, i in enumerate(idx):
                rng = block_rng(self.seed, split, int(i))
                images[j] = rng.integers(0, 40, (16, 16))
                if i % 2 == 0:
                    x, y = rng.integers(2, 14, 2)
                    images[j, y, x] = 250
                    points.append(np.array([[float(x), float(y)]]))
                else:
                    points.append(np.zeros((0, 2)))
            yield Chunk(index=idx, images=images, points=points, meta={"i": idx.astype(float)})


class BrightestPixel(Detector):
    name = "brightest-pixel"
    description = "argmax of the image; score = its value"
    options = {"offset": Option(0.0, "added to x and y (to test coordinate checks)")}

    def detect(self, image):
        if image.size == 0:
            return Detections.empty()
        y, x = np.unravel_index(int(np.argmax(image)), image.shape)
        off = self.config["offset"]
        return Detections.single(x + off, y + off, float(image[y, x]))


class Crashes(Detector):
    name = "crashes"
    description = "raises on every image"

    def detect(self, image):
        raise RuntimeError("boom from crashes")


class NanOut(Detector):
    name = "nan-out"
    description = "returns NaN coordinates"

    def detect(self, image):
        return Detections.single(float("nan"), 1.0, 1.0)


class WrongCount(Detector):
    name = "wrong-count"
    description = "detect_batch drops an image"

    def detect(self, image):
        return Detections.empty()

    def detect_batch(self, images):
        return [Detections.empty()] * (len(images) - 1)


class PositionOnly(BrightestPixel):
    name = "position-only"
    description = "brightest pixel with a constant score"
    constant_score = True

    def detect(self, image):
        d = super().detect(image)
        return Detections(d.xy, np.ones(len(d)))



class GoodPlugin:
    @hookimpl
    def register_detectors(self):
        return [BrightestPixel, Crashes, NanOut, WrongCount, PositionOnly]

    @hookimpl
    def register_datasets(self):
        return [Dots]


class DuplicatePlugin:
    """Registers a name GoodPlugin already has."""

    @hookimpl
    def register_detectors(self):
        class Again(BrightestPixel):
            pass

        return [Again]


class RaisingHookPlugin:
    @hookimpl
    def register_detectors(self):
        raise ValueError("hook exploded")


class BadNamePlugin:
    @hookimpl
    def register_detectors(self):
        class Bad(BrightestPixel):
            name = "Bad_Name"

        return [Bad]



class Needs24(BrightestPixel):
    """A fixed-size patch model: only 24x24 images."""

    name = "needs-24"
    input_shape = (24, 24)


class Only24Plugin:
    @hookimpl
    def register_detectors(self):
        return [Needs24]
