"""The dataset contract: named, versioned, seeded, split datasets streamed in chunks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterator, Mapping

import numpy as np

from markerbench.errors import UsageError
from markerbench.options import Option, resolve_options

SPLITS = ("train", "tune", "test")
# Disjoint seed streams per split: SeedSequence((seed, SPLIT_KEYS[split], block)).
SPLIT_KEYS = {"train": 0, "tune": 1, "test": 2}


@dataclass
class Sample:
    """One image with its ground truth.

    Attributes:
        image: 2-D uint8 array (grey, or a raw Bayer mosaic for raw datasets).
        points: (M, 2) float64 true marker centres, (x, y), origin at the centre of the
            top-left pixel; M may be 0.
        ids: optional (M,) int64 identities.
        meta: the nuisance values used to make it (radius, angle, contrast, ...).
    """

    image: np.ndarray
    points: np.ndarray
    ids: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class Chunk:
    """A block of consecutive samples of one split.

    Attributes:
        index: (B,) int64 position of each sample in the split.
        images: (B, H, W) uint8 when all images share a shape (patch datasets), else a
            list of 2-D arrays.
        points: B arrays of shape (M_i, 2).
        ids: None, or B arrays of shape (M_i,).
        meta: per-sample columns, each an array of length B (NaN where not applicable).
    """

    index: np.ndarray
    images: Any
    points: list[np.ndarray]
    ids: list[np.ndarray] | None = None
    meta: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.index)

    def sample(self, i: int) -> Sample:
        return Sample(
            image=self.images[i],
            points=self.points[i],
            ids=None if self.ids is None else self.ids[i],
            meta={k: v[i].item() if hasattr(v[i], "item") else v[i] for k, v in self.meta.items()},
        )

    def samples(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self.sample(i)

    @property
    def has_marker(self) -> np.ndarray:
        return np.array([len(p) > 0 for p in self.points], dtype=bool)


class Dataset:
    """Base class of every dataset plugin.

    Class attributes:
        name: registry key (``synthetic-easy``); version: bumped whenever the bytes change.
        mode: "patch" (0 or 1 marker per small crop) or "frame" (whole images).
        description: one line for ``markerbench list``; options: ``{key: Option}``.
        default_seed: the seed of the standard splits.
        raw_input: True if images are raw Bayer mosaics.
    """

    name: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    mode: ClassVar[str] = "patch"
    description: ClassVar[str] = ""
    options: ClassVar[Mapping[str, Option]] = {}
    default_seed: ClassVar[int] = 0
    raw_input: ClassVar[bool] = False
    #: (H, W) shared by every image, or None when sizes vary (frames, user folders).
    image_shape: tuple[int, int] | None = None

    def __init__(self, seed: int | None = None, **options: Any) -> None:
        self.seed = self.default_seed if seed is None else int(seed)
        self.config = resolve_options(self.name or type(self).__name__, self.options, options)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self.seed})"

    def check_split(self, split: str) -> None:
        if split not in SPLITS:
            raise UsageError(f"dataset {self.name}: unknown split {split!r}; splits are {', '.join(SPLITS)}")

    def size(self, split: str) -> int | None:
        """Number of samples in ``split``; None for generators (any n can be drawn)."""
        return None

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        """Stream samples ``start .. start+n-1`` of ``split`` in chunks; memory stays bounded.

        ``start`` lets a trainer read fresh samples each epoch; sample i is the same bytes
        whatever ``start``, ``n`` or ``chunk_size`` is asked for.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement iter_chunks()")

    def samples(self, split: str, n: int) -> Iterator[Sample]:
        for chunk in self.iter_chunks(split, n):
            yield from chunk.samples()

    def for_target(self, target: str) -> "Dataset":
        """This dataset with the ground truth of ``target`` (a Detector.target kind).

        The default is the dataset itself; a dataset that holds several ground-truth sets
        over the same images (e.g. charuco-synthetic: chessboard corners and ArUco corners)
        returns the matching view, so each detector is scored on what it detects.
        """
        return self

    def detector_options(self) -> dict[str, dict[str, Any]]:
        """Options this dataset's targets need, per detector-name pattern (``{"aruco*":
        {"dictionary": "DICT_APRILTAG_36h11"}}``): the run applies them unless the user
        sets the same option. Synthetic datasets need none."""
        return {}

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray | None:
        """(B, 2) Cramér–Rao bounds (px) on each positive's x and y, NaN for negatives, for the scorer.

        Only datasets whose renderer and noise model are known exactly can say this (the
        synthetic patch sets: markerbench.scoring.crlb); None (the default) = not known.
        Never shown to a detector.
        """
        return None

    def describe(self) -> dict[str, Any]:
        """What a report records about this dataset."""
        return {"name": self.name, "version": self.version, "seed": self.seed, "mode": self.mode,
                "options": dict(self.config)}


def block_rng(seed: int, split: str, block: int) -> np.random.Generator:
    """The random generator of one fixed-size block of a split.

    Every block has its own stream, so sample i of a split is the same bytes whatever
    chunk size or sample count is asked for, and splits never share a stream.
    """
    return np.random.default_rng(np.random.SeedSequence((int(seed), SPLIT_KEYS[split], int(block))))
