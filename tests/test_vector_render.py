"""The Agg renderer (vector_render) and synthetic-easy-vector: pixel convention, agreement with
the exact renderer, the dataset contract and the pinned manifest."""

from __future__ import annotations

import json

import numpy as np
import pytest

import markerbench
from markerbench.datasets import builtin as builtin_datasets
from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, KIND_POSITIVE, SyntheticEasy, checksums, manifest_path
from markerbench.datasets.synthetic.distributions import sample_easy
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch
from markerbench.datasets.synthetic.manifests import DATASETS, write_manifests
from markerbench.datasets.synthetic.vector_easy import VECTOR_SPLITS, SyntheticEasyVector
from markerbench.datasets.synthetic.vector_render import disc_polygon, forward_affine, render_vector_batch
from markerbench.errors import UsageError
from markerbench.toolkit.saddle import saddle_refine

REGEN = "regenerate with: python -m markerbench.datasets.synthetic.manifests (and bump the version if bytes changed)"


def easy(n: int, seed: int, centre: tuple[float, float] | None = None) -> MarkerParams:
    params, _ = sample_easy(np.random.default_rng(seed), n)
    if centre is not None:
        params.x[:] = centre[0]
        params.y[:] = centre[1]
    return params


# -- geometry ---------------------------------------------------------------------------------


def test_disc_polygon_has_the_area_of_the_unit_disc():
    v = disc_polygon(32)
    x, y = v[:, 0], v[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area == pytest.approx(np.pi, rel=1e-12)
    assert np.allclose(v[::32, 1] * [1, 0, 1, 0], 0, atol=1e-12) and np.allclose(v[::32][[0, 2], 0], [1, -1], atol=1e-2)


def test_forward_affine_inverts_the_documented_inverse():
    p = easy(50, 3)
    assert np.allclose(forward_affine(p) @ p.inverse_affine(), np.eye(2), atol=1e-12)


# -- pixel convention -------------------------------------------------------------------------


@pytest.mark.parametrize("centre", [(11.5, 11.5), (12.0, 12.0), (11.5, 12.0), (12.0, 11.5)])
def test_point_symmetric_about_the_given_centre(centre):
    """A Secchi disk is point-symmetric about its centre, whatever its shear; so the image is,
    about the pixel (or pixel corner) the convention puts it on. Half a pixel off costs ~10 grey."""
    x, y = centre
    img = render_vector_batch(easy(100, 11, centre)).astype(np.float64)
    # Rows/columns i and 2c - i pair up; keep those whose partner is inside the patch.
    rows = slice(1, 24) if y == 12.0 else slice(0, 24)
    cols = slice(1, 24) if x == 12.0 else slice(0, 24)
    crop = img[:, rows, cols]
    diff = np.abs(crop - crop[:, ::-1, ::-1])
    assert diff.mean() < 0.05 and diff.max() < 1.0, (diff.mean(), diff.max())


def test_saddle_fit_finds_the_given_centre():
    """Noise-free renders of random easy markers at given centres, among them the patch middle
    (11.5, 11.5) and the pixel centre (12, 12): a saddle fit seeded 0.3 px off lands on the truth."""
    rng = np.random.default_rng(7)
    centres = [(11.5, 11.5), (12.0, 12.0), (11.5, 12.0), (12.25, 11.75), (9.1, 14.6)]
    per = 60
    params = easy(per * len(centres), 8)
    truth = np.repeat(np.array(centres), per, axis=0)
    params.x[:], params.y[:] = truth[:, 0], truth[:, 1]
    images = render_vector_batch(params)
    seeds = truth + rng.uniform(-0.3, 0.3, truth.shape)
    res = saddle_refine(images, seeds)
    assert res.ok.all()
    err = res.xy - truth
    rms_axis = np.sqrt(np.mean(err**2))
    assert rms_axis < 0.02, rms_axis
    assert np.abs(err.mean(axis=0)).max() < 0.005, err.mean(axis=0)
    for k in range(len(centres)):  # every centre on its own, so one cannot hide behind another
        assert np.sqrt(np.mean(err[k * per:(k + 1) * per] ** 2)) < 0.02, centres[k]


def test_integer_shift_moves_the_image():
    p = easy(30, 4)
    a = render_vector_batch(p)
    p.x += 1
    p.y += 2
    b = render_vector_batch(p)
    assert np.abs(b[:, 2:, 1:] - a[:, :-2, :-1]).max() < 0.5


# -- agreement with the exact renderer --------------------------------------------------------


def test_agrees_with_exact_renderer_but_is_another_rasteriser():
    p = easy(200, 21)
    v = render_vector_batch(p).astype(np.float64)
    e = render_batch(p).astype(np.float64)
    diff = np.abs(v - e)
    assert v.shape == e.shape == (200, 24, 24)
    assert diff.mean() < 0.1, diff.mean()  # grey levels
    assert diff.mean(axis=(1, 2)).max() < 0.5
    assert diff.max() < 3.0
    # Not the same rasteriser: the float images differ, and some rounded pixels too.
    assert (diff > 0.01).mean() > 0.01
    assert (np.rint(v) != np.rint(e)).any()


def test_empty_batch_and_shape():
    assert render_vector_batch(easy(1, 0)[:0]).shape == (0, 24, 24)
    img = render_vector_batch(easy(2, 0), shape=(16, 20))
    assert img.shape == (2, 16, 20) and img.dtype == np.float32


# -- the dataset ------------------------------------------------------------------------------


def _collect(ds, split, n, chunk_size=None, start=0):
    chunks = list(ds.iter_chunks(split, n, chunk_size, start=start))
    return (np.concatenate([c.images for c in chunks]), [p for c in chunks for p in c.points],
            np.concatenate([c.index for c in chunks]), chunks)


def test_dataset_shapes_dtypes_and_layout():
    ds = markerbench.get_dataset("synthetic-easy-vector")
    assert isinstance(ds, SyntheticEasyVector) and ds.mode == "patch" and ds.image_shape == (24, 24)
    chunk = next(ds.iter_chunks("test", 40))
    assert chunk.images.shape == (40, 24, 24) and chunk.images.dtype == np.uint8
    assert chunk.index.dtype == np.int64 and chunk.index.tolist() == list(range(40))
    assert chunk.has_marker.tolist() == [i % 2 == 0 for i in range(40)]
    for i, pts in enumerate(chunk.points):
        assert pts.dtype == np.float64 and pts.shape == ((1, 2) if i % 2 == 0 else (0, 2))
        if i % 2 == 0:
            assert pts[0].tolist() == [chunk.meta["x"][i], chunk.meta["y"][i]]
    assert {"x", "y", "sx", "sy", "r1_deg", "r2_deg", "dark", "bright", "background", "contrast", "noise",
            "negative_kind", "photo"} <= set(chunk.meta)
    assert all(len(v) == 40 for v in chunk.meta.values())
    assert (chunk.meta["negative_kind"][chunk.has_marker] == KIND_POSITIVE).all()
    assert ds.crlb_per_sample(chunk) is None


def test_deterministic_per_seed_and_independent_of_chunking():
    ds = SyntheticEasyVector()
    ref, ref_pts, ref_index, _ = _collect(ds, "test", 1003)
    assert np.array_equal(ref_index, np.arange(1003))
    again, pts, _, chunks = _collect(SyntheticEasyVector(seed=0), "test", 1003, 250)
    assert np.array_equal(again, ref) and all(np.array_equal(a, b) for a, b in zip(pts, ref_pts))
    assert [len(c) for c in chunks] == [250, 250, 250, 250, 3]
    tail, _, index, _ = _collect(ds, "test", 6, start=997)  # across the block boundary
    assert np.array_equal(tail, ref[997:]) and index.tolist() == list(range(997, 1003))
    assert not np.array_equal(_collect(SyntheticEasyVector(seed=1), "test", 50)[0], ref[:50])


def test_splits_and_a_draw_of_its_own():
    ds = SyntheticEasyVector()
    tune, test = (next(ds.iter_chunks(s, 50)) for s in VECTOR_SPLITS)
    assert not np.array_equal(tune.images, test.images)
    with pytest.raises(UsageError, match="tune, test"):
        ds.iter_chunks("train", 10)
    # Not synthetic-easy's markers drawn again: same sampler, another stream.
    easy_test = next(SyntheticEasy().iter_chunks("test", 50))
    assert not np.allclose(easy_test.meta["x"][0::2], test.meta["x"][0::2])
    d = ds.describe()
    assert d["name"] == "synthetic-easy-vector" and d["splits"] == ["tune", "test"] and d["train_split"] is False


def test_only_the_stream_and_the_renderer_are_its_own():
    """Layout, negatives and noise are synthetic-easy's code: the set overrides the two hooks, not the block."""
    own = set(vars(SyntheticEasyVector))
    assert {"block_generator", "render_markers"} <= own
    assert not own & {"_block", "_stream", "iter_chunks", "manifest"}


@pytest.mark.parametrize("split", VECTOR_SPLITS)
def test_paired_draws_synthetic_easys_samples(split):
    """paired=True: synthetic-easy's markers, negatives and noise exactly; only the rasteriser differs."""
    n = 1200  # across a block boundary
    ref, ref_pts, _, ref_chunks = _collect(SyntheticEasy(), split, n)
    got, pts, index, chunks = _collect(SyntheticEasyVector(paired=True), split, n, 500)
    assert np.array_equal(index, np.arange(n))
    assert len(pts) == n and all(np.array_equal(a, b) for a, b in zip(pts, ref_pts))
    meta = {k: np.concatenate([c.meta[k] for c in chunks]) for k in chunks[0].meta}
    ref_meta = {k: np.concatenate([c.meta[k] for c in ref_chunks]) for k in ref_chunks[0].meta}
    assert set(meta) == set(ref_meta)
    for key in meta:
        assert meta[key].dtype == ref_meta[key].dtype and np.array_equal(meta[key], ref_meta[key], equal_nan=True), key
    pos = np.arange(n) % 2 == 0
    assert np.array_equal(got[~pos], ref[~pos])  # negatives: the same bytes
    diff = np.abs(got[pos].astype(np.int16) - ref[pos])
    assert diff.max() <= 2, diff.max()
    share = (diff > 0).mean()
    assert 0 < share < 0.05, share  # another rasteriser, off by a level on a few edge pixels


def test_paired_is_an_option_recorded_in_describe():
    default = SyntheticEasyVector()
    assert default.paired is False and default.describe()["paired"] is False
    # As the command line passes it: -D paired=true arrives as a string.
    paired = markerbench.get_dataset("synthetic-easy-vector", paired="true")
    assert paired.paired is True
    d = paired.describe()
    assert d["paired"] is True and d["options"] == {"paired": True} and "block_rng" in d["stream"]
    assert "block_rng" in paired.manifest_layout()["layout"]
    assert "block_rng" not in default.manifest_layout()["layout"]
    with pytest.raises(UsageError, match="paired"):
        SyntheticEasyVector(paired="maybe")
    with pytest.raises(UsageError, match="tune, test"):
        paired.iter_chunks("train", 10)


def test_registered_as_builtin():
    assert SyntheticEasyVector in builtin_datasets.register_datasets()


def test_manifest_checksums_match():
    stored = json.loads(manifest_path(SyntheticEasyVector).read_text())
    assert set(stored["checksums"]) == set(VECTOR_SPLITS)
    for split in VECTOR_SPLITS:
        got = checksums(SyntheticEasyVector().iter_chunks(split, BLOCK_SIZE), SyntheticEasyVector.default_seed)
        assert got == stored["checksums"][split], f"synthetic-easy-vector {split} bytes changed; {REGEN}"


def test_manifest_file_is_current(tmp_path, monkeypatch):
    """The manifests module regenerates this set's manifest too, on a copy of the data folder byte for byte."""
    assert SyntheticEasyVector in DATASETS
    committed = manifest_path(SyntheticEasyVector)
    (tmp_path / "negatives").symlink_to(committed.parents[1] / "negatives")
    monkeypatch.setenv("MARKERBENCH_DATA", str(tmp_path))
    [path] = write_manifests([SyntheticEasyVector])
    assert path == tmp_path / "synthetic-easy-vector" / "v1.json"
    assert path.read_bytes() == committed.read_bytes(), REGEN
