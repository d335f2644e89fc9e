"""Layer-by-layer insertion (paper Sec. III-D): grow a network one convolution at a time.

The paper trains the existing layers for a while, then inserts a new one initialised so
that the activations' mean stays the same and their variance at most grows by a small
factor ("typically two-fold"): normal weights of mean zero, and the centre tap set to 1.

Here the final architecture is built up front. A layer that is not inserted yet is
*held*: it is an identity (centre tap 1 from input channel ``o mod C_in`` to output
channel ``o``, everything else 0; frozen). For a 'same'-padded layer that passes the map
through unchanged; for a valid one it also crops the border, so the held net is the
shallower net with a smaller receptive field. At its epoch the layer is inserted: the
centre taps stay, every weight gets N(0, var / fan_in) noise (var = 1 adds as much
variance as passes through: the paper's two-fold; fan_in = C_in * k * k), and it trains
from then on. Keeping the final shapes from the start means checkpoints, resume, EMA and
export need nothing special.

``--grow 2:10,3:20`` holds convolution 2 until epoch 10 and convolution 3 until epoch 20
(indices count the model's Conv2d layers in order, from 0; a layer that cannot be held is
refused with the list of those that can).
"""

from __future__ import annotations

import torch
from torch import nn


def convs_of(model: nn.Module) -> list[nn.Conv2d]:
    """The model's convolutions in definition order (the indices ``--grow`` uses)."""
    return [m for m in model.modules() if isinstance(m, nn.Conv2d)]


def insertable(model: nn.Module) -> list[int]:
    """Indices of the convolutions that can be held as an identity: square odd kernel,
    stride 1, no groups, and not the output layer of a convolution stack."""
    convs = convs_of(model)
    out_layer = convs[-1] if hasattr(model, "convs") else None  # a ConvStack's last conv is its output
    ok = []
    for i, c in enumerate(convs):
        k = c.kernel_size
        if c is out_layer or k[0] != k[1] or k[0] % 2 == 0 or c.stride != (1, 1) or c.groups != 1:
            continue
        ok.append(i)
    return ok


def parse_grow(spec: str | None, model: nn.Module) -> list[tuple[int, int]]:
    """``"2:10,3:20"`` -> [(2, 10), (3, 20)] (layer index, epoch it is inserted at), checked."""
    if not spec:
        return []
    allowed = insertable(model)
    plan = []
    for part in spec.split(","):
        try:
            layer_s, epoch_s = part.split(":")
            layer, epoch = int(layer_s), int(epoch_s)
        except ValueError:
            raise ValueError(f"--grow {spec!r}: expected LAYER:EPOCH[,LAYER:EPOCH...], e.g. 2:10,3:20") from None
        if layer not in allowed:
            raise ValueError(f"--grow {spec!r}: convolution {layer} cannot be held as an identity; "
                             f"insertable: {allowed}")
        if epoch < 1:
            raise ValueError(f"--grow {spec!r}: layer {layer} must be inserted at epoch 1 or later")
        plan.append((layer, epoch))
    if len({layer for layer, _ in plan}) != len(plan):
        raise ValueError(f"--grow {spec!r}: a layer is named twice")
    return plan


@torch.no_grad()
def identity_(conv: nn.Conv2d) -> None:
    """Centre tap 1 from input channel ``o mod C_in`` to output ``o``; all else 0."""
    conv.weight.zero_()
    c = conv.kernel_size[0] // 2
    for o in range(conv.out_channels):
        conv.weight[o, o % conv.in_channels, c, c] = 1.0
    if conv.bias is not None:
        conv.bias.zero_()


@torch.no_grad()
def insert_(conv: nn.Conv2d, generator: torch.Generator, var: float = 1.0) -> None:
    """The paper's initialisation of an inserted layer: identity centre taps plus zero-mean
    normal noise of variance ``var / fan_in`` on every weight; bias 0."""
    identity_(conv)
    fan_in = conv.in_channels * conv.kernel_size[0] * conv.kernel_size[1]
    noise = torch.randn(conv.weight.shape, generator=generator) * (var / fan_in) ** 0.5
    conv.weight.add_(noise.to(conv.weight.dtype))


def set_held(conv: nn.Conv2d, held: bool) -> None:
    for p in conv.parameters():
        p.requires_grad_(not held)
