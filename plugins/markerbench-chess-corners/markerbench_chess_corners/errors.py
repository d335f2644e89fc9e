"""The plugin's exception (importable without loading the chess-corners extension)."""

from __future__ import annotations


class ChessCornersError(RuntimeError):
    """The chess-corners library failed (a Rust panic or an error) on an image."""
