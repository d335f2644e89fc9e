"""Mixed-precision training on the CPU (``markerbench train --precision bf16``).

Why: on CPUs with AMX or AVX-512 BF16 (Sapphire Rapids and later Xeons, Zen 4), oneDNN runs
bfloat16 convolutions several times faster than fp32. The wide early convolutions carry
nearly all of a stack's multiply-adds (hsmt4ft-wider: 64->32 5x5 alone is 84 % of its
19.7 M MACs), so those run in bf16 and the rest stays fp32:

- bf16 keeps 8 significant bits. Rounding the *output* logits moves a marker by about
  0.03 px, the size of the errors being trained away. So the last two convolutions, which
  map straight into the coordinates and cost a few per cent of the MACs, stay fp32. With the
  shipped hsmt4ft-wider weights, bf16 in every layer moved the positions by 0.024 px rms,
  bf16 in the first three by 0.003 px (8,000 tune samples; the figures are in the plugin
  README).
- Only the forward pass of training changes. Weights, gradients and Adam's moments stay
  fp32, validation and export run fp32, so best.pt and the ONNX file are ordinary fp32
  networks scored the ordinary way.
- Activations are kept channels-last (NHWC), the layout oneDNN's bf16 kernels use without
  re-ordering.
"""

from __future__ import annotations

import torch
from torch import nn

PRECISIONS = ("fp32", "bf16")
FP32_TAIL = 2  # the last convolutions, which stay fp32 (see above)


def bf16_layers(model: nn.Module) -> tuple[int, ...]:
    """The convolutions of ``model`` that ``--precision bf16`` runs in bf16."""
    from .models import ConvStack

    if type(model) is not ConvStack:
        raise ValueError(f"--precision bf16 is offered for the plain convolution stacks (SimpleConv family); "
                         f"{type(model).__name__} is not one")
    n = len(model.convs)
    if n <= FP32_TAIL:
        raise ValueError(f"--precision bf16: a stack of {n} convolutions has none before its fp32 tail")
    return tuple(range(n - FP32_TAIL))


def set_precision(model: nn.Module, precision: str) -> nn.Module:
    """Switch ``model``'s training forward to ``precision``; returns the model."""
    if precision not in PRECISIONS:
        raise ValueError(f"--precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    layers = bf16_layers(model) if precision == "bf16" else ()
    model.low_precision_layers = layers  # type: ignore[attr-defined]
    if layers:
        model.to(memory_format=torch.channels_last)
    return model


def cpu_has_bf16() -> bool:
    """Whether this CPU has bf16 matrix or vector units (else bf16 is emulated and slow)."""
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return " amx_bf16" in flags or " avx512_bf16" in flags
