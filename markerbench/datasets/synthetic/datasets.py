"""The synthetic patch datasets ``synthetic-easy`` and ``synthetic-medium`` (24x24, patch mode).

Ground truth is the marker centre (x, y) in pixels, origin at the CENTRE of the top-left
pixel (DESIGN.md); a marker exactly between the four middle pixels is at (11.5, 11.5).

Layout of a split (fixed by the version): samples come in blocks of ``BLOCK_SIZE``;
block k is drawn from ``block_rng(seed, split, k)`` alone, so sample i is the same bytes
whatever ``n`` or ``chunk_size`` is asked for. Sample i holds a marker iff i is even.
Of the negatives, a fraction ``CONSTANT_FRACTION`` are constant images (grey uniform in
0..255), the rest crops of real photos (``negatives.py``). Every image then gets the
authors' training noise: amplitude a ~ U(0, 0.01) on the 0-1 scale (``noise`` in grey
levels, 0..2.55), pixel noise U(-a, a); then clipped to 0..255 and rounded (np.rint).
The authors noised only their positives; here negatives get it too, so that noise is
no cue for the marker/no-marker decision.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, ClassVar, Iterator

import numpy as np

from markerbench.dataset import SPLITS, Chunk, Dataset, block_rng
from markerbench.errors import UsageError
from markerbench.paths import data_dir
from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.negatives import PHOTOS, SCALES, crop_photos, photo_checksums
from markerbench.datasets.synthetic.render import render_batch

BLOCK_SIZE = 1000  # a constant of version "1": changing it changes the bytes
CONSTANT_FRACTION = 0.1
NOISE_MAX = 0.01 * 255  # grey levels
DEFAULT_CHUNK = 1000
KIND_POSITIVE, KIND_PHOTO, KIND_CONSTANT = 0, 1, 2


class _SyntheticPatches(Dataset):
    """Shared machinery; subclasses set the sampler and the name.

    A variant that draws the same samples another way overrides the hooks alone:
    ``block_generator`` (where a block's random draws come from) and ``render_markers``
    (how the positives are rasterised); ``splits``, ``rendering`` and ``manifest_layout``
    describe it in the manifest.
    """

    mode: ClassVar[str] = "patch"
    version: ClassVar[str] = "1"
    default_seed: ClassVar[int] = 0
    shape: ClassVar[tuple[int, int]] = dist.PATCH
    distribution: ClassVar[dict[str, Any]] = {}
    #: The splits the manifest pins (first block of each).
    splits: ClassVar[tuple[str, ...]] = SPLITS
    #: How the positives are rasterised, as the manifest says it.
    rendering: ClassVar[str] = "exact box filter (markerbench.datasets.synthetic.render)"

    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(self.shape)  # type: ignore[return-value]

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        raise NotImplementedError

    def gradient(self, meta: dict[str, np.ndarray]) -> np.ndarray | None:
        """The light overlay of the positives, or None."""
        return None

    def block_generator(self, split: str, k: int) -> np.random.Generator:
        """The generator every draw of block ``k`` of ``split`` comes from: ``block_rng(seed, split, k)``."""
        return block_rng(self.seed, split, k)

    def render_markers(self, params: MarkerParams, meta: dict[str, np.ndarray]) -> np.ndarray:
        """Rasterise B positives: (B, H, W) float32 grey levels, not rounded (noise comes after).

        ``params`` holds (B,) fields and ``meta`` the sampler's (B,) columns for the same
        markers. Here the exact box filter (``render.render_batch``) with the dataset's
        light overlay (``gradient``).
        """
        return render_batch(params, self.shape, self.gradient(meta))

    def manifest_layout(self) -> dict[str, Any]:
        """The manifest's ``layout`` entry (and whatever belongs beside it): the sample layout and streams."""
        return {"layout": "sample i has a marker iff i is even; block k uses block_rng(seed, split, k)"}

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray | None:
        """Per-sample Cramér–Rao bound on the marker centre for the scorer, or None.

        Returns (B, 2) standard-deviation bounds in px on x and y, every nuisance unknown
        and NaN for negatives (``markerbench.scoring.crlb``), rebuilt from what the dataset
        recorded in ``chunk.meta``; None where the image model is not known exactly.
        """
        return None

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        """Stream samples start..start+n-1 of ``split`` in chunks of ``chunk_size`` (default 1000).

        Memory holds one block and one chunk at a time. Sample i is the same bytes
        whatever ``start``, ``n`` or ``chunk_size`` (a trainer reads fresh samples per
        epoch with ``start``).
        """
        self.check_split(split)
        count = _whole(n, 0, f"dataset {self.name}: n must be a non-negative integer, got {n!r}")
        size = _whole(DEFAULT_CHUNK if chunk_size is None else chunk_size, 1,
                      f"dataset {self.name}: chunk_size must be a positive integer, got {chunk_size!r}")
        first = _whole(start, 0, f"dataset {self.name}: start must be a non-negative integer, got {start!r}")
        return self._stream(split, count, size, first)  # arguments checked before the first chunk

    def _stream(self, split: str, n: int, size: int, first: int = 0) -> Iterator[Chunk]:
        pending: list[Chunk] = []
        held = 0
        end = first + n
        pos = first
        while pos < end:
            k = pos // BLOCK_SIZE
            lo, hi = pos - k * BLOCK_SIZE, min(BLOCK_SIZE, end - k * BLOCK_SIZE)
            block = self._block(split, k, hi)
            if lo:
                block = _slice(block, lo, hi)
            pos = k * BLOCK_SIZE + hi
            offset = 0
            while offset < len(block):
                take = min(size - held, len(block) - offset)
                pending.append(_slice(block, offset, offset + take))
                held += take
                offset += take
                if held == size:
                    yield _concat(pending)
                    pending, held = [], 0
        if pending:
            yield _concat(pending)

    def _block(self, split: str, k: int, count: int) -> Chunk:
        """The first ``count`` samples of block ``k``; the draws do not depend on ``count``."""
        rng = self.block_generator(split, k)
        h, w = self.shape
        half = BLOCK_SIZE // 2
        # Fixed draw order: kinds, markers, crops, constants, noise amplitudes, noise.
        constant = rng.random(half) < CONSTANT_FRACTION
        params, mmeta = self.sample_markers(rng, half)
        crops, photo = crop_photos(rng, half, self.shape)
        level = rng.uniform(0, 255, half)
        amp = rng.uniform(0, NOISE_MAX, BLOCK_SIZE)[:count]
        noise = rng.random((count, h, w), dtype=np.float32)

        n_pos = (count + 1) // 2  # positives at even positions
        n_neg = count // 2
        images = np.empty((count, h, w), dtype=np.float32)
        images[0::2] = self.render_markers(params[:n_pos], _take(mmeta, n_pos))
        neg = crops[:n_neg]
        neg[constant[:n_neg]] = level[:n_neg][constant[:n_neg], None, None]
        images[1::2] = neg

        noise *= 2
        noise -= 1
        noise *= amp.astype(np.float32)[:, None, None]
        images += noise
        np.clip(images, 0, 255, out=images)
        np.rint(images, out=images)

        start = k * BLOCK_SIZE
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
        return Chunk(index=np.arange(start, start + count, dtype=np.int64), images=images.astype(np.uint8),
                     points=points, ids=None, meta=meta)

    def manifest(self) -> dict[str, Any]:
        """Everything that pins this dataset's bytes, with checksums of the first block of each of ``splits``."""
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
            **self.manifest_layout(),
            "rendering": cls.rendering,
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
            "checksums": {split: checksums(self.iter_chunks(split, BLOCK_SIZE), self.seed) for split in cls.splits},
        }


class SyntheticEasy(_SyntheticPatches):
    """The authors' easy generator: grey Secchi disks with random affine shape."""

    name: ClassVar[str] = "synthetic-easy"
    description: ClassVar[str] = "24x24 grey Secchi-disk patches, the paper's easy generator; half negatives"
    distribution: ClassVar[dict[str, Any]] = {k: list(v) if isinstance(v, tuple) else v for k, v in dist.EASY.items()}

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        return dist.sample_easy(rng, n)

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray:
        """(B, 2) Cramér–Rao bounds on (x, y) in px, NaN for negatives.

        Model: the box-filter render of the nine recorded marker parameters (all unknown),
        pixel noise U(-a, a) with the recorded amplitude a (``meta["noise"]``, variance
        a^2/3), then clipping and rounding (see ``markerbench.scoring.crlb``).
        """
        from markerbench.scoring import crlb  # here: loading a dataset needs no scorer

        pos = chunk.has_marker
        theta = crlb.marker_theta(crlb.marker_params_from_meta(chunk.meta, pos))
        bounds = crlb.marker_bound(theta, chunk.meta["noise"][pos] ** 2 / 3, self.shape)
        return crlb.scatter_positives(len(chunk), pos, bounds)


class SyntheticMedium(_SyntheticPatches):
    """The authors' medium generator: tinted colours, wider scales, a light gradient."""

    name: ClassVar[str] = "synthetic-medium"
    description: ClassVar[str] = "24x24 Secchi-disk patches with tint and light gradient; half negatives"
    distribution: ClassVar[dict[str, Any]] = {k: list(v) if isinstance(v, tuple) else v for k, v in dist.MEDIUM.items()}

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        return dist.sample_medium(rng, n)

    def gradient(self, meta: dict[str, np.ndarray]) -> np.ndarray | None:
        return dist.gradient_overlay(meta["gradient"], meta["gradient_angle_deg"], self.shape)

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray:
        """(B, 2) Cramér–Rao bounds on (x, y) in px, NaN for negatives.

        As synthetic-easy's, with the light overlay's opacity and angle (both continuous)
        as two more unknown nuisances: eleven parameters in all.
        """
        from markerbench.scoring import crlb  # here: loading a dataset needs no scorer

        pos = chunk.has_marker
        m = chunk.meta
        theta = np.column_stack([crlb.marker_theta(crlb.marker_params_from_meta(m, pos)), m["gradient"][pos],
                                 np.deg2rad(m["gradient_angle_deg"][pos])])
        bounds = crlb.marker_bound(theta, m["noise"][pos] ** 2 / 3, self.shape, gradient=True)
        return crlb.scatter_positives(len(chunk), pos, bounds)


def checksums(chunks: Iterator[Chunk], seed: int) -> dict[str, Any]:
    """sha256 of the image bytes and of the points (count as int64, then float64 xy) in order."""
    hi, hp = hashlib.sha256(), hashlib.sha256()
    n = 0
    for chunk in chunks:
        hi.update(np.ascontiguousarray(chunk.images, dtype=np.uint8).tobytes())
        for pts in chunk.points:
            hp.update(np.int64(len(pts)).astype("<i8").tobytes())
            hp.update(np.ascontiguousarray(pts, dtype="<f8").tobytes())
        n += len(chunk)
    return {"seed": seed, "n": n, "images_sha256": hi.hexdigest(), "points_sha256": hp.hexdigest()}


def manifest_path(cls: type[_SyntheticPatches]) -> Path:
    return data_dir() / cls.name / f"v{cls.version}.json"


def _whole(value: Any, low: int, message: str) -> int:
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise UsageError(message) from None
    if out != value or out < low:
        raise UsageError(message)
    return out


def _take(meta: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    return {k: v[:n] for k, v in meta.items()}


def _slice(c: Chunk, a: int, b: int) -> Chunk:
    return Chunk(index=c.index[a:b], images=c.images[a:b], points=c.points[a:b], ids=None,
                 meta={k: v[a:b] for k, v in c.meta.items()})


def _concat(parts: list[Chunk]) -> Chunk:
    if len(parts) == 1:
        return parts[0]
    return Chunk(index=np.concatenate([p.index for p in parts]),
                 images=np.concatenate([p.images for p in parts]),
                 points=[pt for p in parts for pt in p.points], ids=None,
                 meta={k: np.concatenate([p.meta[k] for p in parts]) for k in parts[0].meta})
