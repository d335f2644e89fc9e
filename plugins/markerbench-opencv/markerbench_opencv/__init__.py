"""markerbench-opencv: OpenCV baselines for markerbench (Harris, Shi-Tomasi, SIFT, cornerSubPix).

Registered through the ``markerbench`` entry point ``opencv = "markerbench_opencv"``.
"""

from __future__ import annotations

from markerbench import hookimpl

__version__ = "0.1.0"


@hookimpl
def register_detectors() -> list[type]:
    """Return the OpenCV detector classes."""
    from .corner_subpix import CornerSubPix, OracleCornerSubPix
    from .harris import Harris
    from .shi_tomasi import ShiTomasi
    from .sift import Sift

    return [Harris, ShiTomasi, Sift, CornerSubPix, OracleCornerSubPix]
