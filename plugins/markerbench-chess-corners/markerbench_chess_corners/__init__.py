"""markerbench-chess-corners: the chess-corners ChESS X-corner detector (Rust) for markerbench.

Registered through the ``markerbench`` entry point
``chess-corners = "markerbench_chess_corners"``.
"""

from __future__ import annotations

from markerbench import hookimpl

from .errors import ChessCornersError

__all__ = ["ChessCornersError", "__version__", "register_detectors"]
__version__ = "0.1.0"


@hookimpl
def register_detectors() -> list[type]:
    """Return the detector classes: one per chess-corners refiner, patch and frame mode."""
    from .detectors import DETECTORS

    return list(DETECTORS)
