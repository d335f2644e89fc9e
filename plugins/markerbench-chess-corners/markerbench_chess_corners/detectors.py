"""One markerbench detector per refiner chess-corners 1.6 offers for its ChESS detector.

``chess-corners`` is the library's default configuration (``DetectorConfig.chess()``,
whose refiner is the centre of mass of the response); the others swap the refiner, under
the library's names for them (``ChessRefiner.forstner()``, ``.saddle_point()``, ``.ml()``).
"""

from __future__ import annotations

import numpy as np

from ._base import ChessCornersDetector
from ._options import center_of_mass_options, common_options, forstner_options, saddle_point_options
from ._scene import contract_chessboard

_SCORE = "score = ChESS response"


class ChessCorners(ChessCornersDetector):
    name = "chess-corners"
    description = ("chess-corners ChESS X-corners (Rust), library defaults: centre-of-mass refiner on the "
                   f"response; edge-padded; {_SCORE}")
    refiner = "center_of_mass"
    options = {**common_options(), **center_of_mass_options()}
    #: max error on 64 clean markers 0.31 px (tests/test_accuracy.py)
    position_tolerance_px = 0.4


class ChessCornersForstner(ChessCornersDetector):
    name = "chess-corners-forstner"
    description = ("chess-corners ChESS X-corners (Rust), Förstner refiner (gradient structure tensor on "
                   f"the image); edge-padded; {_SCORE}")
    refiner = "forstner"
    options = {**common_options(), **forstner_options()}
    #: max error on 64 clean markers 0.28 px (tests/test_accuracy.py)
    position_tolerance_px = 0.4


class ChessCornersSaddlePoint(ChessCornersDetector):
    name = "chess-corners-saddle-point"
    description = ("chess-corners ChESS X-corners (Rust), saddle-point refiner (quadratic fitted to the "
                   f"image, re-centred); edge-padded; {_SCORE}")
    refiner = "saddle_point"
    options = {**common_options(), **saddle_point_options()}
    #: max error on 64 clean markers 0.037 px (tests/test_accuracy.py)
    position_tolerance_px = 0.05


class ChessCornersMl(ChessCornersDetector):
    """The ML refiner: trained on chessboard corners, it is off on Secchi disks.

    On the test kit's clean Secchi markers its top candidate is up to 1.9 px off with a
    mean offset of (-0.16, -0.70) px, while on a rendered chessboard it is unbiased
    (max 0.34 px, mean offset below 0.07 px): the model's domain, not a coordinate
    convention, so its contract checks run on a chessboard (``contract_scene``).
    """

    name = "chess-corners-ml"
    description = ("chess-corners ChESS X-corners (Rust), the wheel's ML refiner (small ONNX net on a 21x21 "
                   f"patch, trained on chessboards); edge-padded; {_SCORE}")
    refiner = "ml"
    options = common_options()
    #: the chessboard contract scene: max error 0.34 px (tests/test_accuracy.py)
    position_tolerance_px = 0.5

    def contract_scene(self) -> tuple[np.ndarray, np.ndarray, None]:
        """A 150x190 chessboard with 24 exactly known inner corners (what the model was trained on)."""
        image, corners = contract_chessboard()
        return image, corners, None


DETECTORS: list[type[ChessCornersDetector]] = [ChessCorners, ChessCornersForstner, ChessCornersSaddlePoint,
                                               ChessCornersMl]
