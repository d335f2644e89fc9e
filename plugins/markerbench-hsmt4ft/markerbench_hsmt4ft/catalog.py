"""The model catalogue: every HSMT4FT-family network this plugin can train, export and serve.

Pure Python (no torch, no onnxruntime): the detectors, the training code and the
commands all read it. A *variant* is a converted copy of a trained model
(``hsmt4ft-fp16``, ``hsmt4ft-int8``) that is its own detector with its own manifest.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent / "models"
PATCH = 24
VARIANTS = ("fp16", "int8")


@dataclass(frozen=True)
class ModelSpec:
    """One trainable network.

    Attributes:
        name: detector / registry name.
        arch: key of the torch module in ``training.models``.
        outputs: 3 (x, y, confidence) or 2 (position-only).
        description: one line for ``markerbench list``.
        dataset: default training (and evaluation) dataset.
        raw_input: takes a raw Bayer mosaic.
        fully_conv: the stack is convolutional end to end, so the ONNX file gets
            dynamic H and W (whole-frame use, paper Sec. III-E).
        init_from: suggested transfer source (a position-only net), or None.
        tolerance_px: declared ``position_tolerance_px`` for the contract checks: the
            framework default of 1 px. The models shipped so far are not trained to the
            paper's accuracy (hsmt4ft: test rmse_axis 0.148 px, one clean contract marker
            0.62 px off); tighten this to 0.5 px once they are (issue 3).
    """

    name: str
    arch: str
    outputs: int
    description: str
    dataset: str = "synthetic-easy"
    raw_input: bool = False
    fully_conv: bool = True
    init_from: str | None = None
    tolerance_px: float = 1.0

    @property
    def position_only(self) -> bool:
        return self.outputs == 2


SPECS: dict[str, ModelSpec] = {s.name: s for s in (
    ModelSpec("hsmt4ft", "simple", 3,
              "HSMT4FT (the paper's SimpleConv): 6 valid convs, Leaky ReLU, sigmoid x/y/confidence; ONNX Runtime",
              init_from="hsmt4ft-pos"),
    ModelSpec("hsmt4ft-wider", "wider", 3,
              "HSMT4FT Wider: SimpleConv with a 64-channel first stage; sigmoid x/y/confidence; ONNX Runtime",
              init_from="hsmt4ft-pos-wider"),
    ModelSpec("hsmt4ft-pos-relu", "pos-relu", 2,
              "position-only SimpleConv with ReLU and a linear output (the authors' first net); constant score"),
    ModelSpec("hsmt4ft-pos", "pos", 2,
              "position-only SimpleConv, Leaky ReLU + sigmoid; constant score (patch mode, positives only)"),
    ModelSpec("hsmt4ft-pos-wider", "pos-wider", 2,
              "position-only HSMT4FT Wider, Leaky ReLU + sigmoid; constant score (patch mode, positives only)"),
    ModelSpec("mixed-centroid", "centroid", 3,
              "Mixed Centroid: 3 same-padded convs, exp, per-channel soft centroids, 2 FC layers; ONNX Runtime",
              fully_conv=False),
    ModelSpec("mixed-centroid-bayer", "centroid-bayer", 3,
              "Mixed Centroid for raw Bayer input: stride-2 first conv + bilinear x2 upsampling; ONNX Runtime",
              dataset="synthetic-bayer", raw_input=True, fully_conv=False),
    ModelSpec("hsmt4ft-heatmap", "heatmap", 3,
              "multi-task HSMT4FT: SimpleConv trained with an extra sigma-2 Gaussian heatmap head; x/y/conf served"),
    ModelSpec("hsmt4ft-s2", "s2", 3,
              "faster HSMT4FT (beyond the paper): stride-2 4x4 first conv, 4 layers, ~0.23 M MACs; ONNX Runtime"),
    ModelSpec("hsmt4ft-narrow", "narrow", 3,
              "faster HSMT4FT (beyond the paper): SimpleConv with 8 instead of 16 middle channels; ONNX Runtime"),
)}


def base_name(name: str) -> tuple[str, str | None]:
    """``hsmt4ft-int8`` -> (``hsmt4ft``, ``int8``); a plain model name -> (name, None)."""
    for v in VARIANTS:
        if name.endswith("-" + v) and name[: -len(v) - 1] in SPECS:
            return name[: -len(v) - 1], v
    return name, None


def spec_of(name: str) -> ModelSpec:
    base, _ = base_name(name)
    if base not in SPECS:
        raise KeyError(f"unknown HSMT4FT model {name!r}; models: {', '.join(SPECS)}")
    return SPECS[base]


def all_names() -> list[str]:
    """Every detector name this plugin could serve (models and their variants)."""
    return [n for s in SPECS.values() for n in (s.name, *(f"{s.name}-{v}" for v in VARIANTS))]


def onnx_path(name: str, models_dir: Path | None = None) -> Path:
    return (models_dir or MODELS_DIR) / f"{name}.onnx"


def manifest_path(name: str, models_dir: Path | None = None) -> Path:
    return (models_dir or MODELS_DIR) / f"{name}.json"
