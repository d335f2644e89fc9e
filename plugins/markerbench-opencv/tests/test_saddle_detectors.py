"""``shi-tomasi-saddle`` and ``shi-tomasi-saddle-frame``: Shi-Tomasi seeds, saddle-point refinement.

Markers and boards are rendered at exactly known sub-pixel positions, so the bounds below
would catch a half-pixel convention error; the contract runs here with the defaults and
with other options (test_contract.py runs it with the defaults for every detector too).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import markerbench
import markerbench_opencv
from markerbench.testing import DetectorContract
from markerbench.testing.checks import FRAME_CENTRES, KNOWN_CENTRES, frame_scene, marker_images
from markerbench_opencv._scene import render_warped
from markerbench_opencv.corner_subpix import CornerSubPix, symmetry_score
from markerbench_opencv.frame_subpix import ShiTomasiSubpix
from markerbench_opencv.saddle import ShiTomasiSaddle, ShiTomasiSaddleFrame

CLASSES = {c.name: c for c in markerbench_opencv.register_detectors()}


class TestShiTomasiSaddleContract(DetectorContract):
    detector_name = "shi-tomasi-saddle"


class TestShiTomasiSaddleFourSeedsContract(DetectorContract):
    detector_name = "shi-tomasi-saddle"
    detector_options = {"n_seeds": 4, "sigma": 1.0, "half_window": 4, "require_saddle": False}


class TestShiTomasiSaddleFrameContract(DetectorContract):
    detector_name = "shi-tomasi-saddle-frame"


class TestShiTomasiSaddleFrameOptionsContract(DetectorContract):
    detector_name = "shi-tomasi-saddle-frame"
    detector_options = {"max_corners": 50, "score_radius": 4, "window_sigma": 1.5}


def test_registered_with_searchable_options():
    assert CLASSES["shi-tomasi-saddle"] is ShiTomasiSaddle
    assert CLASSES["shi-tomasi-saddle-frame"] is ShiTomasiSaddleFrame
    assert ShiTomasiSaddle.modes == frozenset({"patch"}) and ShiTomasiSaddleFrame.modes == frozenset({"frame"})
    for cls in (ShiTomasiSaddle, ShiTomasiSaddleFrame):
        assert cls.description and not cls.oracle
        for key, opt in cls.options.items():
            assert isinstance(opt, markerbench.Option), key
            assert opt.search, f"{cls.name}.{key} has no search values"  # `markerbench tune` can search it
            opt.coerce(cls.name, key, opt.default)
        # the refiner's options, none of cornerSubPix's
        assert {"sigma", "half_window", "window_sigma", "iterations"} <= set(cls.options)
        assert not {"win_size", "zero_zone", "max_iter", "epsilon"} & set(cls.options)


def _errors(det, images, truth):
    out = det.detect_batch(images)
    return np.array([d.top().xy[0] for d in out]) - truth


def test_patch_markers_are_placed_better_than_by_corner_subpix():
    """The kit's clean markers (16x supersampled), the same Shi-Tomasi seeds for both: measured rms
    0.004 px (worst 0.010) after the saddle refiner, 0.029 px after cornerSubPix's tuned 9x9 window."""
    images = marker_images()
    saddle = _errors(ShiTomasiSaddle(), images, KNOWN_CENTRES)
    subpix = _errors(CornerSubPix(win_size=4), images, KNOWN_CENTRES)
    assert np.abs(saddle).max() < 0.03
    assert np.sqrt((saddle ** 2).mean()) < 0.5 * np.sqrt((subpix ** 2).mean())


def test_score_is_the_symmetry_evidence_at_the_refined_point():
    images = marker_images()
    det = ShiTomasiSaddle()
    for img, d in zip(images, det.detect_batch(images)):
        assert d.score[0] == pytest.approx(symmetry_score(img, d.xy[0], 5))  # moved < max_shift: no penalty


def test_marker_outscores_flat_and_noise_patches():
    det = ShiTomasiSaddle()
    rng = np.random.default_rng(1)
    s_marker = min(d.score.max() for d in det.detect_batch(marker_images()))
    for other in (np.full((24, 24), 110, np.uint8), rng.integers(0, 256, (24, 24)).astype(np.uint8),
                  rng.integers(90, 130, (24, 24)).astype(np.uint8)):
        got = det.detect(other)
        assert len(got) == 0 or got.score.max() < 0.25 * s_marker


def test_a_flat_patch_is_dropped_unless_failed_refinements_are_kept():
    flat = np.full((24, 24), 77, np.uint8)
    assert len(ShiTomasiSaddle().detect(flat)) == 0  # its centre seed is no saddle
    kept = ShiTomasiSaddle(require_saddle=False).detect(flat)
    assert len(kept) == 1 and np.allclose(kept.xy[0], [11.5, 11.5]) and kept.score[0] == pytest.approx(0.0)


def test_batches_of_mixed_sizes_and_several_seeds():
    det = ShiTomasiSaddle(n_seeds=3)
    images = marker_images()
    mixed = [images[0], images[1][2:, 1:], np.zeros((9, 11), np.uint8)]
    out = det.detect_batch(mixed)
    for img, d in zip(mixed, out):
        alone = det.detect(img)
        assert np.allclose(alone.xy, d.xy) and np.allclose(alone.score, d.score)
    assert np.abs(out[0].top().xy[0] - KNOWN_CENTRES[0]).max() < 0.03
    assert np.abs(out[1].top().xy[0] - (KNOWN_CENTRES[1] - [1.0, 2.0])).max() < 0.03  # the crop moved it
    assert det.detect_batch([]) == []


def test_frame_scene_centres_are_found_precisely():
    """The kit's frame of six Secchi markers: each found, and more precisely than shi-tomasi-subpix
    (measured: worst 0.019 px against 0.064)."""
    frame = frame_scene()
    err = {}
    for cls in (ShiTomasiSaddleFrame, ShiTomasiSubpix):
        got = cls().detect(frame)
        d = np.hypot(*(got.xy[:, None] - FRAME_CENTRES[None]).transpose(2, 0, 1))
        err[cls.name] = d.min(axis=0)
    assert err["shi-tomasi-saddle-frame"].max() < 0.03
    assert err["shi-tomasi-saddle-frame"].mean() < err["shi-tomasi-subpix"].mean()


def test_frame_finds_chessboard_x_corners_under_perspective():
    """A 9x7 chessboard under a perspective warp (8x supersampled): the 48 X-corners outrank every other
    candidate and land within 0.05 px (measured: worst 0.010 px; shi-tomasi-subpix 0.047)."""
    cols, rows, px = 9, 7, 16
    yy, xx = np.mgrid[0 : rows * px, 0 : cols * px]
    src = np.where(((yy // px) + (xx // px)) % 2 == 0, 40.0, 215.0)
    gy, gx = np.mgrid[1:rows, 1:cols]
    corners = np.c_[gx.ravel(), gy.ravel()] * px - 0.5  # square edges fall between pixels
    h = np.array([[1.62, 0.21, 21.3], [-0.15, 1.58, 17.8], [2e-4, -1e-4, 1.0]])
    img = render_warped(src, h, (240, 320), ss=8, fill=128.0)
    truth = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), h).reshape(-1, 2)
    got = ShiTomasiSaddleFrame().detect(img)
    top = got.xy[: len(truth)]
    d = np.hypot(*(top[:, None, :] - truth[None]).transpose(2, 0, 1))
    assert d.min(axis=1).max() < 0.05
    assert len(set(d.argmin(axis=1).tolist())) == len(truth)  # each X-corner once
