"""Rendering ArUco / ChArUco boards at exactly known sub-pixel poses (contract scenes, tests).

A board image from ``generateImage`` is warped through a known homography into an image
``ss`` times finer than the output (``cv2.warpPerspective``, bilinear), then box-filtered
down with ``cv2.resize(INTER_AREA)``, i.e. a camera integrating light over each pixel.

All coordinates are in markerbench's convention (origin at the centre of the top-left
pixel). Between the ``ss``-fine image and the output, pixel centres map as
``x1 = (x_ss + 0.5) / ss - 0.5`` (output pixel j averages the fine pixels ss*j .. ss*j+ss-1,
whose centres average ss*j + (ss-1)/2); ``generateImage`` with margin ``m`` draws board
point X (board units) on pixel edge ``m + X * px_per_unit``, i.e. centre coordinate
``m + X * px_per_unit - 0.5`` (checked: square and marker edges fall on those pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BoardScene:
    image: np.ndarray  # (H, W) uint8
    marker_corners: np.ndarray  # (n_markers, 4, 2) true marker corners (TL, TR, BR, BL), float64
    marker_ids: np.ndarray  # (n_markers,) int64
    chessboard_corners: np.ndarray | None  # (n_corners, 2) true ChArUco corners, or None (GridBoard)


def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.asarray(pts, np.float64).reshape(-1, 2)
    q = np.c_[p, np.ones(len(p))] @ h.T
    return q[:, :2] / q[:, 2:3]


def render_warped(src: np.ndarray, h_src_to_out: np.ndarray, shape: tuple[int, int], ss: int = 8,
                  fill: float = 255.0) -> np.ndarray:
    """``src`` warped by ``h_src_to_out`` (pixel-centre coordinates) into ``shape``, ss x supersampled."""
    h, w = shape
    up = np.array([[ss, 0.0, (ss - 1) / 2.0], [0.0, ss, (ss - 1) / 2.0], [0.0, 0.0, 1.0]])
    fine = cv2.warpPerspective(np.asarray(src, np.float32), up @ h_src_to_out, (w * ss, h * ss),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
    out = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def board_homography(board_size: tuple[float, float], quad: np.ndarray) -> np.ndarray:
    """Homography taking board units (X right, Y down, origin at the board's top-left) to ``quad``.

    ``quad``: the output positions (4, 2) of the board's TL, TR, BR, BL corners.
    """
    bw, bh = board_size
    corners = np.array([[0, 0], [bw, 0], [bw, bh], [0, bh]], np.float64)
    return cv2.getPerspectiveTransform(corners.astype(np.float32), np.asarray(quad, np.float32)).astype(np.float64)


def render_board(board, quad: np.ndarray, shape: tuple[int, int], px_per_unit: float, margin: int = 16,
                 ss: int = 8, background: float = 255.0, dark: float = 0.0) -> BoardScene:
    """Render a cv2.aruco CharucoBoard or GridBoard so that its outline lands on ``quad``.

    ``px_per_unit`` sets the resolution of the source image (pick it so squares and marker
    cells are whole pixels); ``dark``/``background`` remap black/white grey levels.
    """
    size = np.asarray(board.getRightBottomCorner(), np.float64)[:2]
    src_w, src_h = (int(round(v * px_per_unit)) + 2 * margin for v in size)
    src = board.generateImage((src_w, src_h), marginSize=margin, borderBits=1).astype(np.float32)
    src = dark + (background - dark) * (src / 255.0)
    h_board = board_homography(tuple(size), quad)
    # source pixel-centre coordinates -> board units
    src_to_board = np.array([[1.0 / px_per_unit, 0, (0.5 - margin) / px_per_unit],
                             [0, 1.0 / px_per_unit, (0.5 - margin) / px_per_unit], [0, 0, 1.0]])
    image = render_warped(src, h_board @ src_to_board, shape, ss, background)
    obj = np.asarray(board.getObjPoints(), np.float64)[:, :, :2]
    markers = _apply(h_board, obj.reshape(-1, 2)).reshape(-1, 4, 2)
    chess = None
    if hasattr(board, "getChessboardCorners"):
        chess = _apply(h_board, np.asarray(board.getChessboardCorners(), np.float64)[:, :2])
    return BoardScene(image, markers, np.asarray(board.getIds(), np.int64).reshape(-1), chess)
