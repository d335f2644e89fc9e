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
    """One detector per ONNX file in ``models/`` (none is registered for a missing file), the
    saddle-refined hybrids of those present, plus the whole-frame detectors whose model files
    are present."""
    from .frame_detector import shipped_frame_detectors
    from .onnx_detector import shipped_detectors
    from .saddle_refine import shipped_saddle_detectors

    classes = [*shipped_detectors(), *shipped_saddle_detectors(), *shipped_frame_detectors()]
    for cls in classes:  # set per class: variants (tta, fp16, hybrids) are built from their parent's class
        cls.paper_row = PAPER_ROWS.get(cls.name)
        cls.paper_difference = CNN_FPS_DIFFERENCE if cls.paper_row else None
    return classes


#: The paper's Table I rows these networks reproduce (the exported fp32 networks only).
PAPER_ROWS = {"hsmt4ft": "HSMT4FT", "mixed-centroid": "Mixed Centroid", "hsmt4ft-wider": "HSMT4FT Wider"}
CNN_FPS_DIFFERENCE = ("CNN FPS: the paper measured its CNNs with OpenVINO on an integrated GPU in fp16, batch 32; "
                      "here on this machine's CPU.")


@hookimpl
def register_datasets() -> list[type]:
    """synthetic-easy-anybg and synthetic-bayer-anybg (the background over the whole grey range)."""
    from .datasets import plugin_datasets

    return plugin_datasets()


@hookimpl
def register_commands(subparsers: Any) -> None:
    from .commands import add_commands

    add_commands(subparsers)
