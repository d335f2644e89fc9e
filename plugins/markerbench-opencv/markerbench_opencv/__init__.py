"""markerbench-opencv: OpenCV baselines for markerbench (Harris, Shi-Tomasi, SIFT, cornerSubPix, ArUco, ChArUco).

Registered through the ``markerbench`` entry point ``opencv = "markerbench_opencv"``.
"""

from __future__ import annotations

from markerbench import hookimpl

__version__ = "0.1.0"


@hookimpl
def register_detectors() -> list[type]:
    """Return the OpenCV detector classes: the patch baselines, then the frame-mode ones."""
    from .aruco import Aruco, ArucoApriltag, ArucoContour, ArucoSubpix
    from .charuco import Charuco
    from .corner_subpix import CornerSubPix, OracleCornerSubPix
    from .frame_subpix import HarrisSubpix, ShiTomasiSubpix
    from .harris import Harris
    from .saddle import ShiTomasiSaddle, ShiTomasiSaddleFrame
    from .shi_tomasi import ShiTomasi
    from .sift import Sift

    return [Harris, ShiTomasi, Sift, CornerSubPix, OracleCornerSubPix, ShiTomasiSaddle,
            ShiTomasiSubpix, HarrisSubpix, ShiTomasiSaddleFrame,
            Aruco, ArucoSubpix, ArucoContour, ArucoApriltag, Charuco]
