"""The torch definitions of every HSMT4FT-family network (see ../../shared/paper-notes.md, Models).

Every module maps a float32 (B, 1, 24, 24) image in [0, 1] to ``logits`` (B, C) with
C = 3 (x, y, confidence) or 2 (position-only); ``forward`` applies the output
non-linearity (sigmoid, or identity for the ReLU position-only net). x, y are the
marker centre normalised to the patch in pixel-edge units: x_norm = (x_px + 0.5) / W.

Fully convolutional stacks also offer ``forward_map`` (B, C, H', W') for arbitrary
input sizes (whole-frame use); that is what the ONNX export of those stacks traces, so
the ONNX file has dynamic H and W.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from ..catalog import PATCH, SPECS

LEAKY = 0.01


class ConvStack(nn.Module):
    """Valid convolutions ``channels[i] -> channels[i+1]`` with kernel ``kernels[i]``.

    ``act`` between layers ("leaky" or "relu"); ``out_act`` "sigmoid" or "linear".
    ``strides`` optional per layer. Module names (``convs.0`` ...) are shared by the
    position-only and full nets, so transfer copies weights by name.
    """

    def __init__(self, channels: list[int], kernels: list[int], act: str = "leaky", out_act: str = "sigmoid",
                 strides: list[int] | None = None) -> None:
        super().__init__()
        strides = strides or [1] * len(kernels)
        self.convs = nn.ModuleList(nn.Conv2d(a, b, k, stride=s)
                                   for a, b, k, s in zip(channels[:-1], channels[1:], kernels, strides))
        self.act = act
        self.out_act = out_act
        self.outputs = channels[-1]

    def _act(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(x, LEAKY) if self.act == "leaky" else F.relu(x)

    # Convolutions run in bf16 while training (``precision.py``); empty: all fp32.
    low_precision_layers: tuple[int, ...] = ()

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        low = self.low_precision_layers if self.training else ()
        if low:
            x = x.contiguous(memory_format=torch.channels_last)
        for i, conv in enumerate(self.convs):
            if i in low:
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    x = conv(x)
                x = x.float()
            else:
                x = conv(x)
            if i < len(self.convs) - 1:
                x = self._act(x)
        return x

    def forward_map(self, x: torch.Tensor) -> torch.Tensor:
        y = self.logits_map(x)
        return torch.sigmoid(y) if self.out_act == "sigmoid" else y

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits_map(x).flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_map(x).flatten(1)


SIMPLE = [1, 4, 8, 16, 8, 4]
WIDER = [1, 64, 32, 16, 8, 4]
NARROW = [1, 4, 8, 8, 8, 4]
KERNELS = [3, 5, 5, 5, 5, 6]


def simple_conv(outputs: int = 3, act: str = "leaky", out_act: str = "sigmoid", widths: list[int] = SIMPLE) -> ConvStack:
    return ConvStack(widths + [outputs], KERNELS, act, out_act)


class HeatmapNet(nn.Module):
    """Multi-task HSMT4FT: the SimpleConv trunk (served: x, y, confidence) plus a head,
    used only in training, that reconstructs a sigma-2 px Gaussian heatmap of the centre
    from the trunk's second-layer features (18x18x8 -> same conv -> bilinear to 24x24 ->
    1 channel, sigmoid). The ONNX export serves the x, y, confidence output only."""

    def __init__(self) -> None:
        super().__init__()
        self.trunk = simple_conv(3)
        self.head1 = nn.Conv2d(8, 8, 5, padding=2)
        self.head2 = nn.Conv2d(8, 1, 3, padding=1)
        self.outputs = 3

    def logits_map(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk.logits_map(x)

    def forward_map(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk.forward_map(x)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk.logits(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x)

    def logits_and_heatmap(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = x
        feats = None
        for i, conv in enumerate(self.trunk.convs):
            h = conv(h)
            if i < len(self.trunk.convs) - 1:
                h = F.leaky_relu(h, LEAKY)
            if i == 1:
                feats = h
        assert feats is not None
        m = F.leaky_relu(self.head1(feats), LEAKY)
        m = F.interpolate(m, size=x.shape[-2:], mode="bilinear", align_corners=False)
        heat = torch.sigmoid(self.head2(m))[:, 0]
        return h.flatten(1), heat


def _centroid_init(conv1: nn.Conv2d, conv2: nn.Conv2d, conv3: nn.Conv2d) -> None:
    """The authors' seeding: Bayer-phase selectors, Sobel / corner kernels, identity taps."""
    with torch.no_grad():
        c = conv1.kernel_size[0] // 2
        conv1.weight.mul_(0.1)
        for i, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))[: conv1.out_channels]):
            conv1.weight[i, 0, c + dy - 1 : c + dy + 1, c + dx - 1 : c + dx + 1] += 0.25  # 2x2 phase average
            conv1.weight[i, 0, c, c] += 0.5 if (dy, dx) == (0, 0) else 0.0
        conv1.bias.zero_()
        sob = torch.tensor([[1.0, 2.0, 1.0]]).T @ torch.tensor([[-1.0, 0.0, 1.0]])
        corner = torch.tensor([[1.0, 0.0, -1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 1.0]])
        kernels = [sob, sob.T, corner, -corner, sob + sob.T, sob - sob.T, torch.ones(3, 3) / 9, -torch.ones(3, 3) / 9]
        k2 = conv2.kernel_size[0] // 2
        conv2.weight.mul_(0.1)
        for o in range(conv2.out_channels):
            kern = kernels[o % len(kernels)] / 4.0
            conv2.weight[o, :, k2 - 1 : k2 + 2, k2 - 1 : k2 + 2] += kern
        conv2.bias.zero_()
        k3 = conv3.kernel_size[0] // 2
        conv3.weight.mul_(0.1)
        for o in range(conv3.out_channels):
            conv3.weight[o, o % conv3.in_channels, k3, k3] += 1.0 if o < conv3.in_channels else -1.0
        conv3.bias.zero_()


class MixedCentroid(nn.Module):
    """Mixed Centroid (the authors' ConvNetCompat), ONNX-friendly.

    'same'-padded 5x5 convs 1->4, 4->8 (tanh), 8->16 (Leaky ReLU); then per channel c
    an exponential weight a = exp(h - max_c h) (numerically safe: the max is subtracted
    per channel), its log-sum-exp (log of the plain activation sum), and the soft x- and
    y-centroids sum(a * coord) / sum(a) in normalised pixel-edge units; those 48 values
    -> FC 16 (Leaky ReLU) -> FC 3 (sigmoid). Only reductions and a MatMul: exports to
    ONNX for a fixed 24x24 input (dynamic batch).

    ``bayer=True`` (the authors' ConvNet, for raw Bayer input): the first conv has
    stride 2 and is followed by bilinear x2 upsampling (ONNX Resize).
    """

    def __init__(self, bayer: bool = False, size: int = PATCH) -> None:
        super().__init__()
        self.bayer = bayer
        self.conv1 = nn.Conv2d(1, 4, 5, padding=2, stride=2 if bayer else 1)
        self.conv2 = nn.Conv2d(4, 8, 5, padding=2)
        self.conv3 = nn.Conv2d(8, 16, 5, padding=2)
        self.fc1 = nn.Linear(48, 16)
        self.fc2 = nn.Linear(16, 3)
        self.outputs = 3
        self.size = size
        _centroid_init(self.conv1, self.conv2, self.conv3)
        coord = (torch.arange(size, dtype=torch.float32) + 0.5) / size
        gy, gx = torch.meshgrid(coord, coord, indexing="ij")
        self.register_buffer("coords", torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=1))  # (HW, 2)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(x)
        if self.bayer:
            h = F.interpolate(h, scale_factor=2.0, mode="bilinear", align_corners=False)
        h = torch.tanh(self.conv2(h))
        h = F.leaky_relu(self.conv3(h), LEAKY)
        h = h.flatten(2)  # (B, 16, HW)
        m = h.amax(dim=2, keepdim=True)
        a = torch.exp(h - m)
        s = a.sum(dim=2, keepdim=True)  # >= 1
        cxy = torch.matmul(a, self.coords) / s  # (B, 16, 2)
        lse = (m + torch.log(s)) / 10.0  # log of the activation sum, scaled to O(1)
        return torch.cat([lse.flatten(1), cxy.flatten(1)], dim=1)  # (B, 48)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.leaky_relu(self.fc1(self.features(x)), LEAKY))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


class S2Refine(nn.Module):
    """hsmt4ft-s2 finds the marker; a small convolutional refiner reads a crop around its point.

    ``trunk`` is the s2 stack (frozen: its weights come from a trained hsmt4ft-s2 and give
    the confidence unchanged). Its position picks a ``CROP`` x ``CROP`` window of the
    edge-padded patch, placed so the estimate falls in the window's middle pixel pair;
    ``refine`` (valid 3x3 convs, the last at stride 2, ~0.1 M MACs) regresses the marker
    centre inside that window in pixels. The crop makes the task translation-normalised:
    the refiner only has to read the X-junction within a pixel or so of the middle, which
    a few thousand weights learn far better than a 24x24 net places it absolutely. While
    training, ``jitter_px`` Gaussian noise on the estimate makes the refiner robust to the
    trunk's errors. Outputs: x, y normalised to the patch (linear, not through a sigmoid)
    and the trunk's confidence; ``forward`` applies the sigmoid to the confidence only.
    """

    CROP = 12
    PAD = 6

    def __init__(self, widths: tuple[int, int, int] = (8, 16, 16), jitter_px: float = 0.15) -> None:
        super().__init__()
        self.trunk = ConvStack([1, 8, 16, 16, 3], [4, 5, 5, 3], strides=[2, 1, 1, 1])
        for p in self.trunk.parameters():
            p.requires_grad_(False)
        a, b, c = widths
        self.refine = ConvStack([1, a, b, c, 2], [3, 3, 3, 3], out_act="linear", strides=[1, 1, 2, 1])
        self.jitter_px = jitter_px
        self.outputs = 3

    def train(self, mode: bool = True) -> "S2Refine":
        super().train(mode)
        self.trunk.eval()  # frozen: never in training mode
        return self

    def crop(self, x: torch.Tensor, est_px: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,1,CROP,CROP) windows of the edge-padded patch and their top-left corners in patch px."""
        n, _, h, w = x.shape
        k, pad = self.CROP, self.PAD
        origin = (torch.floor(est_px) - (k // 2 - 1)).clamp(min=-pad, max=min(h, w) + pad - k)
        padded = F.pad(x, (pad, pad, pad, pad), mode="replicate").reshape(n, -1)
        steps = torch.arange(k, dtype=torch.long)
        o = origin.long() + pad
        rows = (o[:, 1:2] + steps).unsqueeze(2)  # (B, k, 1)
        cols = (o[:, 0:1] + steps).unsqueeze(1)  # (B, 1, k)
        index = (rows * (w + 2 * pad) + cols).reshape(n, k * k)
        return torch.gather(padded, 1, index).reshape(n, 1, k, k), origin

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        t = self.trunk.logits(x)
        size = torch.tensor([w, h], dtype=x.dtype)
        est = torch.sigmoid(t[:, :2]) * size - 0.5
        if self.training and self.jitter_px > 0:
            est = est + self.jitter_px * torch.randn_like(est)
        window, origin = self.crop(x, est.detach())
        xy_px = origin + self.refine.logits(window) + (self.CROP / 2 - 0.5)
        return torch.cat([(xy_px + 0.5) / size, t[:, 2:3]], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.logits(x)
        return torch.cat([y[:, :2], torch.sigmoid(y[:, 2:3])], dim=1)


#: Architectures whose x, y outputs are linear (Eq. 3 then uses them without a sigmoid).
LINEAR_XY = ("pos-relu", "s2-refine")


def build(name: str, equivariant: str | None = None) -> nn.Module:
    """A freshly initialised network for catalogue model ``name``; ``equivariant="d2"``:
    its mirror-equivariant weight-tied form (``equivariant.py``)."""
    if equivariant == "d2":
        from .equivariant import build_d2

        return build_d2(name)
    if equivariant is not None:
        raise ValueError(f"--equivariant {equivariant!r}: the only symmetry offered is 'd2' (the patch's mirrors)")
    arch = SPECS[name].arch
    if arch == "simple":
        return simple_conv(3)
    if arch == "wider":
        return simple_conv(3, widths=WIDER)
    if arch == "narrow":
        return simple_conv(3, widths=NARROW)
    if arch == "pos-relu":
        return simple_conv(2, act="relu", out_act="linear")
    if arch == "pos":
        return simple_conv(2)
    if arch == "pos-wider":
        return simple_conv(2, widths=WIDER)
    if arch == "s2":
        # 24 -(4x4, stride 2)-> 11 -(5x5)-> 7 -(5x5)-> 3 -(3x3)-> 1
        return ConvStack([1, 8, 16, 16, 3], [4, 5, 5, 3], strides=[2, 1, 1, 1])
    if arch == "s2w":
        # s2 with 24 instead of 16 middle channels: more capacity at ~1.6x the MACs
        return ConvStack([1, 8, 24, 24, 3], [4, 5, 5, 3], strides=[2, 1, 1, 1])
    if arch == "s2-refine":
        return S2Refine()
    if arch == "heatmap":
        return HeatmapNet()
    if arch == "centroid":
        return MixedCentroid()
    if arch == "centroid-bayer":
        return MixedCentroid(bayer=True)
    raise KeyError(f"no architecture {arch!r}")


def macs(model: nn.Module, size: int = PATCH) -> int:
    """Multiply-adds of one forward pass on a size x size patch (convs and linears)."""
    if hasattr(model, "to_plain"):  # a weight-tied stack costs what its plain form does
        model = model.to_plain()
    total = 0
    hooks = []

    def conv_hook(m: nn.Module, inp: tuple, out: torch.Tensor) -> None:
        nonlocal total
        if isinstance(m, nn.Conv2d):
            total += out.numel() // out.shape[0] * (m.in_channels // m.groups) * math.prod(m.kernel_size)
        elif isinstance(m, nn.Linear):
            total += m.in_features * m.out_features

    for m in model.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            hooks.append(m.register_forward_hook(conv_hook))
    with torch.no_grad():
        if isinstance(model, HeatmapNet):
            model.trunk(torch.zeros(1, 1, size, size))
        else:
            model(torch.zeros(1, 1, size, size))
    for h in hooks:
        h.remove()
    return int(total)


def transfer(dst: nn.Module, src_state: dict[str, torch.Tensor]) -> list[str]:
    """Copy weights of a (position-only) net into ``dst`` by name; return the names copied.

    Equal shapes are copied; a last layer that grows from 2 to 3 outputs gets its first
    two output channels copied (the confidence channel keeps its fresh init), and one that
    shrinks from 3 to 2 keeps the x, y channels (a position-only net from a full one). The heatmap
    net's trunk matches names with the ``trunk.`` prefix. A narrower stack of the same
    depth and kernels is widened function-preservingly instead (``widen``).
    """
    if isinstance(dst, ConvStack):
        names = {k for k in dst.state_dict() if k.startswith("convs.")}
        if any(k in src_state and src_state[k].shape != v.shape for k, v in dst.state_dict().items() if k in names):
            widened = widen(dst, src_state)
            if widened:
                return widened
    own = dst.state_dict()
    copied = []
    for key, value in src_state.items():
        for cand in (key, f"trunk.{key}"):
            if cand not in own:
                continue
            target = own[cand]
            if target.shape == value.shape:
                target.copy_(value)
            elif target.dim() == value.dim() and target.shape[1:] == value.shape[1:] and value.shape[0] < target.shape[0]:
                target[: value.shape[0]].copy_(value)
            elif target.dim() == value.dim() and target.shape[1:] == value.shape[1:] and value.shape[0] > target.shape[0]:
                target.copy_(value[: target.shape[0]])  # a full net's x, y outputs into a position-only net
            else:
                continue
            copied.append(cand)
            break
    dst.load_state_dict(own)
    return copied


def widen(dst: nn.Module, src_state: dict[str, torch.Tensor], seed: int = 0) -> list[str]:
    """Function-preserving widening (Net2WiderNet, Chen et al. 2016) of a narrower ConvStack.

    For stacks with the same depth and kernels whose layers are at least as wide as the
    source's (hsmt4ft -> hsmt4ft-wider): new output channel j of a layer copies source
    channel g(j) (g the identity on the first channels, random beyond), and the next layer
    splits each source channel's input weight among its copies in random positive shares
    that sum to 1, so the wide net computes the narrow one's function exactly (Leaky ReLU
    acts per channel) while the unequal shares give the copies different gradients, which
    breaks their symmetry without the output drift of added noise. Returns the names
    written; [] if the stacks do not correspond.
    """
    own = dst.state_dict()
    names = sorted({k.rsplit(".", 1)[0] for k in own if k.startswith("convs.")}, key=lambda s: int(s.split(".")[1]))
    if not names or any(f"{n}.weight" not in src_state for n in names) or f"convs.{len(names)}.weight" in src_state:
        return []
    gen = torch.Generator().manual_seed(seed)
    written: list[str] = []
    in_map, in_share = torch.arange(1), torch.ones(1)  # the image: one channel, not replicated
    for n in names:
        w_src, b_src = src_state[f"{n}.weight"], src_state[f"{n}.bias"]
        w_dst = own[f"{n}.weight"]
        last = n == names[-1]
        if (w_dst.shape[2:] != w_src.shape[2:] or w_dst.shape[1] != len(in_map)
                or (w_dst.shape[0] < w_src.shape[0] and not last)):
            return []
        out_src = w_src.shape[0]
        if w_dst.shape[0] <= out_src:  # the output layer may keep fewer channels (x, y of x, y, P)
            out_map = torch.arange(w_dst.shape[0])
        else:
            out_map = torch.cat([torch.arange(out_src),
                                 torch.randint(out_src, (w_dst.shape[0] - out_src,), generator=gen)])
        own[f"{n}.weight"] = w_src[out_map][:, in_map] * in_share.view(1, -1, 1, 1).to(w_src.dtype)
        own[f"{n}.bias"] = b_src[out_map].clone()
        written += [f"{n}.weight", f"{n}.bias"]
        raw = 0.5 + torch.rand(len(out_map), generator=gen)  # shares of the next layer's input weight
        total = torch.zeros(out_src).index_add_(0, out_map, raw)
        in_map, in_share = out_map, raw / total[out_map]
    dst.load_state_dict(own)
    return written
