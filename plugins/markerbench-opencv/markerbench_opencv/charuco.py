"""``charuco``: the inner chessboard corners (X-corners) of a ChArUco board, frame mode.

cv2.aruco.CharucoDetector.detectBoard decodes the board's ArUco markers, interpolates
the chessboard corners between them by a local homography and refines each with
cv2.cornerSubPix; each corner comes with its ChArUco id (0 .. (squares_x-1)*(squares_y-1)-1,
row by row from the board's top-left). The board options must match the printed board;
the defaults are the board of markerbench's ``charuco-synthetic`` dataset.

Coordinate convention: OpenCV's, which is markerbench's; measured on boards rendered at
known sub-pixel poses (board image warped at 8x and box-filtered down, see _scene.py):
mean offset (-0.002, -0.001) px, RMS 0.08 px, max 0.13 px over 240 corners of 10
perspective poses (``python plugins/markerbench-opencv/scripts/aruco_convention.py``),
so no correction is applied.

Score: the central-symmetry X-corner evidence at the corner (corner_subpix.symmetry_score:
a point-symmetric dark/bright pattern scores about half its contrast, an interpolated
corner that landed off the true X-corner scores low), so a corner in glare or blur ranks
below a crisp one; ``score="one"`` gives every corner 1.0.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from markerbench import Detections, Detector, Option, UsageError

from ._common import as_gray_u8
from .aruco import DETECTION_PARAMETERS, dictionary_option, detector_parameters, get_dictionary
from .corner_subpix import symmetry_score


class Charuco(Detector):
    """ChArUco chessboard corners with their ids; score = X-corner symmetry evidence."""

    name = "charuco"
    description = ("OpenCV ChArUco board corners (CharucoDetector.detectBoard), ids = ChArUco corner ids; "
                   "score = central-symmetry X-corner evidence")
    modes = frozenset({"frame"})
    options = {
        "squares_x": Option(7, "board squares along x (charuco-synthetic: 7). Not searched: describes the board",
                            type=int, low=2, high=100, search=None),
        "squares_y": Option(5, "board squares along y (charuco-synthetic: 5). Not searched: describes the board",
                            type=int, low=2, high=100, search=None),
        "square_length": Option(0.04, "chessboard square side, any unit (charuco-synthetic: 0.04 m; only the "
                                "ratio to marker_length matters). Not searched: describes the board",
                                type=float, low=1e-9, high=1e9, search=None),
        "marker_length": Option(0.03, "ArUco marker side, same unit (charuco-synthetic: 0.03 m). "
                                "Not searched: describes the board", type=float, low=1e-9, high=1e9, search=None),
        "dictionary": dictionary_option(),
        "legacy_pattern": Option(
            False, "boards made by OpenCV < 4.6 (or calib.io) with an even number of rows: the old layout "
            "(CharucoBoard.setLegacyPattern). Not searched: describes the board", type=bool, search=None),
        "min_markers": Option(
            2, "adjacent markers a corner must have to be interpolated (OpenCV default 2)",
            type=int, low=0, high=2, search=[1, 2]),
        "try_refine_markers": Option(
            False, "try to recover undetected markers from the board layout (OpenCV default False)",
            type=bool, search=[False, True]),
        "score": Option(
            "symmetry", "corner score: central-symmetry X-corner evidence (see corner_subpix.symmetry_score) "
            "or 1.0 for every corner", type=str, choices=("symmetry", "one"), search=["symmetry", "one"]),
        "score_radius": Option(
            3, "radius of the disc the symmetry score looks at, px (3: inside the squares of boards down to "
            "~10 px per square, where the markers start 1.25 px from the corner)",
            type=int, low=1, high=16, search=[2, 3, 5]),
        **{k: opt for k, (_, opt) in DETECTION_PARAMETERS.items()},
    }

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        if c["marker_length"] >= c["square_length"]:
            raise UsageError(f"{self.name}: marker_length {c['marker_length']} must be smaller than "
                             f"square_length {c['square_length']}")
        self._board = self.make_board(c)
        charuco = cv2.aruco.CharucoParameters()
        charuco.minMarkers = int(c["min_markers"])
        charuco.tryRefineMarkers = bool(c["try_refine_markers"])
        params = detector_parameters(c, DETECTION_PARAMETERS)
        self._detector = cv2.aruco.CharucoDetector(self._board, charuco, params)

    @staticmethod
    def make_board(config: dict[str, Any]) -> cv2.aruco.CharucoBoard:
        board = cv2.aruco.CharucoBoard((int(config["squares_x"]), int(config["squares_y"])),
                                       float(config["square_length"]), float(config["marker_length"]),
                                       get_dictionary(config["dictionary"]))
        board.setLegacyPattern(bool(config["legacy_pattern"]))
        return board

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        if min(img.shape) < 8:
            return Detections.empty()
        corners, ids, _, _ = self._detector.detectBoard(img)
        if ids is None or len(ids) == 0:
            return Detections.empty()
        xy = np.asarray(corners, np.float64).reshape(-1, 2)
        ids = np.asarray(ids, np.int64).reshape(-1)
        order = np.argsort(ids, kind="stable")
        xy, ids = xy[order], ids[order]
        if self.config["score"] == "one":
            score = np.ones(len(ids))
        else:
            r = int(self.config["score_radius"])
            score = np.array([symmetry_score(img, p, r) for p in xy])
        return Detections(xy, score, ids)

    def contract_scene(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This detector's board, ~30 px per square, at a sub-pixel perspective pose."""
        from ._scene import render_board

        c = self.config
        sx, sy = int(c["squares_x"]), int(c["squares_y"])
        px_per_square = 128
        quad = np.array([[0.0, 0.0], [sx, 0.0], [sx, sy], [0.0, sy]]) * 30.0 + [[20.3, 18.6], [23.8, 16.2],
                                                                               [21.4, 19.7], [18.1, 20.45]]
        shape = (int(np.ceil(quad[:, 1].max())) + 20, int(np.ceil(quad[:, 0].max())) + 20)
        sc = render_board(self._board, quad, shape, px_per_unit=px_per_square / float(c["square_length"]))
        return sc.image, sc.chessboard_corners, np.arange(len(sc.chessboard_corners), dtype=np.int64)
