"""``synthetic-easy-vector``: synthetic-easy's markers drawn by a second, independent rasteriser (a test set).

A renderer-shift test. The marker parameters come from the same sampler as synthetic-easy
(``distributions.sample_easy``), the negatives, noise model, patch size and layout are
synthetic-easy's (``datasets.py``), but the positives are rasterised by matplotlib's Agg
(``vector_render``) instead of the exact box filter. A detector that learned markers
loses little going from synthetic-easy to this set; one that learned the exact
renderer's quirks loses more.

It is a test set only: splits ``tune`` (thresholds are chosen there) and ``test``; there
is no ``train`` split. Its random draws come from their own stream,
``SeedSequence((seed, split key, block, STREAM))``, so no seed reproduces synthetic-easy's
markers: it is another draw of the same distribution.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from markerbench.dataset import SPLIT_KEYS, Chunk
from markerbench.errors import UsageError
from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.datasets import (
    BLOCK_SIZE, CONSTANT_FRACTION, KIND_CONSTANT, KIND_PHOTO, KIND_POSITIVE, NOISE_MAX, SyntheticEasy,
    _SyntheticPatches, checksums, manifest_path,
)
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.negatives import PHOTOS, SCALES, crop_photos, photo_checksums
from markerbench.datasets.synthetic.vector_render import ARC_VERTICES, SUPERSAMPLE, render_vector_batch

#: The splits this set has; thresholds are chosen on tune, scores taken on test.
VECTOR_SPLITS = ("tune", "test")
#: Last entry of every block's seed sequence: keeps this set's draws apart from synthetic-easy's.
STREAM = 0x56454354  # "VECT"


def vector_block_rng(seed: int, split: str, block: int) -> np.random.Generator:
    """The random generator of block ``block`` of ``split``: its own stream, disjoint from ``block_rng``'s."""
    return np.random.default_rng(np.random.SeedSequence((int(seed), SPLIT_KEYS[split], int(block), STREAM)))


class SyntheticEasyVector(_SyntheticPatches):
    """synthetic-easy's distribution, negatives and noise, positives rasterised by Agg; tune and test only.

    No ``crlb_per_sample`` (the base's None): the bound is derived for the exact renderer.
    """

    name: ClassVar[str] = "synthetic-easy-vector"
    description: ClassVar[str] = ("synthetic-easy drawn by a second rasteriser (matplotlib Agg): a renderer-shift "
                                  "test set (tune and test splits only); half negatives")
    distribution: ClassVar[dict[str, Any]] = SyntheticEasy.distribution

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        """``n`` markers from synthetic-easy's sampler: MarkerParams of (n,) fields and (n,) meta columns."""
        return dist.sample_easy(rng, n)

    def check_split(self, split: str) -> None:
        """UsageError unless ``split`` is tune or test (there is no train split)."""
        if split not in VECTOR_SPLITS:
            raise UsageError(f"dataset {self.name}: unknown split {split!r}; it is a test set with splits "
                             f"{', '.join(VECTOR_SPLITS)} only (train on synthetic-easy)")

    def describe(self) -> dict[str, Any]:
        """What a report records: synthetic-easy's fields plus the renderer and the splits."""
        out = super().describe()
        out.update({"splits": list(VECTOR_SPLITS), "train_split": False, "purpose": "test set only (renderer shift)",
                    "rendering": _RENDERING})
        return out

    def _block(self, split: str, k: int, count: int) -> Chunk:
        """The first ``count`` samples of block ``k``; the draws do not depend on ``count``.

        synthetic-easy's block, draw for draw, with this set's own generator and renderer.
        """
        rng = vector_block_rng(self.seed, split, k)
        h, w = self.shape
        half = BLOCK_SIZE // 2
        # Fixed draw order (synthetic-easy's): kinds, markers, crops, constants, noise amplitudes, noise.
        constant = rng.random(half) < CONSTANT_FRACTION
        params, mmeta = self.sample_markers(rng, half)
        crops, photo = crop_photos(rng, half, self.shape)
        level = rng.uniform(0, 255, half)
        amp = rng.uniform(0, NOISE_MAX, BLOCK_SIZE)[:count]
        noise = rng.random((count, h, w), dtype=np.float32)

        n_pos = (count + 1) // 2  # positives at even positions
        n_neg = count // 2
        images = np.empty((count, h, w), dtype=np.float32)
        images[0::2] = render_vector_batch(params[:n_pos], self.shape)
        neg = crops[:n_neg]
        neg[constant[:n_neg]] = level[:n_neg][constant[:n_neg], None, None]
        images[1::2] = neg

        noise *= 2
        noise -= 1
        noise *= amp.astype(np.float32)[:, None, None]
        images += noise
        np.clip(images, 0, 255, out=images)
        np.rint(images, out=images)

        meta: dict[str, np.ndarray] = {}
        for key, col in mmeta.items():
            full = np.full(count, np.nan)
            full[0::2] = col[:n_pos]
            meta[key] = full
        meta["noise"] = amp
        kind = np.zeros(count, dtype=np.int8)
        kind[1::2] = np.where(constant[:n_neg], KIND_CONSTANT, KIND_PHOTO)
        meta["negative_kind"] = kind
        photo_col = np.full(count, -1, dtype=np.int16)
        photo_col[1::2] = np.where(constant[:n_neg], -1, photo[:n_neg])
        meta["photo"] = photo_col
        empty = np.zeros((0, 2))
        points = [np.array([[meta["x"][i], meta["y"][i]]]) if i % 2 == 0 else empty for i in range(count)]
        start = k * BLOCK_SIZE
        return Chunk(index=np.arange(start, start + count, dtype=np.int64), images=images.astype(np.uint8),
                     points=points, ids=None, meta=meta)

    def manifest(self) -> dict[str, Any]:
        """Everything that pins this dataset's bytes, with checksums of the first block of tune and test."""
        cls = type(self)
        return {
            "name": cls.name,
            "version": cls.version,
            "mode": cls.mode,
            "description": cls.description,
            "default_seed": cls.default_seed,
            "coordinates": "(x, y) px, origin at the centre of the top-left pixel",
            "shape": list(cls.shape),
            "block_size": BLOCK_SIZE,
            "splits": list(VECTOR_SPLITS),
            "layout": (f"sample i has a marker iff i is even; block k uses SeedSequence((seed, split key, k, "
                       f"{STREAM})), split keys {', '.join(f'{s}={SPLIT_KEYS[s]}' for s in VECTOR_SPLITS)}"),
            "rendering": _RENDERING,
            "distribution": cls.distribution,
            "negatives": {
                "constant_fraction": CONSTANT_FRACTION,
                "constant_level": [0, 255],
                "photo_scales": list(SCALES),
                "photos": photo_checksums(),
                "photo_order": list(PHOTOS),
            },
            "noise": {"amplitude_grey": [0, NOISE_MAX], "pixel": "U(-a, a)", "applied_to": "every sample"},
            "meta_codes": {"negative_kind": {"positive": KIND_POSITIVE, "photo": KIND_PHOTO,
                                             "constant": KIND_CONSTANT},
                           "photo": "2 * photo_order index + scale index; -1 if none"},
            "checksums": {split: checksums(self.iter_chunks(split, BLOCK_SIZE), self.seed) for split in VECTOR_SPLITS},
        }


_RENDERING = (f"matplotlib Agg anti-aliased polygons (markerbench.datasets.synthetic.vector_render): a "
              f"{4 * ARC_VERTICES}-gon of area pi for the disc, {SUPERSAMPLE}x supersampling, box downsampling")


def write_manifest() -> Path:
    """Regenerate ``<data>/synthetic-easy-vector/v<version>.json``.

    Run: ``python -m markerbench.datasets.synthetic.vector_easy``.
    """
    path = manifest_path(SyntheticEasyVector)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(SyntheticEasyVector().manifest(), indent=2) + "\n")
    return path


if __name__ == "__main__":
    print(write_manifest())
