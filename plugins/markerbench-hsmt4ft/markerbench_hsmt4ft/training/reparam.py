"""Batch-normalised training of a plain ConvStack, folded back into it for export.

Why: the single-pass nets' error comes down slowly even on a fixed training set
(benchmarks/capacity_probe.py), which points at optimisation, not capacity. Batch
normalisation after each hidden convolution is the standard conditioning aid; after
training, each BN is an affine map per channel and folds into its convolution
(w' = w * g / s, b' = (b - m) * g / s + beta with the running mean m and std s), so the
exported network is exactly the catalogue's ConvStack.

``from_plain`` starts from a trained stack with each BN initialised to undo the
normalisation on calibration data (gamma = running std, beta = running mean), so the
function is unchanged at the start of a fine-tune.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .models import LEAKY, ConvStack


class BNConvStack(nn.Module):
    """A ConvStack with BatchNorm2d after every hidden convolution (before the activation)."""

    def __init__(self, plain: ConvStack, momentum: float = 0.01) -> None:
        super().__init__()
        self.convs = plain.convs
        self.act, self.out_act, self.outputs = plain.act, plain.out_act, plain.outputs
        self.bns = nn.ModuleList(nn.BatchNorm2d(c.out_channels, momentum=momentum) for c in self.convs[:-1])

    @torch.no_grad()
    def calibrate(self, x: torch.Tensor) -> None:
        """Set every BN's running statistics from ``x`` and its affine map to their inverse."""
        h = x
        for i, conv in enumerate(self.convs[:-1]):
            h = conv(h)
            bn = self.bns[i]
            mean, var = h.mean(dim=(0, 2, 3)), h.var(dim=(0, 2, 3), unbiased=False)
            bn.running_mean.copy_(mean)
            bn.running_var.copy_(var)
            bn.weight.copy_(torch.sqrt(var + bn.eps))
            bn.bias.copy_(mean)
            h = F.leaky_relu(h, LEAKY) if self.act == "leaky" else F.relu(h)

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if i < len(self.convs) - 1:
                x = self.bns[i](x)
                x = F.leaky_relu(x, LEAKY) if self.act == "leaky" else F.relu(x)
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
        """The ConvStack with each BN (running statistics) folded into its convolution."""
        c0 = self.convs
        plain = ConvStack([c0[0].in_channels] + [c.out_channels for c in c0], [c.kernel_size[0] for c in c0],
                          self.act, self.out_act, [c.stride[0] for c in c0])
        for i, (src, dst) in enumerate(zip(self.convs, plain.convs)):
            w, b = src.weight.clone(), src.bias.clone()
            if i < len(self.bns):
                bn = self.bns[i]
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                w = w * scale.view(-1, 1, 1, 1)
                b = (b - bn.running_mean) * scale + bn.bias
            dst.weight.copy_(w)
            dst.bias.copy_(b)
        return plain.train(self.training)
