"""markerbench-hsmt4ft: the HSMT4FT CNNs (Melo, Maximo, Castro 2022), trained here, served by ONNX Runtime.

Registered through the ``markerbench`` entry point ``hsmt4ft = "markerbench_hsmt4ft"``.
Inference imports only numpy and onnxruntime; ``markerbench train`` / ``export``
(the ``train`` extra) import torch inside their handlers.
"""

from __future__ import annotations

from typing import Any

from markerbench import hookimpl

__version__ = "0.1.0"


@hookimpl
def register_detectors() -> list[type]:
    """One detector per ONNX file in ``models/`` (none is registered for a missing file), plus
    the whole-frame detectors whose model files are present."""
    from .frame_detector import shipped_frame_detectors
    from .onnx_detector import shipped_detectors

    return [*shipped_detectors(), *shipped_frame_detectors()]


@hookimpl
def register_datasets() -> list[type]:
    """synthetic-easy-anybg and synthetic-bayer-anybg (the background over the whole grey range)."""
    from .datasets import plugin_datasets

    return plugin_datasets()


@hookimpl
def register_commands(subparsers: Any) -> None:
    from .commands import add_commands

    add_commands(subparsers)
