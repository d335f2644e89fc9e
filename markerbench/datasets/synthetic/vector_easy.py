"""``synthetic-easy-vector``: synthetic-easy's markers drawn by a second, independent rasteriser (a test set).

A renderer-shift test. The marker parameters come from the same sampler as synthetic-easy
(``distributions.sample_easy``), the negatives, noise model, patch size and layout are
synthetic-easy's (``datasets.py``), but the positives are rasterised by matplotlib's Agg
(``vector_render``) instead of the exact box filter. A detector that learned markers
loses little going from synthetic-easy to this set; one that learned the exact
renderer's quirks loses more.

It is a test set only: splits ``tune`` (thresholds are chosen there) and ``test``; there
is no ``train`` split. By default its random draws come from their own stream,
``SeedSequence((seed, split key, block, STREAM))``, so no seed reproduces synthetic-easy's
markers: it is another draw of the same distribution. With the option ``paired=True`` they
come from synthetic-easy's own stream (``block_rng``) instead: sample i then has exactly
synthetic-easy's marker, negative and noise draws, and differs from synthetic-easy's
sample i only by the rasteriser (a paired comparison, without the draw-to-draw noise).

Everything but the stream and the renderer is synthetic-easy's code
(``datasets._SyntheticPatches``): this module overrides its ``block_generator`` and
``render_markers`` hooks.
"""

from __future__ import annotations

from typing import Any, ClassVar, Mapping

import numpy as np

from markerbench.dataset import SPLIT_KEYS, block_rng
from markerbench.errors import UsageError
from markerbench.options import Option
from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.datasets import SyntheticEasy, _SyntheticPatches
from markerbench.datasets.synthetic.geometry import MarkerParams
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
    options: ClassVar[Mapping[str, Option]] = {
        "paired": Option(False, "draw from synthetic-easy's own stream: its markers, negatives and noise exactly, "
                                "only the rasteriser differs (default: this set's own stream, another draw)", bool),
    }
    splits: ClassVar[tuple[str, ...]] = VECTOR_SPLITS
    rendering: ClassVar[str] = (f"matplotlib Agg anti-aliased polygons (markerbench.datasets.synthetic.vector_render): "
                                f"a {4 * ARC_VERTICES}-gon of area pi for the disc, {SUPERSAMPLE}x supersampling, box "
                                f"downsampling")

    @property
    def paired(self) -> bool:
        """True when the draws are synthetic-easy's (option ``paired``)."""
        return bool(self.config["paired"])

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        """``n`` markers from synthetic-easy's sampler: MarkerParams of (n,) fields and (n,) meta columns."""
        return dist.sample_easy(rng, n)

    def block_generator(self, split: str, k: int) -> np.random.Generator:
        """This set's own stream (``vector_block_rng``), or synthetic-easy's (``block_rng``) when paired."""
        return block_rng(self.seed, split, k) if self.paired else vector_block_rng(self.seed, split, k)

    def render_markers(self, params: MarkerParams, meta: dict[str, np.ndarray]) -> np.ndarray:
        """(B, H, W) float32 grey levels of B markers drawn by Agg (``render_vector_batch``); no light overlay."""
        return render_vector_batch(params, self.shape)

    def check_split(self, split: str) -> None:
        """UsageError unless ``split`` is tune or test (there is no train split)."""
        if split not in VECTOR_SPLITS:
            raise UsageError(f"dataset {self.name}: unknown split {split!r}; it is a test set with splits "
                             f"{', '.join(VECTOR_SPLITS)} only (train on synthetic-easy)")

    def describe(self) -> dict[str, Any]:
        """What a report records: synthetic-easy's fields plus the renderer, the splits and the stream."""
        out = super().describe()
        out.update({"splits": list(VECTOR_SPLITS), "train_split": False, "purpose": "test set only (renderer shift)",
                    "rendering": self.rendering, "paired": self.paired,
                    "stream": "synthetic-easy's (block_rng)" if self.paired else f"its own (STREAM={STREAM})"})
        return out

    def manifest_layout(self) -> dict[str, Any]:
        """The manifest's ``splits`` and ``layout``: which stream each block draws from."""
        stream = ("block_rng(seed, split, k), synthetic-easy's" if self.paired
                  else f"SeedSequence((seed, split key, k, {STREAM}))")
        keys = ", ".join(f"{s}={SPLIT_KEYS[s]}" for s in VECTOR_SPLITS)
        return {"splits": list(VECTOR_SPLITS),
                "layout": f"sample i has a marker iff i is even; block k uses {stream}, split keys {keys}"}
