"""The ``apriltag`` detector: corner order and ids against OpenCV's aruco, convention, options, edge cases.

Scenes are rendered at exactly known sub-pixel poses (markerbench_apriltag._render: the
tag image warped at 8x and box-filtered down, pixel-centre convention), so the bounds
below catch a half-pixel convention error or a corner permutation. The generic contract
runs in test_contract.py.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from markerbench_apriltag._render import (
    family_layout,
    render_tags,
    square_quads,
    tag_image,
)
from markerbench_apriltag.detector import (
    CORNER_ORDER,
    FAMILIES,
    AprilTag,
    decode_table_bytes,
    family_name,
)

import markerbench
from markerbench import Detections, UsageError

A = cv2.aruco
#: (family, OpenCV dictionary) pairs both libraries have
SHARED = [("tag16h5", A.DICT_APRILTAG_16h5), ("tag25h9", A.DICT_APRILTAG_25h9),
          ("tag36h10", A.DICT_APRILTAG_36h10), ("tag36h11", A.DICT_APRILTAG_36h11)]


def opencv_tag_scene(ids=(0, 7, 42, 133, 300, 586), angles=(0.0, 90.0, 180.0, 270.0, 23.0, -61.0), side=56.0):
    """tag36h11 tags drawn by cv2.aruco.generateImageMarker (not by libapriltag) in a 480x360 frame.

    Returns the image, the true outer border-square corners (N, 4, 2) in OpenCV's order
    (the marker's own TL, TR, BR, BL) and the (N,) tag ids.
    """
    dictionary = A.getPredefinedDictionary(A.DICT_APRILTAG_36h11)
    cells = dictionary.markerSize + 2
    centres = np.array([[80.4, 90.3], [240.2, 88.9], [400.7, 91.6], [81.3, 262.2], [239.6, 270.5], [399.1, 265.8]])
    quads = square_quads(centres[: len(ids)], side, np.array(angles), jitter=3.0, seed=11)
    tags = [np.pad(A.generateImageMarker(dictionary, int(i), cells), 1, constant_values=255) for i in ids]
    return render_tags(tags, cells, quads, (360, 480)), quads, np.array(ids, np.int64)


@pytest.fixture(scope="module")
def scene():
    return opencv_tag_scene()


def by_id(det: Detections) -> dict[int, np.ndarray]:
    assert det.ids is not None
    return dict(zip(det.ids.tolist(), det.xy))


def test_registered_frame_only_with_declared_options():
    cls = type(markerbench.get_detector("apriltag"))  # found through the entry point
    assert cls is AprilTag and cls.modes == frozenset({"frame"}) and cls.target == "marker-corner"
    assert cls.description and not cls.oracle and not cls.constant_score
    for key, opt in cls.options.items():
        assert isinstance(opt, markerbench.Option), key
        assert opt.search or "Not searched" in opt.help, f"apriltag.{key} has no search values"
        assert opt.coerce("apriltag", key, opt.default) == opt.default


# --- corner order and ids: the same as markerbench-opencv's aruco ------------------------------

def test_same_ids_and_corners_as_opencv_aruco(scene):
    """On OpenCV-drawn tags at six rotations both detectors give the same ids at the same corners."""
    pytest.importorskip("markerbench_opencv")
    img, _, tag_ids = scene
    ours = by_id(AprilTag().detect(img))
    theirs = by_id(markerbench.get_detector("aruco", dictionary="DICT_APRILTAG_36h11").detect(img))
    expected = sorted((tag_ids[:, None] * 4 + np.arange(4)).ravel().tolist())
    assert sorted(ours) == expected and sorted(theirs) == expected
    gap = np.array([np.hypot(*(ours[i] - theirs[i])) for i in expected])
    # measured: max 0.88 px (aruco's contour corners are whole-pixel); the next corner of a tag is 56 px away
    assert gap.max() < 1.5, f"corner ids disagree with aruco by up to {gap.max():.2f} px"


def test_corners_match_the_geometry(scene):
    img, quads, tag_ids = scene
    got = by_id(AprilTag().detect(img))
    err = np.array([got[int(t) * 4 + k] - quads[j, k] for j, t in enumerate(tag_ids) for k in range(4)])
    d = np.hypot(err[:, 0], err[:, 1])
    # measured: max 0.08 px, mean (+0.005, -0.001); a wrong k would be ~56 px, a convention error 0.71 px
    assert d.max() < 0.15 and np.abs(err.mean(axis=0)).max() < 0.03


def test_raw_library_corners_are_half_a_pixel_off(scene):
    """Why corner_offset defaults to 0.5: libapriltag puts the top-left pixel's centre at (0.5, 0.5)."""
    img, quads, tag_ids = scene
    got = by_id(AprilTag(corner_offset=0.0).detect(img))
    err = np.array([got[int(t) * 4 + k] - quads[j, k] for j, t in enumerate(tag_ids) for k in range(4)])
    np.testing.assert_allclose(err.mean(axis=0), [0.5, 0.5], atol=0.03)


def test_corner_order_is_a_fixed_permutation_of_the_library_output(scene):
    """k = 0..3 is p[(1, 0, 3, 2)[k]] of libapriltag's lb-rb-rt-lt corners, ids tag_id*4 + k."""
    import apriltag

    img, _, _ = scene
    raw = sorted(apriltag.apriltag("tag36h11").detect(img), key=lambda d: d["id"])
    got = AprilTag().detect(img)
    assert CORNER_ORDER == (1, 0, 3, 2)
    expect_xy = np.concatenate([np.asarray(d["lb-rb-rt-lt"])[list(CORNER_ORDER)] - 0.5 for d in raw])
    np.testing.assert_allclose(got.xy, expect_xy, atol=1e-9)
    assert got.ids.tolist() == [d["id"] * 4 + k for d in raw for k in range(4)]
    np.testing.assert_allclose(got.score, np.repeat([d["margin"] for d in raw], 4))


@pytest.mark.parametrize("family,code", SHARED, ids=[f for f, _ in SHARED])
def test_libapriltag_and_opencv_draw_the_same_tags(family, code):
    """The renderer's tags (libapriltag's tables, turned to OpenCV's orientation) equal OpenCV's, cell for cell."""
    dictionary = A.getPredefinedDictionary(code)
    layout = family_layout(family)
    assert layout.width_at_border == dictionary.markerSize + 2
    for i in np.unique(np.linspace(0, layout.ncodes - 1, 9).round().astype(int)):
        ours = tag_image(family, int(i))
        inset = (layout.total_width - layout.width_at_border) // 2
        inner = ours[inset: inset + layout.width_at_border, inset: inset + layout.width_at_border]
        assert np.array_equal(inner, A.generateImageMarker(dictionary, int(i), layout.width_at_border)), (family, i)


def test_family_table_matches_the_library():
    """FAMILIES (codes, bits), used for the decode-table limit, is what libapriltag itself holds."""
    for name, (ncodes, nbits) in FAMILIES.items():
        layout = family_layout(name)
        assert (layout.ncodes, layout.nbits) == (ncodes, nbits), name


# --- score ------------------------------------------------------------------------------------

def test_score_falls_with_contrast(scene):
    """The decision margin is higher for a crisp tag than for the same tag at a fifth of the contrast."""
    img, _, _ = scene
    faint = np.rint(128 + (img.astype(np.float64) - 128) * 0.2).astype(np.uint8)
    crisp, dim = AprilTag().detect(img), AprilTag().detect(faint)
    assert dim.ids.tolist() == crisp.ids.tolist()
    assert np.all(dim.score < 0.5 * crisp.score) and np.all(crisp.score > 0)


# --- empty images, small images, input untouched, threads --------------------------------------

@pytest.mark.parametrize("value", [0, 128, 255])
def test_blank_frames_give_empty_detections(value):
    out = AprilTag().detect(np.full((360, 480), value, np.uint8))
    assert isinstance(out, Detections) and len(out) == 0 and out.xy.shape == (0, 2) and out.score.shape == (0,)


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (3, 5), (4, 40), (40, 4), (7, 7), (20, 64)])
def test_tiny_images_give_empty_detections(shape):
    """libapriltag segfaults on images this small (fewer rows than ~2*quad_decimate+1); none can hold a tag."""
    rng = np.random.default_rng(0)
    for decimate in (1.0, 1.5, 2.0, 8.0):
        det = AprilTag(quad_decimate=decimate)
        for im in (np.zeros(shape, np.uint8), rng.integers(0, 256, shape, dtype=np.uint8)):
            assert len(det.detect(im)) == 0, (shape, decimate)


def test_bad_images_refused():
    det = AprilTag()
    with pytest.raises(ValueError, match="2-D"):
        det.detect(np.zeros((40, 40, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        det.detect(np.zeros((40, 40), np.float32))


def test_input_untouched_although_the_library_blurs_in_place(scene):
    """libapriltag blurs the buffer it is given (quad_decimate 1, quad_sigma > 0); the detector passes a copy."""
    import apriltag

    img, _, _ = scene
    buf = img.copy()
    apriltag.apriltag("tag36h11", decimate=1.0, blur=0.8).detect(buf)
    assert not np.array_equal(buf, img)  # the reason for the copy; if this fails the copy can go
    mine = img.copy()
    found = AprilTag(quad_decimate=1.0, quad_sigma=0.8).detect(mine)
    assert np.array_equal(mine, img) and len(found) == 24
    assert AprilTag(quad_decimate=1.0, quad_sigma=0.8).detect(mine).xy.tolist() == found.xy.tolist()


def test_non_contiguous_input(scene):
    img, _, _ = scene
    wide = np.zeros((img.shape[0], img.shape[1] * 2), np.uint8)
    wide[:, ::2] = img
    assert AprilTag().detect(wide[:, ::2]).xy.tolist() == AprilTag().detect(img).xy.tolist()


def test_threads_do_not_change_detections(scene):
    img, _, _ = scene
    one, three = AprilTag(nthreads=1).detect(img), AprilTag(nthreads=3).detect(img)
    assert len(one) == 24 and one.ids.tolist() == three.ids.tolist()
    assert one.xy.tolist() == three.xy.tolist() and one.score.tolist() == three.score.tolist()


# --- options ----------------------------------------------------------------------------------

def test_family_names():
    assert family_name("DICT_APRILTAG_36h11") == "tag36h11"
    assert family_name("DICT_APRILTAG_36H11") == "tag36h11"  # as markerbench-opencv normalises it
    assert family_name(" 36h11 ") == "tag36h11"
    assert family_name("TAGSTANDARD41H12") == "tagStandard41h12"
    assert family_name("standard52h13") == "tagStandard52h13"
    assert AprilTag(family="dict_apriltag_16h5").config["family"] == "tag16h5"


@pytest.mark.parametrize("options,match", [
    ({"family": "DICT_6X6_250"}, "must be one of"),  # an ArUco dictionary: not an AprilTag family
    ({"family": "tag99h1"}, "must be one of"),
    ({"quad_decimate": 0.5}, ">= 1.0"),
    ({"quad_decimate": "fast"}, "not a valid float"),
    ({"nthreads": 0}, ">= 1"),  # libapriltag: division by zero
    ({"nthreads": 1.5}, "not a valid int"),
    ({"max_hamming": 4}, "<= 3"),
    ({"max_hamming": -1}, ">= 0"),
    ({"refine_edges": "maybe"}, "not a valid bool"),
    ({"corner_offset": 5.0}, "<= 2.0"),
    ({"family": "tagStandard52h13"}, "5.9 GiB decode table"),  # default max_hamming 2
    ({"quad_sigma": 11}, "<= 10.0"),
    ({"decode_sharpening": 0.25}, "unknown option"),  # apriltag-python does not expose it
])
def test_bad_options_refused(options, match):
    with pytest.raises(UsageError, match=match):
        AprilTag(**options)


def test_decode_table_limit():
    assert decode_table_bytes("tag36h11", 2) == 48 * 587 * (1 + 36 + 36 * 35)  # 36.5 MB
    assert decode_table_bytes("tagStandard52h13", 1) < 2 ** 31
    for family in ("tagCircle49h12", "tagCustom48h12", "tagStandard52h13"):
        AprilTag(family=family, max_hamming=1)  # accepted: <= 160 MB
        with pytest.raises(UsageError, match="decode table"):
            AprilTag(family=family, max_hamming=2)


def test_family_option_selects_the_family():
    """A tag of one family is found only by a detector of that family."""
    layout = family_layout("tag25h9")
    quads = square_quads(np.array([[80.2, 70.6]]), 60.0 * layout.width_at_border / layout.total_width,
                         np.array([12.0]))
    img = render_tags([tag_image("tag25h9", 9)], layout.width_at_border, quads, (140, 160))
    assert AprilTag(family="tag25h9").detect(img).ids.tolist() == [36, 37, 38, 39]
    assert len(AprilTag(family="tag36h11").detect(img)) == 0


# --- the real-apriltag reference ----------------------------------------------------------------

def test_real_apriltag_reference_is_libapriltag_without_edge_refinement():
    """real-apriltag's reference (upstream AprilTag's test data) is what this detector gives with
    refine_edges off at full resolution (upstream's test_detection.c settings): all 47 tags, to ~0 px."""
    ds = markerbench.get_dataset("real-apriltag")
    det = AprilTag(refine_edges=False, quad_decimate=1.0)
    errs, n_ref = [], 0
    for s in ds.samples("test", 3):
        ref = s.points.reshape(-1, 4, 2)
        n_ref += len(ref)
        got = det.detect(s.image).xy.reshape(-1, 4, 2)
        for q in got:
            d = np.hypot(*(ref - q[None]).transpose(2, 0, 1)).max(axis=1)  # every tag is id 0: match by position
            assert d.min() < 3.0
            errs.append(np.hypot(*(q - ref[int(d.argmin())]).T))
    e = np.concatenate(errs)
    # measured: 47 of 47 tags, median 0.0003 px, max 0.31 px (RMS 0.033)
    assert n_ref == 47 and len(e) == 4 * 47 and np.median(e) < 0.01
