"""Tiny images, Rust panics, library errors and bad input: never a crash, always a clear error."""

from __future__ import annotations

import numpy as np
import pytest

import markerbench
from markerbench import Detections, UsageError
from markerbench.testing import marker_images
from markerbench_chess_corners import ChessCornersError, register_detectors
from markerbench_chess_corners._library import guarded_detect, make_detector

NAMES = sorted(c.name for c in register_detectors())


class Spy:
    """Stands in for the library's Detector: records calls, optionally raises ``exc``."""

    def __init__(self, exc: BaseException | None = None) -> None:
        self.calls, self.exc = 0, exc

    def detect(self, image: np.ndarray):
        self.calls += 1
        if self.exc is not None:
            raise self.exc
        raise AssertionError("the library must not be called")


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("shape", [(1, 1), (3, 3), (2, 40), (40, 3), (10, 10)])
def test_images_smaller_than_the_ring_are_empty_without_calling_the_library(name, shape):
    det = markerbench.get_detector(name)
    det._lib = Spy()
    for image in (np.zeros(shape, np.uint8), np.full(shape, 200, np.uint8)):
        got = det.detect(image)
        assert isinstance(got, Detections) and len(got) == 0
    assert len(det.detect_batch(np.zeros((3, *shape), np.uint8))) == 3
    assert det._lib.calls == 0


@pytest.mark.parametrize("name", NAMES)
def test_the_smallest_image_handed_over_is_the_ring_diameter(name):
    det = markerbench.get_detector(name)
    assert det.min_side == 11  # canonical ring: radius 5
    assert markerbench.get_detector(name, ring="broad").min_side == 21
    assert markerbench.get_detector(name, ring="broad", upscale=2).min_side == 11
    for shape in [(11, 11), (11, 64), (64, 11)]:  # the library runs on these, padded or not
        for pad in (0, -1):
            got = markerbench.get_detector(name, pad=pad).detect(np.zeros(shape, np.uint8))
            assert len(got) == 0


def test_a_rust_panic_becomes_a_chess_corners_error():
    lib = make_detector("center_of_mass", markerbench.get_detector("chess-corners").config)
    with pytest.raises(ChessCornersError, match=r"chess-corners failed on a 40x1 image: PanicException") as info:
        guarded_detect(lib, np.zeros((1, 40), np.uint8))  # below the guard: the library panics
    assert isinstance(info.value, Exception)
    assert not isinstance(info.value.__cause__, Exception)  # the panic itself is a BaseException


def test_a_library_error_becomes_a_chess_corners_error():
    lib = make_detector("saddle_point", markerbench.get_detector("chess-corners-saddle-point").config)
    with pytest.raises(ChessCornersError, match="ValueError"):
        guarded_detect(lib, np.zeros((40, 40), np.uint8)[:, ::2])  # not C-contiguous


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), SystemExit(3)])
def test_interrupts_pass_through(exc):
    with pytest.raises(type(exc)):
        guarded_detect(Spy(exc), np.zeros((40, 40), np.uint8))


def test_a_failing_library_call_is_an_exception_through_detect():
    det = markerbench.get_detector("chess-corners")
    det._lib = Spy(RuntimeError("boom"))
    with pytest.raises(ChessCornersError, match="boom"):
        det.detect(np.zeros((24, 24), np.uint8))


@pytest.mark.parametrize("name", NAMES)
def test_bad_images_raise_value_error(name):
    det = markerbench.get_detector(name)
    with pytest.raises(ValueError, match="2-D"):
        det.detect(np.zeros((24, 24, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        det.detect(np.zeros((24, 24), np.float32))


@pytest.mark.parametrize("pad", [0, -1])
def test_a_strided_view_gives_what_its_copy_gives(pad):
    image = marker_images(np.array([[11.3, 12.6]]))[0]
    view = np.repeat(np.repeat(image, 2, axis=0), 2, axis=1)[::2, ::2]  # the same pixels, not C-contiguous
    assert not view.flags.c_contiguous and np.array_equal(view, image)
    det = markerbench.get_detector("chess-corners-saddle-point", pad=pad)
    a, b = det.detect(view), det.detect(image.copy())
    assert len(a) == len(b) == 1 and np.array_equal(a.xy, b.xy)


@pytest.mark.parametrize("options", [{"ring": "wide"}, {"pad": -2}, {"upscale": 5}, {"pad_mode": "wrap"},
                                     {"refiner_radius": 0}, {"threshold": -1}, {"nms": 2}])
def test_bad_options_raise_usage_error(options):
    with pytest.raises(UsageError):
        markerbench.get_detector("chess-corners", **options)


def test_refiner_options_belong_to_their_refiner():
    with pytest.raises(UsageError):
        markerbench.get_detector("chess-corners", max_offset=2.0)  # saddle point / Förstner only
    with pytest.raises(UsageError):
        markerbench.get_detector("chess-corners-ml", refiner_radius=2)  # the ML patch is fixed
