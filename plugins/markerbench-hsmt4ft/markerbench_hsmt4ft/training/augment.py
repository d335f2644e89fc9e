"""Augmentation with kornia, and the curriculum (progressive training) schedule.

Stages (paper Sec. III-D, progressive training): ``easy`` (the generator's images as
they are) -> ``+blur`` (Gaussian blur) -> ``+noise`` (Gaussian noise, salt and pepper)
-> ``+bloom`` (a radial glare added around a random point). Each augmentation hits a
random half of the batch, so clean images stay in every stage. ``bayer`` (for
raw-input models trained on grey data) turns every image into an RGGB mosaic of a
randomly tinted colour version of it.

Named curricula (``--curriculum flight-test``, ``flight.py``) schedule many more
augmentations, each stage ramping in strength by epoch; ``parse_curriculum`` reads either form.

Augmentations draw from torch's global generator; the trainer reseeds it per step
from (seed, epoch, step), so a resumed run draws the same augmentations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from .curricula import FORMS, NAMED, NamedCurriculum

STAGES = ("easy", "blur", "noise", "bloom")


@dataclass(frozen=True)
class Curriculum:
    """Epochs at which blur, noise and bloom start; None = no augmentation at all."""

    starts: tuple[int, int, int] | None = None

    @classmethod
    def parse(cls, text: str, dataset: str, raw: bool = False) -> "Curriculum":
        """``none``, ``auto`` or ``E1,E2,E3``.

        ``auto``: none for ``synthetic-easy`` (the paper's easy-set models, and its
        Table I test, use the easy generator's clean images; its own noise is already
        in the data) and for raw Bayer datasets (blurring a mosaic mixes its colour
        sites; the Bayer generator has its own noise), otherwise blur from epoch 5,
        noise from 10, bloom from 15.
        """
        text = text.strip().lower()
        if text == "none" or (text == "auto" and (dataset == "synthetic-easy" or raw)):
            return cls(None)
        if text == "auto":
            return cls((5, 10, 15))
        try:
            parts = tuple(int(p) for p in text.split(","))
        except ValueError:
            parts = ()
        if len(parts) != 3 or any(p < 0 for p in parts) or list(parts) != sorted(parts):
            raise ValueError(f"curriculum {text!r}: expected {FORMS}")
        return cls(parts)  # type: ignore[arg-type]

    def stage(self, epoch: int) -> str:
        """The stage of ``epoch``: easy, blur, noise or bloom."""
        if self.starts is None:
            return "easy"
        name = "easy"
        for s, start in zip(STAGES[1:], self.starts):
            if epoch >= start:
                name = s
        return name

    def describe(self) -> str:
        """``none`` or ``E1,E2,E3``."""
        return "none" if self.starts is None else ",".join(map(str, self.starts))

    def record(self) -> dict[str, Any]:
        """JSON-able description for checkpoints and manifests (the same keys as a named curriculum's)."""
        stages = [] if self.starts is None else [{"name": n, "start": e, "full_at": e, "ops": [n]}
                                                 for n, e in zip(STAGES[1:], self.starts)]
        return {"name": self.describe(), "stages": stages}


def parse_curriculum(text: str, dataset: str, raw: bool = False) -> Curriculum | NamedCurriculum:
    """``--curriculum``: a named curriculum (``flight-test``) or a ``Curriculum`` form.

    A named one needs grey input: it ends in its own Bayer round trip, and a raw model's
    mosaic would be demosaiced and blurred across its colour sites.
    """
    key = text.strip().lower()
    if key in NAMED:
        if raw:
            raise ValueError(f"curriculum {key!r} is for grey-input models and datasets, not raw Bayer input")
        return NAMED[key]
    return Curriculum.parse(text, dataset, raw)


class Augmenter:
    """Applies the augmentations of a stage to a float (B, 1, H, W) batch in [0, 1]."""

    def __init__(self, bayer: bool = False) -> None:
        import kornia.augmentation as K

        self.bayer = bayer
        self.blur = K.RandomGaussianBlur((5, 5), (0.3, 1.5), p=0.5)
        self.noise = K.RandomGaussianNoise(mean=0.0, std=0.03, p=0.5)
        self.salt = K.RandomSaltAndPepperNoise(amount=(0.005, 0.03), salt_vs_pepper=(0.4, 0.6), p=0.2)

    def __call__(self, x: torch.Tensor, stage: str) -> torch.Tensor:
        level = STAGES.index(stage)
        if level >= 1:
            x = self.blur(x)
        if level >= 2:
            x = self.salt(self.noise(x))
        if level >= 3:
            x = bloom(x)
        if self.bayer:
            x = bayer_mosaic(x)
        return x.clamp(0.0, 1.0)


def bloom(x: torch.Tensor, p: float = 0.3) -> torch.Tensor:
    """A radial glare: + a * exp(-r^2 / (2 s^2)) around a random point, on a fraction p."""
    b, _, h, w = x.shape
    hit = (torch.rand(b) < p).float()
    cx, cy = torch.rand(b) * w, torch.rand(b) * h
    s = 3.0 + torch.rand(b) * 9.0
    a = torch.rand(b) * 0.6 * hit
    yy, xx = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype), indexing="ij")
    r2 = (xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2
    glare = a[:, None, None] * torch.exp(-r2 / (2 * s[:, None, None] ** 2))
    return x + glare[:, None]


def bayer_mosaic(x: torch.Tensor) -> torch.Tensor:
    """Grey (B,1,H,W) -> a random tint (per-channel gains) -> RGGB mosaic (B,1,H,W) via kornia."""
    import kornia.color as C

    b = x.shape[0]
    gains = torch.stack([0.92 + 0.08 * (2 * torch.rand(b) - 1), torch.ones(b), 0.8 + 0.1 * (2 * torch.rand(b) - 1)], 1)
    rgb = x.expand(-1, 3, -1, -1) * gains[:, :, None, None]
    return C.rgb_to_raw(rgb, C.CFA.RG)


def random_mirrors(x: torch.Tensor, xy: torch.Tensor, xy_px: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mirror each image left-right and/or top-bottom with probability 1/2 each, targets mapped.

    A mirrored Secchi disk is again one, so this only removes direction preferences the
    generator has (synthetic-medium's light always comes from the upper half-plane) and
    the network would otherwise learn. Normalised x -> 1 - x; pixel-centre x -> W - 1 - x;
    a negative's (0.5, 0.5) and NaN stay as they are. Draws from torch's global generator.
    """
    b, _, h, w = x.shape
    fx = torch.rand(b) < 0.5
    fy = torch.rand(b) < 0.5
    x = torch.where(fx[:, None, None, None], x.flip(-1), x)
    x = torch.where(fy[:, None, None, None], x.flip(-2), x)
    xy, xy_px = xy.clone(), xy_px.clone()
    xy[fx, 0] = 1.0 - xy[fx, 0]
    xy[fy, 1] = 1.0 - xy[fy, 1]
    xy_px[fx, 0] = (w - 1) - xy_px[fx, 0]
    xy_px[fy, 1] = (h - 1) - xy_px[fy, 1]
    return x, xy, xy_px
