"""What this plugin relies on in chess-corners itself; a new release that changes one fails here."""

from __future__ import annotations

import chess_corners as cc
import numpy as np
import pytest

import markerbench
from markerbench.testing import marker_images
from markerbench_chess_corners import register_detectors
from markerbench_chess_corners._library import auto_pad, build_config
from markerbench_chess_corners._options import RING_RADIUS

REFINERS = {"center_of_mass", "forstner", "saddle_point", "ml"}


def library_version() -> tuple[int, ...]:
    from importlib.metadata import version

    return tuple(int(p) for p in version("chess-corners").split(".")[:2])


def test_version_in_the_pinned_range():
    assert (1, 6) <= library_version() < (2, 0)


def test_one_detector_per_refiner_the_wheel_offers():
    assert {cls.refiner for cls in register_detectors()} == REFINERS
    for kind in REFINERS:  # every one builds in this wheel (ml needs its ml-refiner feature)
        assert getattr(cc.ChessRefiner, kind)().kind == kind


def test_chess_corners_is_the_library_default():
    ours = build_config("center_of_mass", markerbench.get_detector("chess-corners").config).to_dict()
    lib = cc.DetectorConfig().to_dict()
    assert lib == cc.DetectorConfig.chess().to_dict()
    for key in ("orientation_method", "uncertainty"):  # switched off here: unused, and they cost time
        ours.pop(key), lib.pop(key)
    assert ours == lib


@pytest.mark.parametrize("kind", sorted(REFINERS - {"ml"}))
def test_orientation_and_uncertainty_do_not_move_the_points(kind):
    image = np.pad(marker_images(np.array([[11.37, 12.61]]))[0], 9, mode="edge")
    full = cc.DetectorConfig.chess()
    full.strategy.chess.refiner = getattr(cc.ChessRefiner, kind)()
    full.uncertainty = cc.Uncertainty.PROPAGATED
    lean = build_config(kind, markerbench.get_detector(
        {"center_of_mass": "chess-corners", "forstner": "chess-corners-forstner",
         "saddle_point": "chess-corners-saddle-point"}[kind]).config)
    a, b = cc.Detector(full).detect(image), cc.Detector(lean).detect(image)
    assert len(a) == 1 and np.array_equal(a.xy, b.xy) and np.array_equal(a.response, b.response)


def test_output_arrays_and_order():
    image = np.pad(marker_images(np.array([[11.5, 11.5], [10.2, 12.7]])), ((0, 0), (0, 0), (0, 24)))
    both = np.ascontiguousarray(np.concatenate([image[0], image[1][:, ::-1]], axis=0))  # two markers
    got = cc.Detector(cc.DetectorConfig.chess()).detect(np.pad(both, 9, mode="edge"))
    assert got.xy.dtype == np.float32 and got.xy.shape == (len(got), 2) and len(got) >= 2
    assert got.response.dtype == np.float32 and got.response.shape == (len(got),)
    assert np.all(np.diff(got.response) <= 0)  # strongest first


@pytest.mark.parametrize("cls", register_detectors(), ids=lambda c: c.name)
def test_peaks_are_only_searched_auto_pad_pixels_inside(cls):
    """The library's border: ring radius + NMS radius + refiner margin (the default padding)."""
    det = cls()
    border = auto_pad(cls.refiner, det.config)
    assert border == RING_RADIUS["canonical"] + 2 + {"center_of_mass": 2, "forstner": 3, "saddle_point": 2,
                                                     "ml": 10}[cls.refiner]
    lib = cc.Detector(build_config(cls.refiner, det.config))
    size = 2 * border + 24
    inside, outside = border + 0.2, border - 0.8  # the response peaks on pixel border / border - 1
    images = marker_images(np.array([[inside, size / 2 - 0.3], [outside, size / 2 - 0.3]]), size=size)
    assert len(lib.detect(images[0])) >= 1
    assert len(lib.detect(images[1])) == 0


def test_tiny_images_panic_the_library():
    """Why the plugin never hands over an image with a side under the ring's diameter."""
    with pytest.raises(BaseException) as info:
        cc.Detector().detect(np.zeros((1, 1), np.uint8))
    assert not isinstance(info.value, Exception)
    assert type(info.value).__name__ == "PanicException"
