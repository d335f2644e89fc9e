"""A chessboard rendered at an exactly known pose: the ML refiner's contract scene, and tests.

Each output pixel is the mean of ss x ss point samples of the ideal board spread evenly
over the pixel's square (a camera integrating light over the pixel), in markerbench's
convention: pixel (j, i) covers [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5].
"""

from __future__ import annotations

import numpy as np

#: The ML contract scene: a 7x5-square board, 18-20 px squares, mild perspective, in 150x190.
CONTRACT_SQUARES = (7, 5)
CONTRACT_SHAPE = (150, 190)
CONTRACT_H = np.array([[19.4, 1.3, 28.6], [-0.9, 18.7, 27.9], [0.0008, -0.0006, 1.0]])


def _apply(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    q = np.c_[xy, np.ones(len(xy))] @ h.T
    return q[:, :2] / q[:, 2:3]


def inner_corners(squares: tuple[int, int], board_to_image: np.ndarray) -> np.ndarray:
    """(M, 2) image positions of the inner corners of a ``squares`` = (cols, rows) board, row by row.

    Board units are squares; ``board_to_image`` (3, 3) maps them to image (x, y).
    """
    cols, rows = squares
    gy, gx = np.mgrid[1:rows, 1:cols]
    return _apply(board_to_image, np.c_[gx.ravel(), gy.ravel()].astype(np.float64))


def render_chessboard(squares: tuple[int, int], board_to_image: np.ndarray, shape: tuple[int, int],
                      dark: float = 40.0, bright: float = 215.0, background: float = 128.0,
                      ss: int = 8) -> np.ndarray:
    """(H, W) uint8 image of a ``squares`` = (cols, rows) board seen through ``board_to_image``.

    Square (0, 0) (board top-left) is dark; outside the board is ``background``.
    """
    cols, rows = squares
    h, w = shape
    inv = np.linalg.inv(board_to_image)
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(w)[:, None] + offs[None, :]).ravel()
    out = np.empty((h, w))
    for y0 in range(0, h, 16):  # in bands of rows: bounded memory for large frames
        y1 = min(h, y0 + 16)
        ys = (np.arange(y0, y1)[:, None] + offs[None, :]).ravel()
        px, py = np.meshgrid(xs, ys)
        b = _apply(inv, np.c_[px.ravel(), py.ravel()])
        fx, fy = np.floor(b[:, 0]), np.floor(b[:, 1])
        on_board = (fx >= 0) & (fx < cols) & (fy >= 0) & (fy < rows)
        val = np.where((fx + fy) % 2 == 0, dark, bright)
        val = np.where(on_board, val, background)
        out[y0:y1] = val.reshape(y1 - y0, ss, w, ss).mean(axis=(1, 3))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def contract_chessboard() -> tuple[np.ndarray, np.ndarray]:
    """The ML refiner's contract scene: (150, 190) uint8 image and its (24, 2) inner corners."""
    return (render_chessboard(CONTRACT_SQUARES, CONTRACT_H, CONTRACT_SHAPE),
            inner_corners(CONTRACT_SQUARES, CONTRACT_H))
