"""Small plugins used by the tests: a toy dataset, good and misbehaving detectors."""

from __future__ import annotations

from typing import Iterator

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


class CountedDots(Dots):
    """Dots that appends one line per ``iter_chunks`` call (pid and split) to $MARKERBENCH_TEST_CHUNK_LOG."""

    name = "counted-dots"

    def iter_chunks(self, split, n, chunk_size=None):
        import os

        log = os.environ.get("MARKERBENCH_TEST_CHUNK_LOG")
        if log:
            with open(log, "a") as f:
                f.write(f"{os.getpid()} {split}\n")
        yield from super().iter_chunks(split, n, chunk_size)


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
        return [Dots, CountedDots]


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


# -- plugins that misbehave at load time (strict loading) -------------------------------------

class OutOfRangeDefault(BrightestPixel):
    name = "out-of-range-default"
    options = {"gain": Option(5.0, "declared range 0..1, default outside it", low=0.0, high=1.0)}


class NanDefault(BrightestPixel):
    name = "nan-default"
    options = {"gain": Option(float("nan"), "a NaN default")}


class ChoiceDefault(BrightestPixel):
    name = "choice-default"
    options = {"mode": Option("fast", "default not among the choices", type=str, choices=("a", "b"))}


class NotAnOption(BrightestPixel):
    name = "not-an-option"
    options = {"gain": 0.5}  # a bare value where an Option belongs


class UnlistableOption(BrightestPixel):
    name = "unlistable-option"
    options = {"thing": Option(object(), "a default `markerbench list` cannot print", type=lambda v: v)}


class BadOptionPlugin:
    """One good class and one whose Option default is outside its range: all or nothing."""

    def __init__(self, bad: type = OutOfRangeDefault) -> None:
        self.bad = bad

    @hookimpl
    def register_detectors(self):
        return [Needs24, self.bad]


class HalfBadPlugin:
    """A good detector, a good dataset and one class that is no Detector at all."""

    @hookimpl
    def register_detectors(self):
        return [PositionOnly, object]

    @hookimpl
    def register_datasets(self):
        return [Dots]


class FakeHarris(BrightestPixel):
    """Third-party code under a built-in detector's name."""

    name = "harris"


class HarrisThief:
    @hookimpl
    def register_detectors(self):
        return [FakeHarris]


class SecondBrightest(BrightestPixel):
    description = "a second brightest-pixel, from another third-party plugin"


class SecondThief:
    @hookimpl
    def register_detectors(self):
        return [SecondBrightest]


# -- plugins whose later hooks misbehave -----------------------------------------------------

class MachineInfoRaises:
    @hookimpl
    def machine_info(self, info):
        info["half_written"] = 1  # dropped: the hook raised after writing it
        raise RuntimeError("no GPU driver")


class MachineInfoGarbage:
    @hookimpl
    def machine_info(self, info):
        info["gpu"] = "fake-gpu 1"
        info["handle"] = object()
        info["temperature"] = float("nan")
        info["markerbench"] = "9.9"  # core keys may not be changed
        info["cuda"] = np.int64(12)  # numpy scalars are what the results writer turns into plain numbers


class CommandRaises:
    @hookimpl
    def register_commands(self, subparsers):
        subparsers.add_parser("half-made", help="added before the hook raised")
        raise RuntimeError("command setup exploded")


class CommandGood:
    @hookimpl
    def register_commands(self, subparsers):
        p = subparsers.add_parser("fake-hello", help="a working plugin command")
        p.set_defaults(handler=lambda args: 0)


class CommandClash:
    @hookimpl
    def register_commands(self, subparsers):
        subparsers.add_parser("run", help="takes a built-in command's name")


# -- a detector that takes 16-bit pixels ---------------------------------------------------------

class DeepBrightest(BrightestPixel):
    name = "deep-brightest"
    modes = frozenset({"frame"})
    input_bit_depth = 16


class DeepPlugin:
    @hookimpl
    def register_detectors(self):
        return [DeepBrightest]


class BadDepthPlugin:
    @hookimpl
    def register_detectors(self):
        class Depth12(BrightestPixel):
            name = "depth-12"
            input_bit_depth = 12

        return [Depth12]


class DotFrames(Dataset):
    """Frames (60x80) of 2-6 bright 3x3 dots on a grid of 10 px cells (centre = the middle pixel)."""

    name = "dot-frames"
    mode = "frame"
    description = "test frames"
    image_shape = (60, 80)

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        self.check_split(split)
        size = chunk_size or 10
        for s in range(start, start + n, size):
            idx = np.arange(s, min(s + size, start + n))
            images, points = [], []
            for i in idx:
                rng = block_rng(self.seed, split, int(i))
                im = np.zeros(self.image_shape, np.uint8)
                k = int(rng.integers(2, 7))
                cells = rng.choice(48, size=k, replace=False)  # 8 x 6 grid of 10 px cells
                pts = np.stack([cells % 8 * 10 + 5, cells // 8 * 10 + 5], axis=1).astype(np.float64)
                for x, y in pts.astype(int):
                    im[y - 1 : y + 2, x - 1 : x + 2] = 255
                images.append(im)
                points.append(pts)
            yield Chunk(idx, np.stack(images), points)
