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
            framework default of 1 px. The shipped models are not at the paper's accuracy
            everywhere: single-pass hsmt4ft is ~0.10 px rmse_axis on synthetic-easy test, but
            single clean contract markers land up to 0.34 px off (hsmt4ft), 0.70
            (hsmt4ft-heatmap) and 0.94 (hsmt4ft-pos-relu) (`markerbench check-plugin
            markerbench-hsmt4ft`); the tolerance can be tightened to 0.5 px once they are.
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
    ModelSpec("hsmt4ft-s2-refine", "s2-refine", 3,
              "faster HSMT4FT (beyond the paper), all CNN: hsmt4ft-s2 finds and scores the marker, a ~0.1 M-MAC "
              "refiner net places it from a 12x12 crop around that point; ONNX Runtime",
              fully_conv=False, init_from="hsmt4ft-s2"),
    ModelSpec("hsmt4ft-s2w", "s2w", 3,
              "faster HSMT4FT (beyond the paper): stride-2 4x4 first conv, wider middle (8-24-24), ~0.38 M MACs"),
    ModelSpec("hsmt4ft-medium", "simple", 3,
              "HSMT4FT (SimpleConv) fine-tuned on synthetic-medium (tint, light gradient) mixed half and half "
              "with synthetic-easy, random mirrors, blur from epoch 5 (beyond the paper); ONNX Runtime",
              dataset="synthetic-medium", init_from="hsmt4ft"),
    ModelSpec("hsmt4ft-wider-robust", "wider", 3,
              "HSMT4FT Wider fine-tuned with the flight-test curriculum (blur, noise, glare, low contrast, "
              "perspective, Bayer and JPEG round trips, hard negatives; beyond the paper); ONNX Runtime",
              init_from="hsmt4ft-wider"),
    ModelSpec("hsmt4ft-s2-robust", "s2", 3,
              "faster HSMT4FT (stride-2 first conv, ~0.23 M MACs) fine-tuned with the flight-test curriculum "
              "(beyond the paper); ONNX Runtime", init_from="hsmt4ft-s2"),
    ModelSpec("hsmt4ft-narrow", "narrow", 3,
              "faster HSMT4FT (beyond the paper): SimpleConv with 8 instead of 16 middle channels; ONNX Runtime"),
)}


@dataclass(frozen=True)
class FrameSpec:
    """A whole-frame detector (paper Sec. III-E, Fig. 7): a network run once over the frame.

    Attributes:
        name: detector name.
        model: stem of the ONNX file it serves (``models/MODEL.onnx``): the patch model's
            own file for the fully convolutional stacks (their ONNX has dynamic H, W), or
            a dedicated whole-frame export.
        base: the catalogue model whose weights it runs.
        stride: the map's stride in pixels (window (j, i) has its top-left at
            (stride*j, stride*i)); None = read it from the model's manifest.
        description: one line for ``markerbench list``.
        defaults: option defaults that differ from the shared ones (``frame_detector.FRAME_OPTIONS``),
            chosen by measurement (benchmarks/frame_accuracy.py).
    """

    name: str
    model: str
    base: str
    stride: int | None
    description: str
    defaults: tuple[tuple[str, object], ...] = ()


FRAME_SPECS: dict[str, FrameSpec] = {s.name: s for s in (
    FrameSpec("hsmt4ft-frame", "hsmt4ft", "hsmt4ft", 1,
              "HSMT4FT run once over the whole frame (valid convs, dynamic H x W ONNX): every 24x24 window at "
              "stride 1, peak NMS, confidence-weighted refinement, cornerSubPix on each detection"),
    FrameSpec("hsmt4ft-s2-frame", "hsmt4ft-s2", "hsmt4ft-s2", 2,
              "faster HSMT4FT (stride-2 first conv) run once over the whole frame: 24x24 windows at stride 2, "
              "peak NMS, confidence-weighted refinement, cornerSubPix on each detection"),
    FrameSpec("mixed-centroid-frame", "mixed-centroid-frame", "mixed-centroid", None,
              "Mixed Centroid as a whole-frame network (convs over the frame, pooled soft centroids per 24x24 "
              "window, FC layers as 1x1 convs); peak NMS, confidence-weighted refinement, cornerSubPix on each "
              "detection", (("refine", "centred"),)),
    # The robust frames' last stage: the saddle fit, chosen on store-separation's tune split
    # (20 frames, 340 markers) with
    #   python plugins/markerbench-hsmt4ft/benchmarks/frame_accuracy.py --frames 20 \
    #       --sets store-separation --detectors hsmt4ft-s2-robust-frame,hsmt4ft-wider-robust-frame --grid --no-variants
    # and checked on secchi-frames' (the same with --frames 30 --sets secchi-frames). At the F1-best
    # threshold (rmse@t) the saddle fit's RMSE was 0.50-0.58x that of cornerSubPix's best window and
    # max_shift (store-separation: 0.042 vs 0.074 px for s2-robust, 0.043 vs 0.077 for wider-robust),
    # and the toolkit's fit settings with max_shift 3 px were within 0.002 px of the grid's best
    # (0.006 px on secchi-frames), so they are kept.
    FrameSpec("hsmt4ft-s2-robust-frame", "hsmt4ft-s2-robust", "hsmt4ft-s2-robust", 2,
              "hsmt4ft-s2-robust (stride-2 HSMT4FT fine-tuned with the flight-test curriculum) run once over the "
              "whole frame: 24x24 windows at stride 2, peak NMS, confidence-weighted refinement, saddle-point fit "
              "on each detection", (("subpix", "saddle"),)),
    FrameSpec("hsmt4ft-wider-robust-frame", "hsmt4ft-wider-robust", "hsmt4ft-wider-robust", 1,
              "hsmt4ft-wider-robust (HSMT4FT Wider fine-tuned with the flight-test curriculum) run once over the "
              "whole frame: every 24x24 window at stride 1, peak NMS, confidence-weighted refinement, saddle-point "
              "fit on each detection", (("subpix", "saddle"),)),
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
