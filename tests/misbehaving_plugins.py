"""Detectors that misbehave the ways third-party code does, for the isolation tests.

Each breaks one rule: hangs, leaks memory, raises a BaseException that is not an
Exception (what a Rust extension's panic is), calls ``sys.exit`` or ``os._exit``, crashes
in native code, writes into its input, returns malformed Detections. ``steady`` is the
good detector beside them and ``probe`` a good one that fails loudly if it is ever given
an image another detector wrote into.

Registered in-process through ``build_registry(extra_plugins=[MisbehavingPlugin()])``,
or as an installed plugin through the module-level hooks (entry point
``misbehaving = misbehaving_plugins``, with ``fake_plugins``' ``dots`` dataset).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from fake_plugins import BrightestPixel, Dots
from markerbench import Detections, Detector, Option, hookimpl

#: The value ``mutates`` writes over every image it is given.
MUTATION = 77
#: Where ``hangs`` notes that it has started (a file path), for tests that interrupt it.
STARTED_ENV = "MARKERBENCH_TEST_HANG_STARTED"
#: Most memory ``leaks`` takes before it gives up and raises: a cap that fails to stop it
#: fails the test without taking the machine down.
LEAK_CALLS = 20
LEAK_BYTES = 100 * 2**20


class PanicException(BaseException):
    """What pyo3 raises when Rust code panics: a BaseException, not an Exception."""


class Steady(BrightestPixel):
    name = "steady"
    description = "the brightest pixel: a detector that behaves"
    modes = frozenset({"patch", "frame"})


class Probe(BrightestPixel):
    name = "probe"
    description = "the brightest pixel; raises if an image was written into by another detector"

    def detect(self, image):
        if image.size and (image == MUTATION).all():
            raise RuntimeError("probe was given an image another detector wrote into")
        return super().detect(image)


class Hangs(Detector):
    name = "hangs"
    description = "never returns"

    def detect(self, image):
        flag = os.environ.get(STARTED_ENV)
        if flag:
            Path(flag).touch()
        time.sleep(3600)
        return Detections.empty()


class HangsWhenTimed(BrightestPixel):
    name = "hangs-when-timed"
    description = "the brightest pixel through detect_batch; detect (timing's single calls) never returns"

    def detect(self, image):
        return Hangs.detect(self, image)

    def detect_batch(self, images):
        return [BrightestPixel.detect(self, im) for im in images]


class Leaks(BrightestPixel):
    name = "leaks"
    description = "keeps 100 MB more after every call"

    def __init__(self, **options):
        super().__init__(**options)
        self.hoard: list[np.ndarray] = []

    def detect(self, image):
        if len(self.hoard) >= LEAK_CALLS:
            raise RuntimeError(f"leaked {LEAK_CALLS * LEAK_BYTES / 2**30:.1f} GiB and was never stopped")
        self.hoard.append(np.ones(LEAK_BYTES // 8))  # written, so resident
        return super().detect(image)


class Panics(Detector):
    name = "panics"
    description = "raises a BaseException subclass, as a Rust panic does"
    modes = frozenset({"patch", "frame"})

    def detect(self, image):
        raise PanicException("called `Option::unwrap()` on a `None` value")


class Exits(Detector):
    name = "exits"
    description = "calls sys.exit(3)"

    def detect(self, image):
        sys.exit(3)


class HardExit(Detector):
    name = "hard-exit"
    description = "calls os._exit(1): no exception, no cleanup"

    def detect(self, image):
        os._exit(1)


class Segfaults(Detector):
    name = "segfaults"
    description = "dereferences a null pointer in native code"

    def detect(self, image):
        import ctypes

        ctypes.string_at(0)
        return Detections.empty()


class Mutates(BrightestPixel):
    name = "mutates"
    description = "the brightest pixel, then overwrites its input"

    def detect(self, image):
        d = super().detect(image)
        image[...] = MUTATION
        return d


class BadShape(Detector):
    name = "bad-shape"
    description = "returns a transposed (2, N) xy, slipped past the Detections constructor"

    def detect(self, image):
        out = object.__new__(Detections)
        object.__setattr__(out, "xy", np.zeros((2, 3)))
        object.__setattr__(out, "score", np.zeros(3))
        object.__setattr__(out, "ids", None)
        return out


class Shifted(BrightestPixel):
    name = "shifted"
    description = "the brightest pixel moved by ``shift`` px on both axes: state that is not an option"
    shift = 0.0

    def detect(self, image):
        d = super().detect(image)
        return Detections(d.xy + self.shift, d.score)


class PanicsWhenTuned(BrightestPixel):
    name = "panics-when-tuned"
    description = "the brightest pixel, but panics with gain=1 (a search value)"
    options = {**BrightestPixel.options,
               "gain": Option(0.0, "1 makes it panic", low=0.0, high=1.0, search=[0.0, 1.0])}

    def detect(self, image):
        if self.config["gain"] == 1.0:
            raise PanicException("gain 1 is not supported")
        return super().detect(image)


DETECTORS = [Steady, Probe, Hangs, HangsWhenTimed, Leaks, Panics, Exits, HardExit, Segfaults, Mutates, BadShape, Shifted,
             PanicsWhenTuned]


class MisbehavingPlugin:
    """The detectors above, for ``build_registry(extra_plugins=[...])`` beside fake_plugins.GoodPlugin."""

    @hookimpl
    def register_detectors(self):
        return list(DETECTORS)


@hookimpl
def register_detectors():
    return list(DETECTORS)


@hookimpl
def register_datasets():
    return [Dots]
