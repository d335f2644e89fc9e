"""synthetic-easy and synthetic-medium: pinned bytes, streaming invariants, metadata."""

from __future__ import annotations

import json

import numpy as np
import pytest

from markerbench.datasets import builtin as builtin_datasets
from markerbench.dataset import SPLITS
from markerbench.errors import DatasetError, UsageError
from markerbench.datasets.synthetic import negatives
from markerbench.datasets.synthetic.datasets import (
    BLOCK_SIZE, KIND_CONSTANT, KIND_PHOTO, KIND_POSITIVE, SyntheticEasy, SyntheticMedium, checksums,
    manifest_path,
)

CLASSES = [SyntheticEasy, SyntheticMedium]
REGEN = "regenerate with: python -m markerbench.datasets.synthetic.manifests (and bump the version if bytes changed)"


def collect(ds, split, n, chunk_size=None):
    chunks = list(ds.iter_chunks(split, n, chunk_size))
    images = np.concatenate([c.images for c in chunks]) if chunks else np.zeros((0, 24, 24), np.uint8)
    points = [p for c in chunks for p in c.points]
    index = np.concatenate([c.index for c in chunks]) if chunks else np.zeros(0, np.int64)
    return images, points, index, chunks


@pytest.mark.parametrize("cls", CLASSES)
def test_checksums_match_committed_manifest(cls):
    stored = json.loads(manifest_path(cls).read_text())
    for split in SPLITS:
        got = checksums(cls().iter_chunks(split, BLOCK_SIZE), cls.default_seed)
        assert got == stored["checksums"][split], f"{cls.name} {split} bytes changed; {REGEN}"


@pytest.mark.parametrize("cls", CLASSES)
def test_manifest_file_is_current(cls):
    stored = json.loads(manifest_path(cls).read_text())
    assert stored == json.loads(json.dumps(cls().manifest())), REGEN


@pytest.mark.parametrize("cls", CLASSES)
def test_bytes_independent_of_chunk_size_and_n(cls):
    ds = cls()
    ref_images, ref_points, ref_index, _ = collect(ds, "test", 2500)
    assert ref_images.shape == (2500, 24, 24) and ref_images.dtype == np.uint8
    assert np.array_equal(ref_index, np.arange(2500))
    for size in (7, 999, 1500, 4096):
        images, points, index, chunks = collect(ds, "test", 2500, size)
        assert np.array_equal(images, ref_images)
        assert all(np.array_equal(a, b) for a, b in zip(points, ref_points))
        assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
    images, points, _, _ = collect(ds, "test", 10)
    assert np.array_equal(images, ref_images[:10])
    assert all(np.array_equal(a, b) for a, b in zip(points, ref_points[:10]))
    # A prefix that ends inside the second block.
    images, _, _, _ = collect(ds, "test", 1003, 500)
    assert np.array_equal(images, ref_images[:1003])


@pytest.mark.parametrize("cls", CLASSES)
def test_splits_and_seeds_differ(cls):
    a = {s: collect(cls(), s, 50)[0] for s in SPLITS}
    assert not np.array_equal(a["train"], a["tune"])
    assert not np.array_equal(a["tune"], a["test"])
    assert not np.array_equal(collect(cls(seed=1), "test", 50)[0], a["test"])
    assert np.array_equal(collect(cls(seed=cls.default_seed), "test", 50)[0], a["test"])


@pytest.mark.parametrize("cls", CLASSES)
def test_half_positives_and_points(cls):
    chunk = next(cls().iter_chunks("train", 11))
    assert chunk.has_marker.tolist() == [i % 2 == 0 for i in range(11)]
    for i, pts in enumerate(chunk.points):
        assert pts.dtype == np.float64
        if i % 2:
            assert pts.shape == (0, 2)
        else:
            assert pts.shape == (1, 2)
            assert pts[0].tolist() == [chunk.meta["x"][i], chunk.meta["y"][i]]
            assert 3.5 <= pts[0, 0] <= 19.5 and 3.5 <= pts[0, 1] <= 19.5


@pytest.mark.parametrize("cls", CLASSES)
def test_metadata_columns(cls):
    chunk = next(cls().iter_chunks("tune", 1000))
    expected = {"x", "y", "sx", "sy", "r1_deg", "r2_deg", "dark", "bright", "background", "contrast", "noise",
                "negative_kind", "photo"}
    if cls is SyntheticMedium:
        expected |= {"gradient", "gradient_angle_deg"}
    assert expected <= set(chunk.meta)
    assert all(len(v) == 1000 for v in chunk.meta.values())
    pos = chunk.has_marker
    assert np.isnan(chunk.meta["x"][~pos]).all() and np.isfinite(chunk.meta["x"][pos]).all()
    assert np.allclose(chunk.meta["contrast"][pos], chunk.meta["bright"][pos] - chunk.meta["dark"][pos])
    noise = chunk.meta["noise"]
    assert np.isfinite(noise).all() and noise.min() >= 0 and noise.max() <= 2.55
    kind = chunk.meta["negative_kind"]
    assert (kind[pos] == KIND_POSITIVE).all()
    assert set(np.unique(kind[~pos])) == {KIND_PHOTO, KIND_CONSTANT}
    assert 0.03 < (kind[~pos] == KIND_CONSTANT).mean() < 0.2
    photo = chunk.meta["photo"]
    assert (photo[kind == KIND_PHOTO] >= 0).all() and (photo[kind != KIND_PHOTO] == -1).all()
    # Constant negatives are flat up to the noise.
    const = chunk.images[kind == KIND_CONSTANT].astype(int)
    assert (const.max(axis=(1, 2)) - const.min(axis=(1, 2)) <= 6).all()


def test_bad_arguments_raise_usage_error():
    ds = SyntheticEasy()
    with pytest.raises(UsageError, match="split"):
        ds.iter_chunks("validation", 10)  # raised at the call, before any chunk
    with pytest.raises(UsageError):
        ds.iter_chunks("test", -1)
    with pytest.raises(UsageError):
        ds.iter_chunks("test", 10, chunk_size=0)
    assert list(ds.iter_chunks("test", 0)) == []
    assert ds.size("test") is None


def test_registered_by_builtin_plugin():
    classes = builtin_datasets.register_datasets()
    assert {"synthetic-easy", "synthetic-medium", "synthetic-hard", "synthetic-bayer"} <= {c.name for c in classes}
    assert all(c.mode in ("patch", "frame") and c.version == "1" for c in classes)


def test_missing_photo_names_the_file(tmp_path, monkeypatch):
    (tmp_path / "negatives").mkdir()
    monkeypatch.setenv("MARKERBENCH_DATA", str(tmp_path))
    negatives.photo_sources.cache_clear()
    try:
        with pytest.raises(DatasetError, match=negatives.PHOTOS[0]):
            next(SyntheticEasy().iter_chunks("test", 4))
    finally:
        negatives.photo_sources.cache_clear()
