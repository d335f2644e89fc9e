"""Whole-frame versions of the patch models (paper Sec. III-E, Fig. 7), in torch, for export.

The valid-convolution stacks (hsmt4ft, hsmt4ft-s2) need nothing here: their
``forward_map`` already is the whole-frame network (the ONNX file has dynamic H, W).

:class:`MixedCentroidFrame` is the Mixed Centroid model rewritten for a whole frame:

* its three 'same'-padded 5x5 convolutions run ONCE over the frame. Inside a 24x24
  patch the patch model pads with zeros at the patch border; on a frame the pixels
  around a window are real image content, so a window's features within 6 px of its
  border (the 13x13 receptive field of three 5x5 convs) differ from the patch model's
  on the same crop. Only at the frame border (and for a frame that *is* one 24x24
  patch) do both see zero padding. The agreement tests say how much that moves the
  outputs.
* per 24x24 window (top-left (s*j, s*i), stride ``s``) the soft-centroid features are
  computed with pooling instead of a per-patch reduction: per channel
  ``a = exp(h - R)`` with R the channel's maximum over the whole frame (see
  ``numeric_range``), the window sums of a, a*X and a*Y by separable 24x24 sum pooling
  (AvgPool (1, 24) then (24, 1), x 576; the row pass of a*Y is Y times the row pass of
  a, so only a and a*X are pooled at full resolution), the soft centroid ``sum(a X) / sum(a)`` minus
  the window origin in the patch model's normalised pixel-edge units
  ``(x - x0 + 0.5) / 24``, and the log-sum ``(R + log sum(a)) / 10``. Sums of
  exponentials are invariant to the reference R, so these are exactly the patch model's
  features computed with the frame's convolution outputs.
* fc1 and fc2 become 1x1 convolutions over the (48, H', W') feature map.

Output: (B, 3, H', W') sigmoid (x, y, confidence), H' = (H - 24) // s + 1, the same
per-window convention as the patch model (x_px = s*j + x*24 - 0.5).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from ..catalog import PATCH
from .models import LEAKY, MixedCentroid

#: Smallest window sum kept (guards log(0) and 0/0 if a window's activations all
#: underflow; cannot happen while ``numeric_range`` < 87, checked at export).
TINY = 1e-30


def numeric_range(model: MixedCentroid) -> float:
    """Upper bound of max(h) - min(h) over any image, per channel, maximised over channels.

    conv3 sees tanh outputs in [-1, 1], so its output lies in b +- sum|w|; after the
    Leaky ReLU the low end is multiplied by 0.01 when negative. While this is below ~87,
    exp(h - R) with R the frame's per-channel maximum stays a normal float32 in every
    window, so no window sum underflows (the reason a global, not per-window, max is safe).
    """
    w = model.conv3.weight.detach().double()
    b = model.conv3.bias.detach().double()
    s = w.abs().sum(dim=(1, 2, 3))
    hi, lo = b + s, b - s
    lo = torch.where(lo < 0, lo * LEAKY, lo)
    hi = torch.where(hi < 0, hi * LEAKY, hi)
    return float((hi - lo).max())


class MixedCentroidFrame(nn.Module):
    """The Mixed Centroid network over a whole frame, windows at stride ``stride``."""

    def __init__(self, patch_model: MixedCentroid, stride: int = 2) -> None:
        super().__init__()
        if patch_model.bayer:
            raise ValueError("the whole-frame Mixed Centroid is for the grey model (not the Bayer one)")
        self.stride = int(stride)
        self.conv1 = patch_model.conv1
        self.conv2 = patch_model.conv2
        self.conv3 = patch_model.conv3
        c = patch_model.conv3.out_channels
        self.channels = c
        w1 = patch_model.fc1.weight.detach()  # (16, 48): [lse_0..15, cx_0, cy_0, cx_1, cy_1, ...]
        order = list(range(c)) + [c + 2 * k for k in range(c)] + [c + 2 * k + 1 for k in range(c)]
        self.fc1 = nn.Conv2d(3 * c, w1.shape[0], 1)
        self.fc2 = nn.Conv2d(w1.shape[0], patch_model.fc2.out_features, 1)
        with torch.no_grad():
            self.fc1.weight.copy_(w1[:, order, None, None])
            self.fc1.bias.copy_(patch_model.fc1.bias)
            self.fc2.weight.copy_(patch_model.fc2.weight[:, :, None, None])
            self.fc2.bias.copy_(patch_model.fc2.bias)

    def conv_features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 16, H, W): the patch model's conv stack run on the whole frame (zero 'same' padding at its border)."""
        h = self.conv1(x)
        h = torch.tanh(self.conv2(h))
        return F.leaky_relu(self.conv3(h), LEAKY)

    def pool_w(self, v: torch.Tensor) -> torch.Tensor:
        """Sum over 24 columns at stride s (average pooling x 24)."""
        return F.avg_pool2d(v, (1, PATCH), stride=(1, self.stride)) * float(PATCH)

    def pool_h(self, v: torch.Tensor) -> torch.Tensor:
        """Sum over 24 rows at stride s."""
        return F.avg_pool2d(v, (PATCH, 1), stride=(self.stride, 1)) * float(PATCH)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv_features(x)
        b, c, hh, ww = h.shape
        ref = h.amax(dim=(2, 3), keepdim=True)  # (B, C, 1, 1): the frame's per-channel max
        a = torch.exp(h - ref)
        xs = torch.arange(ww, dtype=h.dtype, device=h.device).reshape(1, 1, 1, ww)
        ys = torch.arange(hh, dtype=h.dtype, device=h.device).reshape(1, 1, hh, 1)
        # Separable window sums. Y is constant along a row, so the row pass of a*Y is Y
        # times the row pass of a: only a and a*X are pooled at full resolution.
        aw = self.pool_w(a)
        axw = self.pool_w(a * xs)
        sums = self.pool_h(torch.cat([aw, axw, aw * ys], dim=1))
        s_a, s_x, s_y = sums[:, :c], sums[:, c : 2 * c], sums[:, 2 * c :]
        s_a = torch.clamp(s_a, min=TINY)
        ho, wo = s_a.shape[-2:]
        ox = (torch.arange(wo, dtype=h.dtype, device=h.device) * float(self.stride)).reshape(1, 1, 1, wo)
        oy = (torch.arange(ho, dtype=h.dtype, device=h.device) * float(self.stride)).reshape(1, 1, ho, 1)
        cx = (s_x / s_a - ox + 0.5) / float(PATCH)
        cy = (s_y / s_a - oy + 0.5) / float(PATCH)
        lse = (ref + torch.log(s_a)) / 10.0
        return torch.cat([lse, cx, cy], dim=1)  # (B, 48, H', W'), fc1's channel order

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.leaky_relu(self.fc1(self.features(x)), LEAKY))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits_map(x))


def window_reference(patch_model: MixedCentroid, x: torch.Tensor, stride: int) -> torch.Tensor:
    """The definition the frame network implements, computed the slow way (tests, export checks).

    The conv stack runs on the whole frame; then every 24x24 window of its output (stride
    ``stride``) goes through the patch model's own per-patch code (per-window max, the
    coordinate matmul, FC layers). Returns (B, 3, H', W').
    """
    frame = MixedCentroidFrame(patch_model, stride)
    with torch.no_grad():
        h = frame.conv_features(x)
        b, c, hh, ww = h.shape
        s = int(stride)
        ho, wo = (hh - PATCH) // s + 1, (ww - PATCH) // s + 1
        win = h.unfold(2, PATCH, s).unfold(3, PATCH, s)  # (B, C, H', W', 24, 24)
        win = win.permute(0, 2, 3, 1, 4, 5).reshape(b * ho * wo, c, PATCH * PATCH)
        m = win.amax(dim=2, keepdim=True)
        a = torch.exp(win - m)
        ssum = a.sum(dim=2, keepdim=True)
        cxy = torch.matmul(a, patch_model.coords) / ssum
        lse = (m + torch.log(ssum)) / 10.0
        feats = torch.cat([lse.flatten(1), cxy.flatten(1)], dim=1)
        out = torch.sigmoid(patch_model.fc2(F.leaky_relu(patch_model.fc1(feats), LEAKY)))
        return out.reshape(b, ho, wo, -1).permute(0, 3, 1, 2).contiguous()
