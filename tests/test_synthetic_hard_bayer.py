"""synthetic-hard (64x64 grey) and synthetic-bayer (24x24 raw RGGB): pinned bytes, layout, phase, truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from markerbench.datasets import builtin as builtin_datasets
from markerbench.dataset import SPLITS
from markerbench.datasets.synthetic import bayer, hard
from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, KIND_CONSTANT, KIND_PHOTO, KIND_POSITIVE, manifest_path
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard

CLASSES = [SyntheticHard, SyntheticBayer]
REGEN = "regenerate with: python -m markerbench.datasets.synthetic.manifests (and bump the version if bytes changed)"
COMMON_META = {"x", "y", "sx", "sy", "r1_deg", "r2_deg", "dark", "bright", "background", "contrast", "noise",
               "negative_kind", "photo", "tint_red", "tint_blue"}
HARD_META = COMMON_META | {"confidence", "blur", "gradient", "gradient_angle_deg", "foreshortening", "payload_x",
                           "payload_y", "payload_a", "payload_b", "payload_tilt_deg", "glare_radius", "label",
                           "label_x", "label_y", "label_skew_deg", "dark_red", "bright_green", "payload_blue"}
BAYER_META = COMMON_META | {f"{r}_{c}" for r in ("dark", "bright", "background") for c in hard.CHANNELS}


def collect(ds, split, n, chunk_size=None):
    chunks = list(ds.iter_chunks(split, n, chunk_size))
    return (np.concatenate([c.images for c in chunks]), [p for c in chunks for p in c.points],
            np.concatenate([c.index for c in chunks]), chunks)


@pytest.fixture(scope="module", params=CLASSES, ids=lambda c: c.name)
def manifest(request):
    cls = request.param
    return cls, json.loads(manifest_path(cls).read_text()), json.loads(json.dumps(cls().manifest()))


def test_checksums_match_committed_manifest(manifest):
    cls, stored, fresh = manifest
    for split in SPLITS:
        assert fresh["checksums"][split] == stored["checksums"][split], f"{cls.name} {split} bytes changed; {REGEN}"
        assert stored["checksums"][split]["n"] == BLOCK_SIZE


def test_manifest_file_is_current(manifest):
    cls, stored, fresh = manifest
    assert stored == fresh, REGEN
    if cls is SyntheticBayer:
        assert stored["bayer"]["phase"] == "RGGB" and stored["raw_input"] is True


@pytest.mark.parametrize("cls", CLASSES)
def test_bytes_independent_of_chunk_size_and_n(cls):
    ds = cls()
    n = 1005
    ref_images, ref_points, ref_index, _ = collect(ds, "test", n)
    assert ref_images.shape == (n, *cls.shape) and ref_images.dtype == np.uint8
    assert np.array_equal(ref_index, np.arange(n))
    for size in (7, 1003):
        images, points, _, chunks = collect(ds, "test", n, size)
        assert np.array_equal(images, ref_images)
        assert all(np.array_equal(a, b) for a, b in zip(points, ref_points))
        assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
    images, points, _, _ = collect(ds, "test", 9)
    assert np.array_equal(images, ref_images[:9])
    assert not np.array_equal(collect(cls(seed=1), "test", 9)[0], images)
    assert not np.array_equal(collect(ds, "train", 9)[0], images)


@pytest.mark.parametrize("cls", CLASSES)
def test_layout_and_metadata(cls):
    chunk = next(cls().iter_chunks("tune", BLOCK_SIZE))
    h, w = cls.shape
    assert chunk.images.shape == (BLOCK_SIZE, h, w) and chunk.images.dtype == np.uint8
    pos = chunk.has_marker
    assert pos.tolist() == [i % 2 == 0 for i in range(BLOCK_SIZE)]
    assert (HARD_META if cls is SyntheticHard else BAYER_META) <= set(chunk.meta)
    assert all(len(v) == BLOCK_SIZE for v in chunk.meta.values())
    for i in (0, 1, 2, 999):
        pts = chunk.points[i]
        assert pts.dtype == np.float64 and pts.shape == ((1, 2) if i % 2 == 0 else (0, 2))
    xy = np.concatenate([p for p in chunk.points])
    assert np.array_equal(xy[:, 0], chunk.meta["x"][pos]) and np.array_equal(xy[:, 1], chunk.meta["y"][pos])
    # Ground truth inside the image (its edges are at -0.5 and W - 0.5).
    assert (xy >= -0.5).all() and (xy[:, 0] <= w - 0.5).all() and (xy[:, 1] <= h - 0.5).all()
    assert np.isnan(chunk.meta["x"][~pos]).all() and np.isfinite(chunk.meta["x"][pos]).all()
    assert np.isnan(chunk.meta["tint_red"][pos]).all() and np.isfinite(chunk.meta["tint_red"][~pos]).all()
    kind = chunk.meta["negative_kind"]
    assert (kind[pos] == KIND_POSITIVE).all() and set(np.unique(kind[~pos])) == {KIND_PHOTO, KIND_CONSTANT}
    assert 0.03 < (kind[~pos] == KIND_CONSTANT).mean() < 0.2
    photo = chunk.meta["photo"]
    assert (photo[kind == KIND_PHOTO] >= 0).all() and (photo[kind != KIND_PHOTO] == -1).all()
    assert np.allclose(chunk.meta["contrast"][pos], chunk.meta["bright"][pos] - chunk.meta["dark"][pos])
    assert cls.raw_input is (cls is SyntheticBayer)


def test_hard_meta_ranges_and_confidence():
    chunk = next(SyntheticHard().iter_chunks("train", BLOCK_SIZE))
    m, pos = chunk.meta, chunk.has_marker
    x, y = m["x"][pos], m["y"][pos]
    d = np.minimum.reduce([x + 0.5, 63.5 - x, y + 0.5, 63.5 - y])
    assert np.allclose(m["confidence"][pos], np.clip(d / 4, 0, 1))
    assert (m["confidence"][~pos] == 0).all()
    assert 0.05 < (m["confidence"][pos] < 1).mean() < 0.5  # a ring 4 px wide of a 64 px square
    assert (m["blur"] > 0).all() and m["blur"].max() <= 3.0 and 0.3 < np.median(m["blur"]) < 0.8
    assert m["noise"].min() >= 0 and m["noise"].max() <= 30 and 14 < m["noise"].mean() < 20
    assert np.isfinite(m["blur"]).all() and np.isfinite(m["gradient"]).all()  # every sample, negatives too
    assert set(np.unique(m["label"][pos])) == set(range(1, 17))
    assert ((m["foreshortening"][pos] > 0.55) & (m["foreshortening"][pos] <= 1)).all()
    assert np.allclose(m["sx"][pos], m["sy"][pos] * m["foreshortening"][pos])


def test_hard_marker_centre_is_the_ground_truth():
    """On a noise-, blur-, gradient- and label-free rendering (payload, glare and the Bayer
    round trip kept), a window around an integer ground truth is point-symmetric about it."""
    rng = np.random.default_rng(5)
    n = 40
    params, meta = hard.sample_hard(rng, n)
    # Move each scene rigidly so that the marker centre falls on a pixel centre.
    new = rng.integers(16, 48, (2, n)).astype(np.float64)
    meta["payload_x"] += new[0] - params.x
    meta["payload_y"] += new[1] - params.y
    params = MarkerParams(x=new[0], y=new[1], sx=params.sx, sy=params.sy, r1=params.r1, r2=params.r2,
                          dark=params.dark, bright=params.bright, background=params.background)
    rgb = hard.render_scene(params, meta, label=False)
    grey = bayer.demosaic_grey(bayer.mosaic(rgb))
    r = 3
    asym, off = [], []
    for i in range(n):
        cx, cy = int(new[0, i]), int(new[1, i])
        win = grey[i, cy - r:cy + r + 1, cx - r:cx + r + 1]
        asym.append(np.abs(win - win[::-1, ::-1]).max())
        shifted = grey[i, cy - r:cy + r + 1, cx + 1 - r:cx + 1 + r + 1]  # about (x + 1, y)
        off.append(np.abs(shifted - shifted[::-1, ::-1]).max())
    assert max(asym) < 0.05, asym
    assert np.median(off) > 2.0  # the check has power: one pixel off is clearly asymmetric


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_bayer_phase_of_flat_colours(channel):
    colour = np.zeros((3, 3))
    colour[:, channel] = 200.0
    p = MarkerParams(x=[11.5] * 3, y=[11.5] * 3, sx=[9.0] * 3, sy=[6.0] * 3, r1=[0.3] * 3, r2=[0.1] * 3,
                     dark=[0.0] * 3, bright=[0.0] * 3, background=[0.0] * 3)
    raw = bayer.render_mosaic(p, colour, colour, colour, (24, 24))
    on = np.zeros((24, 24), bool)
    sites = {0: [(0, 0)], 1: [(0, 1), (1, 0)], 2: [(1, 1)]}[channel]
    for i, j in sites:
        on[i::2, j::2] = True
    assert np.allclose(raw[:, on], 200) and np.allclose(raw[:, ~on], 0)
    # The generic mosaic of a flat colour image agrees, and OpenCV's RGGB code demosaics it back.
    import cv2

    flat = np.broadcast_to(colour[0][None, :, None, None], (1, 3, 24, 24)).astype(np.float32)
    m = bayer.mosaic(flat)[0]
    assert np.array_equal(m, raw[0])
    bgr = cv2.cvtColor(m.astype(np.uint8), cv2.COLOR_BayerRGGB2BGR)
    assert np.allclose(bgr[4:-4, 4:-4, 2 - channel], 200) and bgr[4:-4, 4:-4].sum() == 200 * 16 * 16
    assert np.array_equal(bayer.demosaic(m[None])[0, :, 4:-4, 4:-4], flat[0, :, 4:-4, 4:-4])


def test_demosaic_matches_opencv_in_the_interior_and_grey_shortcut():
    import cv2

    rng = np.random.default_rng(2)
    raw = rng.integers(0, 256, (3, 24, 24)).astype(np.uint8)
    ours = bayer.demosaic(raw)
    for i in range(3):
        cv = cv2.cvtColor(raw[i], cv2.COLOR_BayerRGGB2BGR)[..., ::-1].transpose(2, 0, 1).astype(np.float32)
        assert np.abs(ours[i, :, 2:-2, 2:-2] - cv[:, 2:-2, 2:-2]).max() <= 1.0  # OpenCV rounds
    assert np.abs(bayer.demosaic_grey(raw) - bayer.to_grey(ours)).max() < 1e-3


def test_bayer_dataset_sites_carry_their_channel():
    """Constant negatives are a tinted flat colour: R/G and B/G site ratios give the tints back."""
    chunk = next(SyntheticBayer().iter_chunks("test", BLOCK_SIZE))
    m = chunk.meta
    idx = np.flatnonzero(m["negative_kind"] == KIND_CONSTANT)
    checked = 0
    for i in idx:
        img = chunk.images[i].astype(float)
        r, g1, g2, b = img[0::2, 0::2].mean(), img[0::2, 1::2].mean(), img[1::2, 0::2].mean(), img[1::2, 1::2].mean()
        if not 60 < g1 < 200 or max(r, b) > 250:
            continue
        assert abs(g1 - g2) < 1.0
        assert abs(r / g1 - m["tint_red"][i]) < 0.03 and abs(b / g1 - m["tint_blue"][i]) < 0.03
        checked += 1
    assert checked >= 5
    # Positives: the green sites are the green channel of the tinted colours (= the brightness).
    pos = chunk.has_marker
    assert np.array_equal(m["dark_green"][pos], np.clip(np.rint(m["dark"][pos]), 0, 255))


def test_blur_at_the_sites_is_the_full_blur_sampled():
    rng = np.random.default_rng(3)
    x = (rng.random((12, 3, 16, 16)) * 255).astype(np.float32)
    sigma = np.array([0.05, 0.3, 0.5, 0.9, 1.2, 2.0, 3.0, 0.3, 2.5, 0.7, 1.0, 3.0])
    full = hard.gaussian_blur(x, sigma)
    assert np.array_equal(hard.blur_mosaic(x, sigma), bayer.mosaic(full))
    assert np.allclose(full[0], x[0], atol=1e-3)  # tiny sigma: identity
    flat = np.full((1, 3, 16, 16), 77.0, np.float32)
    assert np.allclose(hard.gaussian_blur(flat, np.array([3.0])), 77.0, atol=1e-3)  # weights sum to 1


def test_label_sprites_hold_text():
    plate, text = hard.label_sprite(16, 0)
    assert plate.shape == (15, 20) and plate.min() == 1.0
    assert 0.05 < text.mean() < 0.5 and text.max() <= 1.0
    skewed, _ = hard.label_sprite(7, 10)
    assert skewed.shape[1] > 20 and abs(skewed.sum() - 300) < 1e-3  # sheared, area kept


def test_registered_by_builtin_plugin():
    names = {c.name for c in builtin_datasets.register_datasets()}
    assert {"synthetic-hard", "synthetic-bayer"} <= names


@pytest.mark.parametrize("cls", CLASSES)
def test_start_offset_crossing_a_block(cls):
    ds = cls()
    ref = np.concatenate([c.images for c in ds.iter_chunks("train", 1004)])[995:]
    got = list(ds.iter_chunks("train", 9, 4, start=995))
    assert np.array_equal(np.concatenate([c.index for c in got]), np.arange(995, 1004))
    assert np.array_equal(np.concatenate([c.images for c in got]), ref)
