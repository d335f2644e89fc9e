"""store-separation: pinned bytes, streaming, visibility, truth against the render, pose truth."""

from __future__ import annotations

import json
import math
import tracemalloc
import types

import cv2
import numpy as np
import pytest

from markerbench.datasets import builtin as builtin_datasets
from markerbench.dataset import SPLITS, block_rng
from markerbench.errors import UsageError
from markerbench.datasets.synthetic import store_scene as sc
from markerbench.datasets.synthetic.store_render import coverage, distort, undistort_pixels
from markerbench.datasets.synthetic.store_separation import (
    CHECKSUM_FRAMES, StoreSeparation, frame_checksums, manifest_path,
)

SMALL = {"width": 320, "height": 256}
CLEAN = {"noise": 0.0, "exposure_s": 0.0}
REGEN = "regenerate with: python -m markerbench.datasets.synthetic.store_separation (and bump the version if bytes changed)"
# Frames 0 and 5 of the test split, seed 0, 320x256, default options.
PINNED = {"images_sha256": "821f8fcd154eca97eacfa5b71dba501ccfcaa73841a5147ea4ea4a67ee68a74a",
          "points_sha256": "5a9458587b652e4809bd05a16fccff5d0aeb9803c6ab6dca48a3502841cf4ece"}


@pytest.fixture(scope="module")
def small() -> StoreSeparation:
    return StoreSeparation(n_frames=12, **SMALL)


def _collect(ds, split, n, chunk_size=None, start=0):
    chunks = list(ds.iter_chunks(split, n, chunk_size, start))
    return chunks, np.concatenate([c.images for c in chunks]), [p for c in chunks for p in c.points], \
        [i for c in chunks for i in c.ids]


def test_registered_as_a_frame_dataset():
    assert StoreSeparation in builtin_datasets.register_datasets()
    ds = StoreSeparation()
    assert ds.mode == "frame" and ds.version == "1" and ds.name == "store-separation"
    assert ds.image_shape == (1024, 1280) and all(ds.size(s) == 240 for s in SPLITS)


def test_checksums_pinned_and_in_the_manifest():
    ds = StoreSeparation(**SMALL)
    got = frame_checksums(ds, "test", CHECKSUM_FRAMES)
    assert {k: got[k] for k in PINNED} == PINNED, f"store-separation bytes changed; {REGEN}"
    stored = json.loads(manifest_path().read_text())
    for split in SPLITS:
        pinned = dict(stored["checksums"][split])
        assert pinned.pop("options") == SMALL
        assert frame_checksums(ds, split, CHECKSUM_FRAMES) == pinned, f"{split} bytes changed; {REGEN}"


def test_manifest_file_is_current():
    stored = json.loads(manifest_path().read_text())
    assert stored == json.loads(json.dumps(StoreSeparation().manifest())), REGEN


def test_frames_are_deterministic_and_splits_differ(small):
    a = StoreSeparation(n_frames=12, **SMALL).frame("test", 7)
    b = small.frame("test", 7)
    assert a.image.dtype == np.uint8 and a.image.shape == (256, 320)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.points, b.points)
    assert np.array_equal(a.ids, b.ids) and a.meta == b.meta
    assert not np.array_equal(small.frame("train", 7).image, b.image)
    assert not np.array_equal(StoreSeparation(seed=1, **SMALL).frame("test", 7).image, b.image)
    # The sequence length does not change a frame.
    assert np.array_equal(StoreSeparation(n_frames=240, **SMALL).frame("test", 7).image, b.image)


def test_chunks_are_invariant_to_chunk_size_and_start(small):
    ref, images, points, ids = _collect(small, "tune", 12)
    assert images.shape == (12, 256, 320) and np.array_equal(np.concatenate([c.index for c in ref]), np.arange(12))
    for size, start, n in ((1, 2, 3), (5, 0, 12), (4, 3, 6), (3, 9, 50)):
        chunks, im, pt, idl = _collect(small, "tune", n, size, start)
        stop = min(start + n, 12)
        assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
        assert np.array_equal(im, images[start:stop])
        assert all(np.array_equal(p, q) for p, q in zip(pt, points[start:stop]))
        assert all(np.array_equal(p, q) for p, q in zip(idl, ids[start:stop]))
        assert np.array_equal(np.concatenate([c.meta["frame"] for c in chunks]), np.arange(start, stop))
    one = small.frame("tune", 10)
    assert np.array_equal(one.image, images[10]) and np.array_equal(one.points, points[10])


def test_streaming_is_a_generator_with_bounded_memory(small):
    it = small.iter_chunks("test", 8, chunk_size=2)
    assert isinstance(it, types.GeneratorType)
    small.frame("test", 0)  # ray map and caches built outside the measurement

    def peak(n):
        tracemalloc.start()
        for chunk in small.iter_chunks("test", n, chunk_size=2):
            assert len(chunk) <= 2
        out = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return out

    two, eight = peak(2), peak(8)
    assert eight < 1.5 * two + 2**20  # four times the frames, not four times the memory


def test_bad_arguments_are_usage_errors(small):
    for kwargs in ({"split": "validation", "n": 1}, {"split": "test", "n": -1},
                   {"split": "test", "n": 2, "chunk_size": 0}, {"split": "test", "n": 2, "start": -1}):
        with pytest.raises(UsageError):
            small.iter_chunks(**kwargs)
    with pytest.raises(UsageError, match="exposure_s"):
        StoreSeparation(fps=1000.0, exposure_s=0.002)
    with pytest.raises(UsageError, match="body"):
        small.body_pose("test", 0, "fuselage")
    with pytest.raises(UsageError):
        small.frame("test", 12)
    assert list(small.iter_chunks("test", 0)) == []


def test_layout_ids_and_geometry():
    lay = StoreSeparation().marker_layout()
    ids = sorted(lay)
    assert ids == list(range(10)) + [100, 101, 102, 103] + list(range(200, 206))
    for mid, m in lay.items():
        assert m["body"] == ("store" if mid < 100 else "pylon" if mid < 200 else "wing")
        assert abs(np.linalg.norm(m["normal"]) - 1) < 1e-12 and 0.025 <= m["radius_m"] <= 0.04
        assert abs(m["u"] @ m["normal"]) < 1e-12 and abs(m["v"] @ m["normal"]) < 1e-12
        if m["body"] == "store":  # tangent stickers on the cylinder, normal radial
            radial = np.array([0.0, m["xyz"][1], m["xyz"][2]])
            assert abs(np.linalg.norm(radial) - sc.STORE_RADIUS) < 1e-12
            assert np.allclose(m["normal"], radial / sc.STORE_RADIUS)


def test_visibility_drops_occluded_facing_away_and_off_frame_markers(small):
    ds = StoreSeparation(**SMALL)
    t0, t60 = ds.truth("test", 0), ds.truth("test", 60)
    reason0 = dict(zip(t0.all_ids.tolist(), t0.reason.tolist()))
    reason60 = dict(zip(t60.all_ids.tolist(), t60.reason.tolist()))
    # Attached: the store hides the pylon's bottom marker and the outboard wing markers.
    for mid in (103, 204, 205):
        assert reason0[mid] == sc.REASON_OCCLUDED and mid not in t0.ids
    assert reason0[203] == sc.REASON_VISIBLE and reason60[203] == sc.REASON_OCCLUDED  # the store passes by
    assert set(range(10)) <= set(t0.ids.tolist())
    # After the drop they come out.
    assert reason60[103] == sc.REASON_VISIBLE and reason60[204] == sc.REASON_VISIBLE
    assert 103 in t60.ids and 204 in t60.ids
    for t in (t0, t60):
        assert t.ids.dtype == np.int64 and np.all(np.diff(t.ids) > 0) and t.points.shape == (len(t.ids), 2)
        assert np.all(t.visible_fraction[t.reason == sc.REASON_VISIBLE] >= sc.VISIBLE_FRACTION)
    smp = small.frame("test", 0)
    assert np.array_equal(smp.ids, t0.ids) and np.array_equal(smp.points, t0.points)
    assert smp.meta["n_visible"] == len(t0.ids)
    assert smp.meta["n_occluded"] == int(np.sum(t0.reason == sc.REASON_OCCLUDED)) >= 3


def test_facing_away_and_off_frame_markers_are_dropped(small):
    extra = [sc._sticker(0, "wing", [-0.75, 1.55, 0.0], [1, 0, 0], [0, 0, 1], 0.04, 0.0),  # at the top edge
             sc._sticker(1, "pylon", [0.0, sc.PYLON_HALF_WIDTH, -0.15], [1, 0, 0], [0, 1, 0], 0.03, 0.0),  # outboard
             sc._sticker(2, "wing", [-0.15, 2.45, 0.0], [1, 0, 0], [0, 0, -1], 0.04, 0.0)]  # upside down
    t = sc.ground_truth(small.sequence("test"), 0.0, small.camera_matrix, small.dist_coeffs, 320, 256, extra,
                        sc.make_bodies())
    assert t.reason.tolist() == [sc.REASON_FRAME, sc.REASON_FACING, sc.REASON_FACING] and len(t.ids) == 0
    assert 0 < t.visible_fraction[0] < sc.VISIBLE_FRACTION


def test_hidden_markers_leave_no_trace_and_visible_ones_do():
    ds = StoreSeparation(shake=0.0, **SMALL, **CLEAN)
    ren = ds.renderer()
    p = ds.sequence("test")
    truth = ds.truth("test", 0)

    def render(without=()):
        keep = ren.markers
        ren.markers = [m for m in keep if m.id not in without]
        try:
            return ren.render(p, 0.0, 0.0, 1, 0.0, 0.0, block_rng(0, "test", 1))[0]
        finally:
            ren.markers = keep

    full = render()
    assert np.array_equal(full, ds.frame("test", 0).image)
    hidden = [int(m) for m, f in zip(truth.all_ids, truth.visible_fraction) if f == 0]
    assert {204, 205} <= set(hidden)
    assert np.array_equal(render(hidden), full)
    for mid in (2, 101, 201):
        x, y = truth.points[list(truth.ids).index(mid)]
        diff = render([mid]).astype(int) - full
        near = diff[int(round(y)) - 1 : int(round(y)) + 2, int(round(x)) - 1 : int(round(x)) + 2]
        assert np.abs(near).max() > 20


@pytest.fixture(scope="module")
def full_clean() -> StoreSeparation:
    return StoreSeparation(**CLEAN)


@pytest.mark.parametrize("frame", [0, 150])
def test_truth_agrees_with_the_rendered_centres(full_clean, frame):
    """cornerSubPix seeded 1 px off converges to the truth on clean renders at full size."""
    ds = full_clean
    smp = ds.frame("test", frame)
    lay = ds.marker_layout()
    errs = []
    for (x, y), mid in zip(smp.points, smp.ids):
        m = lay[mid]
        r, t = ds.body_pose("test", frame, m["body"])
        rm = cv2.Rodrigues(r)[0]
        c, n = rm @ m["xyz"] + t, rm @ m["normal"]
        rpx = ds.camera_matrix[0, 0] * m["radius_m"] / c[2]
        if -(n @ c) / np.linalg.norm(c) < math.cos(math.radians(45)) or rpx < 8:
            continue  # close frontal markers only
        win = int(0.45 * rpx)
        for a in np.arange(4) * (np.pi / 2) + 0.3:
            seed = np.array([[[x + math.cos(a), y + math.sin(a)]]], np.float32)
            out = cv2.cornerSubPix(smp.image, seed, (win, win), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)).reshape(2)
            errs.append(math.hypot(out[0] - x, out[1] - y))
    assert len(errs) >= 24
    assert max(errs) < 0.15 and np.median(errs) < 0.1


def test_solvepnp_on_the_truth_recovers_the_store_pose():
    ds = StoreSeparation(**SMALL)
    lay = ds.marker_layout()
    for split in SPLITS:
        for i in (0, 40, 120, 239):
            truth = ds.truth(split, i)
            sel = truth.ids < 100
            assert sel.sum() >= 6
            obj = np.array([lay[m]["xyz"] for m in truth.ids[sel]])
            ok, r, t = cv2.solvePnP(obj, truth.points[sel], ds.camera_matrix, ds.dist_coeffs,
                                    flags=cv2.SOLVEPNP_ITERATIVE)
            assert ok
            r0, t0 = ds.pose(split, i)
            rel = cv2.Rodrigues(cv2.Rodrigues(r)[0].T @ cv2.Rodrigues(r0)[0])[0]
            assert np.linalg.norm(t.ravel() - t0) < 1e-3  # < 1 mm
            assert math.degrees(np.linalg.norm(rel)) < 0.01


def test_pose_api_and_meta(small):
    smp = small.frame("test", 3)
    r, t = small.pose("test", 3)
    assert np.allclose([smp.meta[f"store_rvec_{a}"] for a in "xyz"], r)
    assert np.allclose([smp.meta[f"store_tvec_{a}"] for a in "xyz"], t)
    rs, ts = small.poses("test")
    assert rs.shape == ts.shape == (12, 3) and np.allclose(rs[3], r) and np.allclose(ts[3], t)
    assert np.allclose(small.body_pose("test", 3, "store")[1], t)
    # The pylon and the wing move with the camera shake only: their relative pose is fixed.
    for i in (0, 9):
        rp, tp = small.body_pose("test", i, "pylon")
        rw, tw = small.body_pose("test", i, "wing")
        rw = cv2.Rodrigues(rw)[0]
        assert np.allclose(rw.T @ (tp - tw), sc.PYLON_ORIGIN) and np.allclose(rw.T @ cv2.Rodrigues(rp)[0], np.eye(3))
    rn, tn = small.nominal_pose("store")
    assert np.allclose(tn, small.pose("test", 0)[1], atol=0.02)  # attached: shake only
    assert sorted(smp.meta) == sorted(json.loads(manifest_path().read_text())["meta_keys"])
    assert smp.meta["time_s"] == pytest.approx(3 / 200) and smp.meta["attached"] == 1


def test_trajectory_is_a_smooth_release():
    ds = StoreSeparation(**SMALL)
    for split in SPLITS:
        p = ds.sequence(split)
        states = [sc.store_state(p, i / 200) for i in range(240)]
        drop = np.array([s.offset[2] for s in states])
        pitch = np.degrees([s.pitch for s in states])
        assert np.all(drop[:16] == 0) and np.all(np.diff(drop) >= 0)  # attached ~0.1 s, then falls
        assert 0.3 < drop[-1] < 2.5 and -16 < pitch[-1] < -2
        assert np.abs(np.diff(drop, 2)).max() < 2e-3 and np.abs(np.diff(pitch, 2)).max() < 0.05


def test_motion_blur_and_lighting_show():
    clean = StoreSeparation(shake=0.0, noise=0.0, exposure_s=0.0, **SMALL)
    blurred = StoreSeparation(shake=0.0, noise=0.0, exposure_s=0.004, **SMALL)
    a, b = clean.frame("test", 230), blurred.frame("test", 230)
    assert b.meta["blur"] > 0.5 * (320 / 1280) and a.meta["blur"] == 0
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.image, b.image)
    gains = [clean.frame("test", i).meta["gain"] for i in (0, 11)]
    assert gains[0] != gains[1]


def test_lens_model_matches_opencv_and_the_ray_map_is_exact():
    ds = StoreSeparation()
    k, d = ds.camera_matrix, ds.dist_coeffs
    rng = np.random.default_rng(0)
    u, v = rng.uniform(-0.5, 1279.5, 500), rng.uniform(-0.5, 1023.5, 500)
    x, y = undistort_pixels(u, v, k, d)
    proj, _ = cv2.projectPoints(np.stack([x, y, np.ones_like(x)], 1).reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                k, d)
    assert np.abs(proj.reshape(-1, 2) - np.stack([u, v], 1)).max() < 1e-9
    assert np.abs(np.stack(distort(x, y, k, d), 1) - np.stack([u, v], 1)).max() < 1e-9
    lens = StoreSeparation(width=160, height=128).renderer().lens
    off = (np.arange(4) + 0.5) / 4 - 0.5
    for x0, y0 in ((0, 0), (70, 50), (150, 120)):
        xn, yn = lens.rays(x0, y0, 10, 8, 4)
        xs = (x0 + np.arange(10)[:, None] + off).ravel()
        ys = (y0 + np.arange(8)[:, None] + off).ravel()
        ex, ey = undistort_pixels(xs[None, :], ys[:, None], lens.k, lens.dist)
        assert max(np.abs(xn - ex).max(), np.abs(yn - ey).max()) * lens.f < 1e-3  # px


def test_polygon_coverage_is_exact():
    a = 0.3
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    rect = np.array([[-6.0, -3], [6, -3], [6, 3], [-6, 3]]) @ rot.T + [10.3, 8.7]
    tri = np.array([rect[1], rect[1] + [3, 4], rect[2]])  # shares an edge, opposite orientation
    cov, wsum = coverage([rect, tri], [1.0, 2.0], (0, 0, 24, 20))
    (ax, ay), (bx, by) = tri[1] - tri[0], tri[2] - tri[0]
    tri_area = 0.5 * abs(ax * by - ay * bx)
    assert cov.sum() == pytest.approx(72 + tri_area, abs=1e-9)
    assert wsum.sum() == pytest.approx(72 + 2 * tri_area, abs=1e-9)
    assert cov.max() <= 1 and cov.min() >= 0
    s = 32  # point-sampled reference
    g = (np.arange(24 * s) + 0.5) / s - 0.5, (np.arange(20 * s) + 0.5) / s - 0.5
    xx, yy = np.meshgrid(*g)
    e = [(rect[(i + 1) % 4, 0] - rect[i, 0]) * (yy - rect[i, 1]) - (rect[(i + 1) % 4, 1] - rect[i, 1])
         * (xx - rect[i, 0]) for i in range(4)]
    ref = (np.all(np.array(e) >= 0, 0) | np.all(np.array(e) <= 0, 0)).reshape(20, s, 24, s).mean((1, 3))
    only, _ = coverage([rect], None, (0, 0, 24, 20))
    assert np.abs(only - ref).max() < 2.0 / s
    part, _ = coverage([rect], None, (8, 6, 14, 12))  # a box inside the polygon's extent
    assert np.allclose(part, only[6:12, 8:14], atol=1e-12)


def test_supersampled_sticker_matches_the_exact_box_filter_renderer():
    """A frontal sticker through a distortion-free lens is the patch renderer's Secchi disk."""
    from markerbench.datasets.synthetic.geometry import MarkerParams
    from markerbench.datasets.synthetic.render import render_batch
    from markerbench.datasets.synthetic.store_render import Lens, marker_homography, marker_samples, pool

    f = 100.0
    lens = Lens(np.array([[f, 0, 11.5], [0, f, 11.5], [0, 0, 1.0]]), np.zeros(5), 24, 24)
    x, y, ang, rpx = 11.3, 12.7, 0.4, 8.0
    u = np.array([math.cos(ang), math.sin(ang), 0.0])
    v = np.array([math.sin(ang), -math.cos(ang), 0.0])  # u x v = -z: facing the camera
    g = marker_homography(np.eye(3), np.zeros(3), np.array([(x - 11.5) / f, (y - 11.5) / f, 1.0]), u, v)
    xn, yn = lens.rays(0, 0, 24, 24, 16)
    c, d = pool(marker_samples(g, xn, yn, rpx / f, 16), 16)
    ours = 200 * (1 - c) + 20 * d + 220 * (c - d)
    # (u, v) are (qx, -qy) of the patch renderer, so its dark and bright swap.
    ref = render_batch(MarkerParams(x=x, y=y, sx=rpx, sy=rpx, r1=0.0, r2=ang, dark=220.0, bright=20.0,
                                    background=200.0), (24, 24))[0]
    assert np.abs(ours - ref).max() < 3 and np.abs(ours - ref).mean() < 0.1
