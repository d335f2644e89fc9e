"""Every detector of this plugin passes markerbench's detector contract (markerbench.testing)."""

from __future__ import annotations

from markerbench.testing import DetectorContract


class TestChessCornersContract(DetectorContract):
    detector_name = "chess-corners"


class TestChessCornersForstnerContract(DetectorContract):
    detector_name = "chess-corners-forstner"


class TestChessCornersSaddlePointContract(DetectorContract):
    detector_name = "chess-corners-saddle-point"


class TestChessCornersMlContract(DetectorContract):
    detector_name = "chess-corners-ml"  # checked on its chessboard contract scene


# Non-default options that change the geometry the coordinates go through.

class TestSaddlePointSymmetricPadContract(DetectorContract):
    detector_name = "chess-corners-saddle-point"
    detector_options = {"pad_mode": "symmetric", "pad": 12}


class TestCenterOfMassUpscaledContract(DetectorContract):
    detector_name = "chess-corners"
    detector_options = {"upscale": 2}


class TestForstnerReflectPadContract(DetectorContract):
    detector_name = "chess-corners-forstner"
    detector_options = {"pad_mode": "reflect", "refiner_radius": 3}
