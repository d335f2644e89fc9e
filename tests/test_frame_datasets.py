"""secchi-frames and charuco-synthetic: pinned bytes, streaming invariants, exact ground truth."""

from __future__ import annotations

import inspect
import json
from functools import lru_cache

import cv2
import numpy as np
import pytest

from markerbench.datasets import builtin as builtin_datasets
from markerbench.dataset import SPLITS
from markerbench.errors import UsageError
from markerbench.datasets.synthetic import charuco_frames as cf
from markerbench.datasets.synthetic.charuco_frames import CharucoSynthetic, board_coverage, board_model, make_board
from markerbench.datasets.synthetic.datasets import checksums, manifest_path
from markerbench.datasets.synthetic.secchi_frames import CHECKSUM_N, MARGIN_PX, SecchiFrames

REGEN = ("regenerate with: python -m markerbench.datasets.synthetic.secchi_frames / .charuco_frames "
         "(and bump the version if bytes changed)")
CLASSES = [SecchiFrames, CharucoSynthetic]

# sha256 of the first 3 test frames (default seed and options), see datasets.checksums.
PINNED = {
    "secchi-frames": {"images_sha256": "ab856fc58ae5e6915a42d64d5434ba5ff052ff878b77d344fb458c78a4d56425",
                      "points_sha256": "1d8076564a7b8bdf3a29cc1fd642ab16d44ffd21b4750b883af9bf18f134b589"},
    "charuco-synthetic": {"images_sha256": "3cd0780e377cc8325684e76d2642e43a3157d6b09ceb1f89abfe34d3e6400deb",
                          "points_sha256": "92e3d6de97f7f93718d40cd91ea6a845ab52be37c1fa175cc1383da43dba25de"},
}
PINNED_IDS = {"chessboard": "20eaf8018bf0ca372463fa374cf05450d910b7a26148f83986028afcb2a385e6",
              "aruco": "2143a9c0a700ca4f313e7fb667b7cc30946ae2afc7a074499f0125374a946d25"}


@lru_cache(maxsize=None)
def first_test_frames(name: str):
    """The first 3 test frames (one chunk), rendered once per session."""
    cls = {c.name: c for c in CLASSES}[name]
    return next(cls().iter_chunks("test", CHECKSUM_N))


def stack(chunks):
    chunks = list(chunks)
    return (np.concatenate([c.images for c in chunks]), [p for c in chunks for p in c.points],
            np.concatenate([c.index for c in chunks]), chunks)


@pytest.mark.parametrize("cls", CLASSES)
def test_first_test_frames_are_pinned(cls):
    chunk = first_test_frames(cls.name)
    got = checksums(iter([chunk]), cls.default_seed)
    assert {k: got[k] for k in PINNED[cls.name]} == PINNED[cls.name], f"{cls.name} bytes changed; {REGEN}"
    stored = json.loads(manifest_path(cls).read_text())
    assert stored["checksums"]["test"] == got, REGEN


def test_charuco_ids_are_pinned():
    ds = CharucoSynthetic()
    for targets, digest in PINNED_IDS.items():
        assert cf.truth_checksums(ds, "test", CHECKSUM_N, targets)["ids_sha256"] == digest
    # The ground truth without rendering is the rendered frames' ground truth.
    chunk = first_test_frames(CharucoSynthetic.name)
    for i in range(CHECKSUM_N):
        pts, ids = ds.ground_truth("test", i)
        assert np.array_equal(pts, chunk.points[i]) and np.array_equal(ids, chunk.ids[i])


@pytest.mark.parametrize("cls", CLASSES)
def test_manifest_file_is_current(cls):
    stored = json.loads(manifest_path(cls).read_text())
    assert stored == json.loads(json.dumps(cls().manifest())), REGEN


def test_bytes_independent_of_chunk_size_n_and_start():
    ds = SecchiFrames()
    ref_images, ref_points, ref_index, _ = stack(ds.iter_chunks("tune", 5))
    assert ref_images.shape == (5, 480, 640) and ref_images.dtype == np.uint8
    assert np.array_equal(ref_index, np.arange(5))
    for size in (1, 2, 3):
        images, points, _, chunks = stack(ds.iter_chunks("tune", 5, chunk_size=size))
        assert np.array_equal(images, ref_images)
        assert all(np.array_equal(a, b) for a, b in zip(points, ref_points))
        assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
    images, points, index, _ = stack(ds.iter_chunks("tune", 2, chunk_size=1, start=3))
    assert np.array_equal(index, [3, 4]) and np.array_equal(images, ref_images[3:])
    assert np.array_equal(ds.frame("tune", 4).image, ref_images[4])
    # charuco: a frame alone equals the same frame inside the pinned chunk.
    chunk = first_test_frames(CharucoSynthetic.name)
    late = next(CharucoSynthetic().iter_chunks("test", 1, start=2))
    assert np.array_equal(late.images[0], chunk.images[2]) and np.array_equal(late.ids[0], chunk.ids[2])
    assert late.index.tolist() == [2]


def test_splits_and_seeds_differ():
    for cls in CLASSES:
        ds = cls()
        test0 = first_test_frames(cls.name).images[0]
        assert not np.array_equal(ds.frame("train", 0).image, test0)
        if cls is SecchiFrames:  # one more split and another seed, on the faster dataset
            assert not np.array_equal(ds.frame("tune", 0).image, test0)
            assert not np.array_equal(cls(seed=1).frame("test", 0).image, test0)
            assert np.array_equal(cls(seed=cls.default_seed).frame("test", 0).image, test0)


@pytest.mark.parametrize("cls", CLASSES)
def test_samples_shapes_and_points_inside(cls):
    chunk = first_test_frames(cls.name)
    assert chunk.images.shape == (CHECKSUM_N, 480, 640) and chunk.images.dtype == np.uint8
    assert cls.mode == "frame" and cls().image_shape == (480, 640)
    for i in range(len(chunk)):
        pts = chunk.points[i]
        assert pts.dtype == np.float64 and pts.ndim == 2 and pts.shape[1] == 2 and len(pts) > 0
        lo, hi = -0.5 + MARGIN_PX, np.array([640, 480]) - 0.5 - MARGIN_PX
        assert (pts >= lo).all() and (pts <= hi).all()
        s = chunk.sample(i)
        assert all(np.isscalar(v) for v in s.meta.values())
    if cls is SecchiFrames:
        assert chunk.ids is None
        assert all(3 <= len(p) <= 12 for p in chunk.points)
        assert (chunk.meta["n_markers"] == [len(p) for p in chunk.points]).all()
    else:
        for pts, ids in zip(chunk.points, chunk.ids):
            assert ids.dtype == np.int64 and ids.shape == (len(pts),) and len(set(ids.tolist())) == len(ids)
            assert ((ids >= 0) & (ids < 24)).all()


def test_iter_chunks_streams_lazily():
    for cls in CLASSES:
        ds = cls()
        stream = ds.iter_chunks("test", 10**9, chunk_size=1)
        assert inspect.isgenerator(stream)  # nothing rendered or held until asked
    with pytest.raises(UsageError, match="split"):
        SecchiFrames().iter_chunks("validation", 1)
    with pytest.raises(UsageError):
        SecchiFrames().iter_chunks("test", 2, chunk_size=0)
    with pytest.raises(UsageError):
        CharucoSynthetic(targets="corners")
    assert list(SecchiFrames().iter_chunks("test", 0)) == []
    assert SecchiFrames().size("test") is None


def test_registered_by_builtin_plugin():
    classes = {c.name: c for c in builtin_datasets.register_datasets()}
    assert classes["secchi-frames"] is SecchiFrames and classes["charuco-synthetic"] is CharucoSynthetic
    assert all(classes[c.name].mode == "frame" and classes[c.name].version == "1" for c in CLASSES)


# -- charuco: the rendering and the ground truth are exact ---------------------------------
def test_board_bitmap_is_the_board_layout():
    """generateImage's bitmap has every square, marker and bit where the units put them."""
    m = board_model()
    board = make_board()
    d = board.getDictionary()
    u = cf.UNITS_PER_SQUARE
    side = round(cf.MARKER_LENGTH / cf.SQUARE_LENGTH * u)
    expect = np.zeros((cf.BOARD_SQUARES[1] * u + 2 * cf.PAPER_UNITS, cf.BOARD_SQUARES[0] * u + 2 * cf.PAPER_UNITS),
                      bool)
    obj = np.asarray(board.getObjPoints())[:, :, :2] / cf.SQUARE_LENGTH * u + cf.PAPER_UNITS
    ids = np.asarray(board.getIds()).ravel()
    marker = 0
    for r in range(cf.BOARD_SQUARES[1]):
        for c in range(cf.BOARD_SQUARES[0]):
            y0, x0 = cf.PAPER_UNITS + r * u, cf.PAPER_UNITS + c * u
            if (r + c) % 2 == 0:  # not legacy, odd rows: the top-left square is black
                expect[y0:y0 + u, x0:x0 + u] = True
                continue
            bits = cv2.aruco.generateImageMarker(d, int(ids[marker]), d.markerSize + 2, borderBits=1) == 0
            m0 = (u - side) // 2
            expect[y0 + m0:y0 + m0 + side, x0 + m0:x0 + m0 + side] = np.kron(bits, np.ones((3, 3), bool))
            assert np.allclose(obj[marker], [[x0 + m0, y0 + m0], [x0 + m0 + side, y0 + m0],
                                             [x0 + m0 + side, y0 + m0 + side], [x0 + m0, y0 + m0 + side]])
            marker += 1
    assert np.array_equal(m.black, expect)
    assert np.allclose(m.chess[0], [cf.PAPER_UNITS + u, cf.PAPER_UNITS + u])


def test_coverage_shortcut_equals_full_supersampling():
    ds = CharucoSynthetic()
    # A test view scaled 4x down onto 160x120 (pixel centres: x' = (x + 1/2) / 4 - 1/2).
    down = np.array([[0.25, 0, -0.375], [0, 0.25, -0.375], [0, 0, 1.0]])
    for i in (0, 1):
        hm = down @ ds.view("test", i)
        fast = board_coverage(hm, (120, 160))
        full = board_coverage(hm, (120, 160), full=True)
        assert np.array_equal(fast[0], full[0]) and np.array_equal(fast[1], full[1])
        assert 0 < fast[0].mean() < 1 and (fast[1] <= fast[0]).all()


def test_coverage_is_the_area_downsampled_supersampled_frame():
    """board_coverage == cv2.resize(INTER_AREA) of the S-times finer point-sampled frame, whose
    pixel p_hi lies at p = (p_hi + 1/2) / S - 1/2 in the frame."""
    s, shape = cf.SUPERSAMPLE, (120, 160)
    down = np.array([[0.25, 0, -0.375], [0, 0.25, -0.375], [0, 0, 1.0]])
    hm = down @ CharucoSynthetic().view("test", 2)
    yy, xx = np.mgrid[0:shape[0] * s, 0:shape[1] * s]
    p = (np.stack([xx.ravel(), yy.ravel()], axis=1) + 0.5) / s - 0.5
    uv = np.floor(cf.apply_h(cf._inv3(hm), p)).astype(np.int64) + 1  # padded cells
    m = board_model()
    code = m.codes[np.clip(uv[:, 1], 0, m.codes.shape[0] - 1), np.clip(uv[:, 0], 0, m.codes.shape[1] - 1)]
    fine = [(code > 0).reshape(yy.shape).astype(np.float32), (code > 1).reshape(yy.shape).astype(np.float32)]
    got = board_coverage(hm, shape)
    for g, f in zip(got, fine):
        assert np.abs(cv2.resize(f, shape[::-1], interpolation=cv2.INTER_AREA) - g).max() < 1e-5


def test_charuco_truth_agrees_with_charuco_detector():
    """CharucoDetector on clean renders: no systematic offset (a convention bug shows as ~0.5 px)."""
    ds = CharucoSynthetic(clean=True)
    det = cv2.aruco.CharucoDetector(make_board())
    err, n_true = [], 0
    for i in range(4):
        s = ds.frame("test", i)
        n_true += len(s.ids)
        corners, ids, _, _ = det.detectBoard(s.image)
        truth = dict(zip(s.ids.tolist(), s.points))
        for p, k in zip(np.asarray(corners).reshape(-1, 2), np.asarray(ids).ravel()):
            err.append(p - truth[int(k)])
    err = np.array(err)
    assert len(err) >= 0.8 * n_true
    assert np.abs(err.mean(axis=0)).max() < 0.03
    assert np.sqrt((err ** 2).sum(axis=1).mean()) < 0.15
    assert np.median(np.hypot(*err.T)) < 0.1


def test_aruco_targets_follow_opencv_corner_order():
    """targets=aruco: id = marker_id * 4 + corner, corners in ArucoDetector's order (TL, TR, BR, BL)."""
    ds = CharucoSynthetic(clean=True, targets="aruco")
    s = ds.frame("test", 0)
    assert np.array_equal(s.image, CharucoSynthetic(clean=True).frame("test", 0).image)  # same images
    truth = dict(zip(s.ids.tolist(), s.points))
    assert len(s.ids) % 4 == 0 and (s.ids < 68).all()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(make_board().getDictionary(), params).detectMarkers(s.image)
    assert ids is not None and len(ids) >= 0.8 * len(s.ids) / 4
    centre_err = []
    for quad, mid in zip(corners, ids.ravel()):
        got = quad.reshape(4, 2)
        want = np.array([truth[int(mid) * 4 + k] for k in range(4)])
        assert np.hypot(*(got - want).T).max() < 1.5
        centre_err.append(got.mean(axis=0) - want.mean(axis=0))
    assert np.abs(np.mean(centre_err, axis=0)).max() < 0.1


# -- secchi-frames: the ground truth is the exact renderer's centre -------------------------
def test_secchi_truth_is_the_rendered_centre():
    ds = SecchiFrames(clean=True)
    err = []
    for i in range(3):
        sc, s = ds.scene("test", i), ds.frame("test", i)
        assert np.array_equal(s.points, np.stack([sc.markers.x, sc.markers.y], axis=1))
        assert np.array_equal(s.points, first_test_frames(SecchiFrames.name).points[i])
        # Markers never overlap (outlines 2 px apart) and lie wholly inside.
        ext = np.maximum(sc.markers.sx, sc.markers.sy) * np.where(np.isnan(sc.plate_scale), 1, sc.plate_scale)
        d = np.hypot(*(s.points[:, None] - s.points[None]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        assert (d >= ext[:, None] + ext[None] + 2 - 1e-9).all()
        assert (s.points - ext[:, None] >= -0.5).all() and (s.points + ext[:, None] <= [639.5, 479.5]).all()
        # The disk's X-corner (cornerSubPix, window inside the disc) is at the truth.
        img = s.image.astype(np.float32)
        minor = np.minimum(sc.markers.sx, sc.markers.sy)
        for p, r in zip(s.points, minor):
            win = max(2, int(0.6 * r))
            got = cv2.cornerSubPix(img, np.round(p).astype(np.float32).reshape(1, 1, 2), (win, win), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
            err.append(got.reshape(2) - p)
    err = np.array(err)
    assert np.hypot(*err.T).max() < 0.2
    assert np.abs(err.mean(axis=0)).max() < 0.03
    assert np.sqrt((err ** 2).sum(axis=1).mean()) < 0.08


def test_clean_option_keeps_the_scene():
    noisy, clean = SecchiFrames().frame("test", 0), SecchiFrames(clean=True).frame("test", 0)
    assert np.array_equal(noisy.points, clean.points) and noisy.meta == clean.meta
    assert not np.array_equal(noisy.image, clean.image)
    assert SPLITS == ("train", "tune", "test")
