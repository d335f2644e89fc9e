"""The plugin-author test kit catches the mistakes it is meant to catch."""

import sys
from pathlib import Path

import numpy as np

from markerbench import Detections
from markerbench.testing import DetectorContract, run_checks

sys.path.insert(0, str(Path(__file__).parent / "example_plugin"))
from markerbench_example import HessianSaddle  # noqa: E402


class TestExampleSaddleContract(DetectorContract):
    """The example third-party detector passes the whole contract."""

    def make_detector(self):
        return HessianSaddle()


class HalfPixelOff(HessianSaddle):
    """The classic bug: reporting pixel-edge coordinates (origin at the pixel corner)."""

    def detect(self, image):
        d = super().detect(image)
        return Detections(d.xy + 0.5, d.score)


class Flaky(HessianSaddle):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        d = super().detect(image)
        return Detections(d.xy + 1e-3 * self.calls, d.score)


class BatchDiffers(HessianSaddle):
    def detect_batch(self, images):
        return [Detections(d.xy[:, ::-1], d.score) for d in super().detect_batch(images)]


class CrashesOnTiny(HessianSaddle):
    def detect(self, image):
        if min(image.shape) < 5:
            raise ValueError("too small")
        return super().detect(image)


class Mutates(HessianSaddle):
    def detect(self, image):
        image[0, 0] = 7
        return super().detect(image)


def failing(cls):
    return {r.name for r in run_checks(cls) if not r.passed}


def test_half_pixel_offset_is_caught():
    assert "coordinate_convention" in failing(HalfPixelOff)


def test_nondeterminism_and_batch_mismatch_are_caught():
    assert "determinism" in failing(Flaky)
    assert "batch_equals_single" in failing(BatchDiffers)


def test_crash_on_tiny_images_and_input_mutation_are_caught():
    assert failing(CrashesOnTiny) == {"tiny_images"}
    assert "input_untouched" in failing(Mutates)


def test_marker_images_have_the_known_centres():
    from markerbench.testing.checks import KNOWN_CENTRES, marker_images

    ims = marker_images()
    assert ims.shape == (len(KNOWN_CENTRES), 24, 24) and ims.dtype == np.uint8
    # The symmetric marker at (11.5, 11.5) is point-symmetric about the patch centre.
    assert np.abs(ims[0].astype(int) - ims[0][::-1, ::-1].astype(int)).max() <= 1
