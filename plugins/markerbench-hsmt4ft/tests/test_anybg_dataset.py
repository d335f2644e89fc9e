"""synthetic-easy-anybg and synthetic-bayer-anybg: their base's markers, the background over the whole grey range."""

import json

import numpy as np
import pytest

import markerbench

N = 2000


def _chunk(name: str, split: str = "tune"):
    return next(markerbench.get_dataset(name).iter_chunks(split, N, N))


def test_registered_and_versioned():
    ds = markerbench.get_dataset("synthetic-easy-anybg")
    assert ds.mode == "patch" and ds.version == "1" and ds.image_shape == (24, 24)
    assert ds.manifest()["distribution"]["background"] == [0.0, 255.0]


def test_markers_are_easys_but_the_background_spans_0_to_255():
    any_bg, easy = _chunk("synthetic-easy-anybg"), _chunk("synthetic-easy")
    for key in ("x", "y", "sx", "sy", "r1_deg", "r2_deg", "dark", "bright"):
        assert np.array_equal(any_bg.meta[key][::2], easy.meta[key][::2]), key
    assert all(np.array_equal(a, b) for a, b in zip(any_bg.points, easy.points))
    over = (any_bg.meta["background"] - any_bg.meta["dark"])[::2]
    assert (over > 60).mean() > 0.3 and (over < 0).mean() > 0.1  # outside easy's dark + 0..60 either way
    bg = any_bg.meta["background"][::2]
    assert bg.min() < 10 and bg.max() > 245


def test_the_rendered_background_is_the_drawn_one():
    c = _chunk("synthetic-easy-anybg")
    corners = c.images[::2][:, [0, 0, -1, -1], [0, -1, 0, -1]].astype(float)
    bg = c.meta["background"][::2]
    # a corner pixel the disc does not reach shows the background (+ the dataset's sensor noise, <= a few levels)
    outside = np.abs(corners - bg[:, None]).min(axis=1)
    assert np.median(outside) <= 3.0


def test_the_same_samples_every_read():
    a, b = _chunk("synthetic-easy-anybg", "train"), _chunk("synthetic-easy-anybg", "train")
    assert np.array_equal(a.images, b.images)


def test_bayer_variant_keeps_bayers_markers_and_mosaic_and_redraws_the_background():
    ds = markerbench.get_dataset("synthetic-bayer-anybg")
    assert ds.raw_input and ds.version == "1" and ds.manifest()["distribution"]["background"] == [0.0, 255.0]
    any_bg, bayer = _chunk("synthetic-bayer-anybg"), _chunk("synthetic-bayer")
    for key in ("x", "y", "sx", "sy", "r1_deg", "r2_deg", "dark", "bright"):
        assert np.array_equal(any_bg.meta[key][::2], bayer.meta[key][::2]), key
    over = (any_bg.meta["background"] - any_bg.meta["dark"])[::2]
    assert (over > 60).mean() > 0.3 and (over < 0).mean() > 0.1
    # the background is tinted like the rest: its green channel is the drawn grey level (gen_color)
    assert np.array_equal(any_bg.meta["background_green"][::2], np.rint(any_bg.meta["background"][::2]))


@pytest.mark.parametrize("cls_name", ["SyntheticEasyAnyBackground", "SyntheticBayerAnyBackground"])
def test_bytes_match_the_committed_manifest(cls_name):
    from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, checksums
    from markerbench_hsmt4ft import datasets

    cls = getattr(datasets, cls_name)
    regen = "regenerate with: python -m markerbench_hsmt4ft.datasets (and bump the version if bytes changed)"
    stored = json.loads(datasets.manifest_path(cls).read_text())
    assert stored == json.loads(json.dumps(cls().manifest())), regen
    for split in ("train", "tune", "test"):
        got = checksums(cls().iter_chunks(split, BLOCK_SIZE), cls.default_seed)
        assert got == stored["checksums"][split], f"{cls.name} {split} bytes changed; {regen}"
