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


class FrameSaddle(HessianSaddle):
    """A frame-only detector: every strong local maximum of the saddle response, sub-pixel."""

    modes = frozenset({"frame"})
    name = "example-frame-saddle"

    def detect(self, image):
        if min(image.shape) < 9:
            return Detections.empty()
        g = _smooth_like_example(image, self.config["sigma"])
        gyy, gyx = np.gradient(np.gradient(g, axis=0), axis=(0, 1))
        gxx = np.gradient(np.gradient(g, axis=1), axis=1)
        det = -(gxx * gyy - gyx * gyx)
        win = np.lib.stride_tricks.sliding_window_view(np.pad(det, 2, constant_values=-np.inf), (5, 5))
        peak = (det == win.max(axis=(2, 3))) & (det > 0.2 * max(det.max(), 1e-12))
        peak[:2], peak[-2:], peak[:, :2], peak[:, -2:] = False, False, False, False
        xy, score = [], []
        for y, x in zip(*np.nonzero(peak)):
            p = det[y - 1 : y + 2, x - 1 : x + 2]
            dx = 0.5 * (p[1, 2] - p[1, 0]) / min(-1e-12, p[1, 2] - 2 * p[1, 1] + p[1, 0])
            dy = 0.5 * (p[2, 1] - p[0, 1]) / min(-1e-12, p[2, 1] - 2 * p[1, 1] + p[0, 1])
            xy.append((x - float(np.clip(dx, -1, 1)), y - float(np.clip(dy, -1, 1))))
            score.append(float(det[y, x]))
        return Detections(np.array(xy).reshape(-1, 2), np.array(score))


def _smooth_like_example(image, sigma):
    from markerbench_example import _smooth

    return _smooth(image.astype(np.float64) / 255.0, sigma)


class FrameSaddleOff(FrameSaddle):
    def detect(self, image):
        d = super().detect(image)
        return Detections(d.xy + 0.5, d.score)


class TopOnlyFrame(FrameSaddle):
    """Finds only its best point: fine for a patch, not for a frame of several markers."""

    def detect(self, image):
        return super().detect(image).top()


class TestFrameSaddleContract(DetectorContract):
    """A frame-only detector is checked on the kit's frame of Secchi markers."""

    def make_detector(self):
        return FrameSaddle()


def test_frame_scene_has_the_known_centres():
    from markerbench.testing.checks import FRAME_CENTRES, FRAME_SHAPE, frame_scene

    img = frame_scene()
    assert img.shape == FRAME_SHAPE and img.dtype == np.uint8
    found = FrameSaddle().detect(img)
    d = np.hypot(*(found.xy[:, None] - FRAME_CENTRES[None]).transpose(2, 0, 1)).min(axis=0)
    assert d.max() < 0.5


def test_frame_detectors_half_pixel_offset_and_missed_markers_are_caught():
    assert "coordinate_convention" in failing(FrameSaddleOff)
    assert {"marker_found", "coordinate_convention"} <= failing(TopOnlyFrame)


class SceneWithIds(FrameSaddle):
    """A coded detector: its own scene with ids; ids must match."""

    @classmethod
    def contract_scene(cls):
        from markerbench.testing.checks import FRAME_CENTRES, frame_scene

        return frame_scene(), FRAME_CENTRES, np.arange(len(FRAME_CENTRES))

    def detect(self, image):
        d = super().detect(image)  # "decode" the id from the grid cell, row by row as the scene's ids
        ids = np.round((d.xy[:, 1] - 30) / 60) * 3 + np.round((d.xy[:, 0] - 27) / 53)
        return Detections(d.xy, d.score, ids.astype(np.int64))


class SceneWrongIds(SceneWithIds):
    def detect(self, image):
        d = super().detect(image)
        return Detections(d.xy, d.score, 5 - d.ids)


def test_contract_scene_ids_are_checked():
    assert failing(SceneWithIds) == set()
    assert "marker_found" in failing(SceneWrongIds)
