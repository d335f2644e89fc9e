"""Training data streamed from markerbench's generators (never the whole set in memory).

Epoch e of a run with S samples per epoch reads train samples [e*S, (e+1)*S) (the
dataset's ``start`` offset), so every epoch sees fresh images and a resumed run sees
the same ones. Validation is the first N samples of the ``tune`` split: held out from
training (other seed stream) and from ``test``.

Targets: x, y normalised to the patch in pixel-edge units, (x_px + 0.5) / W; P = 1
for a marker (or the dataset's soft ``confidence`` meta column where it has one), 0
for a negative (real-photo crops and constant images, from the dataset), whose
position target is (0.5, 0.5) and masked in the loss.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Iterator

import numpy as np
import torch

import markerbench

HEATMAP_SIGMA = 2.0


@dataclass
class Batch:
    x: torch.Tensor  # (B, 1, H, W) float32 in [0, 1]
    xy: torch.Tensor  # (B, 2) normalised targets
    p: torch.Tensor  # (B,) confidence targets
    xy_px: torch.Tensor  # (B, 2) pixel-centre coordinates (NaN for negatives)
    # (B,) bool: True where a curriculum augmented the sample (its clean share stays False);
    # None outside a named curriculum. Picks the samples a robust position loss applies to.
    augmented: torch.Tensor | None = None


def chunk_tensors(chunk: markerbench.dataset.Chunk, positives_only: bool = False) -> Batch:
    images = np.asarray(chunk.images)
    n, h, w = images.shape
    has = chunk.has_marker
    xy_px = np.full((n, 2), np.nan)
    for i, pts in enumerate(chunk.points):
        if len(pts):
            xy_px[i] = pts[0]
    p = has.astype(np.float32)
    conf = chunk.meta.get("confidence")
    if conf is not None:
        p = np.where(has, np.nan_to_num(np.asarray(conf, dtype=np.float32), nan=1.0), 0.0).astype(np.float32)
    xy = np.where(has[:, None], (xy_px + 0.5) / np.array([w, h]), 0.5).astype(np.float32)
    keep = has if positives_only else np.ones(n, bool)
    x = torch.from_numpy(images[keep]).float().div_(255.0).unsqueeze(1)
    return Batch(x, torch.from_numpy(xy[keep]), torch.from_numpy(p[keep]), torch.from_numpy(xy_px[keep]))


def gaussian_heatmap(xy_px: torch.Tensor, size: tuple[int, int], sigma: float = HEATMAP_SIGMA) -> torch.Tensor:
    """(B, H, W) Gaussian of ``sigma`` px at each centre (pixel-centre coordinates); zeros for NaN."""
    h, w = size
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    valid = torch.isfinite(xy_px[:, 0])
    c = torch.nan_to_num(xy_px.float(), nan=-1e4)
    r2 = (xx[None] - c[:, 0, None, None]) ** 2 + (yy[None] - c[:, 1, None, None]) ** 2
    return torch.exp(-r2 / (2 * sigma * sigma)) * valid[:, None, None].float()


def dataset(name: str, seed: int | None = None) -> markerbench.Dataset:
    return markerbench.get_dataset(name, seed=seed)


class TrainStream:
    """Mini-batches of one epoch: fresh train samples, shuffled within chunks.

    Shuffling uses a generator seeded by (seed, epoch, chunk number) and ``skip`` drops
    the first batches (resume in the middle of an epoch), so the batches are the same
    whether or not the run was interrupted. With ``mix``, half of the epoch's samples come
    from that second dataset (its own train range for the epoch), and each chunk of the
    two is shuffled together, so every batch holds both.
    """

    def __init__(self, ds: markerbench.Dataset, epoch: int, samples: int, batch_size: int, seed: int,
                 positives_only: bool = False, chunk_size: int = 8192, mix: markerbench.Dataset | None = None) -> None:
        self.ds, self.epoch, self.samples = ds, epoch, samples
        self.batch_size, self.seed, self.positives_only = batch_size, seed, positives_only
        self.chunk_size = max(batch_size, (chunk_size // batch_size) * batch_size)
        self.mix = mix

    def batches_per_epoch(self) -> int:
        per = self.samples // 2 if self.positives_only else self.samples
        return -(-per // self.batch_size)

    def __iter__(self) -> Iterator[Batch]:
        return self.iterate(0)

    def _chunks(self) -> Iterator[Batch]:
        if self.mix is None:
            for chunk in self.ds.iter_chunks("train", self.samples, self.chunk_size, start=self.epoch * self.samples):
                yield chunk_tensors(chunk, self.positives_only)
            return
        n_mix = self.samples // 2
        n_main = self.samples - n_mix
        half = max(1, self.chunk_size // 2)
        main = self.ds.iter_chunks("train", n_main, half, start=self.epoch * n_main)
        other = self.mix.iter_chunks("train", n_mix, half, start=self.epoch * n_mix)
        for a, b in itertools.zip_longest(main, other):
            parts = [chunk_tensors(c, self.positives_only) for c in (a, b) if c is not None]
            yield Batch(*(torch.cat([getattr(q, f) for q in parts]) for f in ("x", "xy", "p", "xy_px")))

    def iterate(self, skip: int = 0) -> Iterator[Batch]:
        k = 0
        for ci, b in enumerate(self._chunks()):
            nb = -(-len(b.x) // self.batch_size)
            if k + nb <= skip:  # the whole chunk was trained on before the interruption
                k += nb
                continue
            g = torch.Generator().manual_seed(hash_seed(self.seed, self.epoch, ci))
            order = torch.randperm(len(b.x), generator=g)
            for s in range(0, len(order), self.batch_size):
                if k >= skip:
                    idx = order[s : s + self.batch_size]
                    yield Batch(b.x[idx], b.xy[idx], b.p[idx], b.xy_px[idx])
                k += 1


def validation_set(ds: markerbench.Dataset, n: int, positives_only: bool = False,
                   mix: markerbench.Dataset | None = None) -> Batch:
    """The first ``n`` samples of the tune split, as one Batch (n is a few thousand); with
    ``mix``, the first n/2 of each dataset's."""
    sources = [(ds, n)] if mix is None else [(ds, n - n // 2), (mix, n // 2)]
    parts = [chunk_tensors(c, positives_only) for d, k in sources for c in d.iter_chunks("tune", k, 4096)]
    return Batch(*(torch.cat([getattr(p, f) for p in parts]) for f in ("x", "xy", "p", "xy_px")))


def hash_seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1, np.uint32)[0])
