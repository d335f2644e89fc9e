"""Mirror-equivariant training of the convolution stacks (``markerbench train --equivariant d2``).

Why: the single-pass nets' errors are mostly *not* mirror-consistent. A patch and its
mirror image, read and mapped back, give errors that correlate only +0.07, and the 4-view
average (``-tta``) nearly halves the rmse (benchmarks/patch_error_structure.py). An
estimator that is exactly equivariant to the patch's mirror group D2 (left-right,
top-bottom, 180 degrees) has no such part by construction, at one pass.

How: a group convolution over D2 in the regular representation (Cohen & Welling, 2016),
written as weight tying. Every hidden layer has ``C / 4`` orbits of 4 channels, one per
group element; channel ``4 o + g`` of a layer is the ``g``-mirrored copy of orbit ``o``'s
filter, with the input orbits permuted as the group law says. The first layer lifts the
image (its filters are mirrored copies); the output layer projects onto the outputs'
types: the x logit is odd under left-right mirrors (x -> 1 - x after the sigmoid) and
even under top-bottom ones, y the other way round, the confidence invariant (so only the
confidence has a bias). Pointwise activations and per-orbit biases keep equivariance.

The tied weights are plain convolution weights of the catalogue's own shapes, so
``to_plain`` materialises an ordinary ``ConvStack`` with exactly the architecture the
catalogue names (SimpleConv's widths, kernels and Leaky ReLU): the ONNX graph, its cost
and its serving are unchanged; only the weights were trained in the D2-symmetric
subspace (~1/4 of the free parameters).

Mirroring a patch maps pixel ``i`` to ``W - 1 - i`` and a valid convolution commutes
with that as long as every strided layer's windows sit symmetrically
(``(size - kernel) % stride == 0``); that is checked for the 24 x 24 patch.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from ..catalog import PATCH, SPECS
from .models import KERNELS, LEAKY, NARROW, SIMPLE, WIDER, ConvStack

GROUP = 4  # D2: e, left-right (bit 0, flips W), top-bottom (bit 1, flips H), 180 degrees (both)
# Output types: the sign each output takes under the group element with that bit set.
OUTPUT_SIGNS = {"x": (-1.0, 1.0), "y": (1.0, -1.0), "conf": (1.0, 1.0)}


def mirror(t: torch.Tensor, g: int) -> torch.Tensor:
    """``t`` mirrored by group element ``g`` over its last two (H, W) axes."""
    dims = [d for d, bit in ((-1, 1), (-2, 2)) if g & bit]
    return t.flip(dims) if dims else t


def sign(kind: str, g: int) -> float:
    lr, tb = OUTPUT_SIGNS[kind]
    return (lr if g & 1 else 1.0) * (tb if g & 2 else 1.0)


class D2ConvStack(nn.Module):
    """A ConvStack whose weights are tied so that it is exactly D2-equivariant.

    Same interface as ``ConvStack`` (``logits_map``, ``forward_map``, ``logits``,
    ``forward``, ``outputs``); ``to_plain()`` returns the equivalent ``ConvStack``.
    ``channels`` are the plain stack's widths (hidden ones divisible by 4).
    """

    def __init__(self, channels: list[int], kernels: list[int], act: str = "leaky", out_act: str = "sigmoid",
                 strides: list[int] | None = None, size: int = PATCH) -> None:
        super().__init__()
        strides = strides or [1] * len(kernels)
        if channels[0] != 1:
            raise ValueError("D2ConvStack: the input must be one grey channel")
        if any(c % GROUP for c in channels[1:-1]):
            raise ValueError(f"D2ConvStack: hidden widths {channels[1:-1]} must be multiples of {GROUP}")
        if channels[-1] not in (2, 3):
            raise ValueError("D2ConvStack: outputs must be (x, y) or (x, y, confidence)")
        s = size
        for k, st in zip(kernels, strides):
            if (s - k) % st:
                raise ValueError(f"D2ConvStack: a {k}x{k} stride-{st} layer on a {s}x{s} map is not "
                                 "mirror-symmetric ((size - kernel) % stride != 0)")
            s = (s - k) // st + 1
        self.channels, self.kernels, self.strides = list(channels), list(kernels), list(strides)
        self.act, self.out_act, self.outputs = act, out_act, channels[-1]
        self.kinds = ("x", "y", "conf")[: self.outputs]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        n = len(kernels)
        for i, (c_in, c_out, k) in enumerate(zip(channels[:-1], channels[1:], kernels)):
            fan_in = c_in * k * k
            bound = 1.0 / math.sqrt(fan_in)  # nn.Conv2d's default init, on the materialised layer's fan-in
            if i == 0:
                shape = (c_out // GROUP, 1, k, k)
            elif i < n - 1:
                shape = (c_out // GROUP, c_in // GROUP, GROUP, k, k)
            else:
                shape = (c_out, c_in // GROUP, k, k)
            self.weights.append(nn.Parameter(torch.empty(shape).uniform_(-bound, bound)))
            n_bias = c_out // GROUP if i < n - 1 else 1  # the output layer: the confidence only
            self.biases.append(nn.Parameter(torch.empty(n_bias).uniform_(-bound, bound)))

    def layer(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The materialised (weight, bias) of layer ``i``."""
        w, b = self.weights[i], self.biases[i]
        last = i == len(self.kernels) - 1
        if i == 0 and not last:
            full = torch.stack([mirror(w, g) for g in range(GROUP)], dim=1)  # (O, 4, 1, k, k)
            return full.flatten(0, 1), b.repeat_interleave(GROUP)
        if not last:
            o, c, _, k, _ = w.shape
            per_g = [mirror(w[:, :, [g ^ h for h in range(GROUP)]], g).reshape(o, c * GROUP, k, k)
                     for g in range(GROUP)]
            return torch.stack(per_g, dim=1).flatten(0, 1), b.repeat_interleave(GROUP)
        rows = []
        for c, kind in enumerate(self.kinds):
            rows.append(torch.stack([sign(kind, h) * mirror(w[c], h) for h in range(GROUP)], dim=1).flatten(0, 1))
        bias = torch.cat([torch.zeros(self.outputs - 1, dtype=b.dtype), b]) if self.outputs == 3 else torch.zeros(2)
        return torch.stack(rows), bias

    def _act(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(x, LEAKY) if self.act == "leaky" else F.relu(x)

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        n = len(self.kernels)
        for i in range(n):
            w, b = self.layer(i)
            x = F.conv2d(x, w, b, stride=self.strides[i])
            if i < n - 1:
                x = self._act(x)
        return x

    def forward_map(self, x: torch.Tensor) -> torch.Tensor:
        y = self.logits_map(x)
        return torch.sigmoid(y) if self.out_act == "sigmoid" else y

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits_map(x).flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_map(x).flatten(1)

    @torch.no_grad()
    def to_plain(self) -> ConvStack:
        """The ordinary ConvStack computing the same function (what export writes)."""
        plain = ConvStack(self.channels, self.kernels, self.act, self.out_act, self.strides)
        for i, conv in enumerate(plain.convs):
            w, b = self.layer(i)
            conv.weight.copy_(w)
            conv.bias.copy_(b)
        return plain.train(self.training)


# The catalogue architectures that have a D2 form: (widths without outputs, kernels, strides, act, out_act).
D2_ARCHS: dict[str, tuple[list[int], list[int], list[int] | None, str, str]] = {
    "simple": (SIMPLE, KERNELS, None, "leaky", "sigmoid"),
    "wider": (WIDER, KERNELS, None, "leaky", "sigmoid"),
    "narrow": (NARROW, KERNELS, None, "leaky", "sigmoid"),
    "pos": (SIMPLE, KERNELS, None, "leaky", "sigmoid"),
    "pos-wider": (WIDER, KERNELS, None, "leaky", "sigmoid"),
    "s2": ([1, 8, 16, 16], [4, 5, 5, 3], [2, 1, 1, 1], "leaky", "sigmoid"),
    "s2w": ([1, 8, 24, 24], [4, 5, 5, 3], [2, 1, 1, 1], "leaky", "sigmoid"),
}


def build_d2(name: str) -> D2ConvStack:
    """The D2-equivariant form of catalogue model ``name`` (its plain ConvStack's shapes)."""
    spec = SPECS[name]
    if spec.arch not in D2_ARCHS or spec.raw_input:
        raise ValueError(f"--equivariant d2: {name} (arch {spec.arch!r}) has no mirror-equivariant form; "
                         f"archs that do: {', '.join(D2_ARCHS)} (grey input; a Bayer mosaic is not mirror-symmetric)")
    widths, kernels, strides, act, out_act = D2_ARCHS[spec.arch]
    return D2ConvStack(list(widths) + [spec.outputs], list(kernels), act, out_act, strides)
