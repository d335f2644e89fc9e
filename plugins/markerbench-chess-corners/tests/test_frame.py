"""Frame mode: every inner corner of a rendered chessboard is found, once, and nothing else.

Boards are rendered exactly (_scene.py: 8x8 point samples per pixel, markerbench's
convention), so each detector's declared position tolerance applies to every corner.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

import markerbench
from markerbench_chess_corners import register_detectors
from markerbench_chess_corners._scene import inner_corners, render_chessboard

NAMES = sorted(c.name for c in register_detectors())

#: 9x7 squares (48 inner corners), about 25 px squares, in perspective, inside a 240x320 frame.
PERSPECTIVE = ((9, 7), np.array([[26.0, 2.1, 41.3], [-1.7, 25.2, 38.6], [4e-4, -3e-4, 1.0]]), (240, 320))
#: 10x8 squares (63 inner corners), 23 px, rotated 1.5 degrees, the outer ring of inner
#: corners 2.6-7.8 px from the frame's edges (the board itself runs out of the frame).
BORDER = ((10, 8), np.array([[22.9921, -0.6021, -15.3776], [0.6021, 22.9921, -19.9942], [0.0, 0.0, 1.0]]),
          (150, 195))


@cache
def rendered(which: str) -> tuple[np.ndarray, np.ndarray]:
    """The (H, W) uint8 image of board ``which`` and its (M, 2) true inner corners (rendered once)."""
    squares, h, shape = {"perspective": PERSPECTIVE, "border": BORDER}[which]
    return render_chessboard(squares, h, shape), inner_corners(squares, h)


@pytest.fixture(params=["perspective", "border"])
def board(request):
    return rendered(request.param)


def match(xy: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each true corner to its nearest detection, and from each detection to its nearest corner."""
    d = np.hypot(*(xy[:, None, :] - truth[None]).transpose(2, 0, 1))
    return d.min(axis=0), d.min(axis=1)


@pytest.mark.parametrize("name", NAMES)
def test_every_corner_found_once_and_nothing_else(name, board):
    image, truth = board
    det = markerbench.get_detector(name)
    got = det.detect(image)
    to_det, to_truth = match(got.xy, truth)
    tol = type(det).position_tolerance_px
    assert np.all(to_det <= tol), f"{name}: {np.sum(to_det > tol)} of {len(truth)} corners off by > {tol} px"
    assert len(got) == len(truth), f"{name}: {len(got)} detections for {len(truth)} corners"
    assert np.all(to_truth <= tol)  # so no duplicates and no false detections either
    assert np.all(np.diff(got.score) <= 0) and np.all(got.score > 0)  # strongest first, ChESS response


@pytest.mark.parametrize("name", NAMES)
def test_padding_is_what_finds_the_corners_near_the_frame_edge(name):
    image, truth = rendered("border")
    shape = image.shape
    to_det, _ = match(markerbench.get_detector(name, pad=0).detect(image).xy, truth)
    to_edge = np.minimum(truth, np.array(shape[::-1]) - 1.0 - truth).min(axis=1)
    near_edge = to_edge < 9.0  # the outer ring of corners (2.6-7.8 px in); the next ring is over 20 px in
    assert near_edge.sum() == 2 * (9 + 7) - 4 and to_edge[~near_edge].min() > 20.0
    # without padding every corner closer to an edge than the library's border (9-17 px) is lost
    assert np.all(to_det[near_edge] > 1.0) and np.all(to_det[~near_edge] < 1.0)


def test_batch_of_frames_equals_single_frames(board):
    image, _ = board
    det = markerbench.get_detector("chess-corners-saddle-point")
    frames = np.stack([image, image[::-1].copy(), np.full_like(image, 90)])
    for one, many in zip([det.detect(f) for f in frames], det.detect_batch(frames)):
        np.testing.assert_array_equal(one.xy, many.xy)
        np.testing.assert_array_equal(one.score, many.score)
