"""Fast behavioural tests of the OpenCV detectors (the generic contract lives in test_contract.py)."""

from __future__ import annotations

import os
import tomllib

import numpy as np
import pytest

import markerbench
import markerbench_opencv
from markerbench import Detections, UsageError
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.reference import render_reference
from markerbench_opencv.corner_subpix import CornerSubPix, OracleCornerSubPix
from markerbench_opencv.harris import Harris
from markerbench_opencv.shi_tomasi import ShiTomasi
from markerbench_opencv.sift import Sift

TRUE_XY = np.array([11.3, 12.6])
NAMES = {"harris", "shi-tomasi", "sift", "corner-subpix", "corner-subpix-oracle"}
#: allowed error in px on the clean marker: goodFeaturesToTrack is whole-pixel; SIFT votes
#: from sector keypoints; cornerSubPix is sub-pixel.
TOLERANCE = {"harris": 1.5, "shi-tomasi": 1.5, "sift": 3.0, "corner-subpix": 0.1, "corner-subpix-oracle": 0.1}
CLASSES = {c.name: c for c in markerbench_opencv.register_detectors()}


def render(xy=TRUE_XY, shape=(24, 24), sx=10.0, sy=10.0, r1=0.3, r2=0.3, dark=30.0, bright=200.0, bg=110.0):
    p = MarkerParams(x=xy[0], y=xy[1], sx=sx, sy=sy, r1=r1, r2=r2, dark=dark, bright=bright, background=bg)
    return np.clip(np.round(render_reference(p, shape)[0]), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def marker() -> np.ndarray:
    return render()


def top_xy(det: Detections) -> np.ndarray:
    assert len(det) >= 1
    return det.top().xy[0]


def run(detector, image, hint=None) -> Detections:
    if detector.oracle:
        return detector.detect_with_hint(image, TRUE_XY if hint is None else hint)
    return detector.detect(image)


def test_entry_point_module_registers_all_five():
    assert NAMES <= set(CLASSES)  # the frame-mode detectors are tested in test_frame_detectors.py
    for cls in (CLASSES[n] for n in NAMES):
        assert issubclass(cls, markerbench.Detector)
        assert cls.modes == frozenset({"patch"})
        assert cls.description
        for key, opt in cls.options.items():
            assert isinstance(opt, markerbench.Option), key
            # Every option is tunable except switches whose non-default is a known bug.
            assert opt.search or "Not searched" in opt.help, f"{cls.name}.{key} has no search values"
            opt.coerce(cls.name, key, opt.default)  # defaults are valid
    assert CLASSES["corner-subpix-oracle"].oracle is True
    assert "ground-truth" in CLASSES["corner-subpix-oracle"].description.lower()
    assert not any(CLASSES[n].oracle for n in NAMES - {"corner-subpix-oracle"})


def test_pyproject_declares_the_entry_point():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(here, "pyproject.toml"), "rb") as f:
        meta = tomllib.load(f)
    assert meta["project"]["name"] == "markerbench-opencv"
    assert meta["project"]["entry-points"]["markerbench"] == {"opencv": "markerbench_opencv"}
    assert meta["project"]["version"] == markerbench_opencv.__version__


@pytest.mark.parametrize("name", sorted(NAMES))
def test_finds_the_marker(name, marker):
    det = run(CLASSES[name](), marker)
    assert det.xy.dtype == np.float64 and det.score.dtype == np.float64
    err = float(np.linalg.norm(top_xy(det) - TRUE_XY))
    assert err < TOLERANCE[name], f"{name}: {top_xy(det)} is {err:.3f} px from {TRUE_XY}"


@pytest.mark.parametrize("name", sorted(NAMES))
def test_pixel_centre_convention_under_a_flip(name):
    """Mirroring the image maps x to (w - 1) - x only in the pixel-centre convention."""
    xy = np.array([10.7, 12.2])
    img = render(xy, shape=(24, 25))
    flipped = img[:, ::-1].copy()
    mirrored = np.array([24 - xy[0], xy[1]])
    det = CLASSES[name]()
    a = top_xy(run(det, img, hint=xy))
    b = top_xy(run(det, flipped, hint=mirrored))
    assert abs((a[0] + b[0]) - 24.0) < max(0.05, TOLERANCE[name] / 3), (a, b)
    assert abs(a[1] - b[1]) < max(0.05, TOLERANCE[name] / 3)


@pytest.mark.parametrize("precise, bias", [(True, 0.0), (False, 0.24)])
def test_sift_keypoint_convention(precise, bias):
    """cv2 SIFT keypoints are pixel-centre based only with enable_precise_upscale (OpenCV >= 4.8)."""
    import cv2

    yy, xx = np.mgrid[0:41, 0:41]
    for cx, cy in [(20.0, 20.0), (20.3, 19.6)]:
        img = np.round(30 + 180 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 8.0)).astype(np.uint8)
        kps = cv2.SIFT_create(0, 3, 0.02, 10, 1.6, enable_precise_upscale=precise).detect(img, None)
        best = max(kps, key=lambda k: k.response)
        assert np.allclose(np.array(best.pt) - (cx, cy), bias, atol=0.05), (precise, best.pt)


def test_corner_subpix_scores_marker_above_flat_and_noise(marker):
    det = CornerSubPix()
    rng = np.random.default_rng(1)
    s_marker = det.detect(marker).score.max()
    for other in (np.full((24, 24), 110, np.uint8), rng.integers(0, 256, (24, 24)).astype(np.uint8),
                  rng.integers(90, 130, (24, 24)).astype(np.uint8)):
        got = det.detect(other)
        if len(got):
            assert got.score.max() < 0.25 * s_marker, (got.score.max(), s_marker)
    flat = det.detect(np.full((24, 24), 110, np.uint8))
    assert len(flat) == 0 or flat.score.max() <= 1e-6  # the unchanged seed is no confident detection


def test_corner_subpix_centre_seed_is_the_patch_centre():
    flat = np.full((20, 24), 77, np.uint8)
    det = CornerSubPix(seed="centre", score="symmetry")
    got = det.detect(flat)
    assert np.allclose(got.xy, [[11.5, 9.5]])
    assert got.score.max() <= 1e-6


def test_oracle_honours_the_hint():
    img = np.full((48, 48), 110, np.uint8)
    a, b = np.array([12.2, 12.7]), np.array([35.6, 34.4])
    img[:24, :24] = render(a)[:24, :24]
    img[24:, 24:] = render(b - 24)
    det = OracleCornerSubPix()
    for truth in (a, b):
        hint = truth + np.array([0.4, -0.3])
        got = det.detect_with_hint(img, hint)
        assert len(got) == 1
        assert np.linalg.norm(got.xy[0] - truth) < 0.1
        # the seed is the ROUNDED hint; the score is the notebook's 100 - shift from it
        assert got.score[0] == pytest.approx(100.0 - np.linalg.norm(got.xy[0] - np.round(hint)), abs=1e-6)


def test_oracle_flat_patch_is_not_a_detection_unless_reproducing_the_flaw():
    flat = np.full((24, 24), 110, np.uint8)
    assert len(OracleCornerSubPix().detect_with_hint(flat, np.array([11.5, 11.5]))) == 0
    flawed = OracleCornerSubPix(reject_unmoved=False).detect_with_hint(flat, np.array([11.5, 11.5]))
    assert flawed.score.tolist() == [100.0]
    assert len(OracleCornerSubPix().detect(flat)) == 0  # no hint: seeded at the centre


@pytest.mark.parametrize(
    "cls, options",
    [
        (Harris, {"block_size": 1}),
        (Harris, {"gradient_size": 4}),
        (Harris, {"k": -0.1}),
        (Harris, {"quality_level": 0}),
        (ShiTomasi, {"max_corners": 0}),
        (ShiTomasi, {"k": 0.04}),  # k is Harris-only
        (Sift, {"position": "centroid"}),
        (Sift, {"n_octave_layers": 0}),
        (Sift, {"sigma": "wide"}),
        (CornerSubPix, {"seed": "truth"}),
        (CornerSubPix, {"win_size": 0}),
        (CornerSubPix, {"win_size": 2.5}),
        (CornerSubPix, {"score": "oracle"}),
        (OracleCornerSubPix, {"reject_unmoved": "maybe"}),
        (OracleCornerSubPix, {"windows": 8}),
    ],
)
def test_bad_options_raise_usage_error(cls, options):
    with pytest.raises(UsageError):
        cls(**options)


def test_string_options_are_coerced():
    det = CornerSubPix(win_size="4", seed="centre", epsilon="1e-4")
    assert det.config["win_size"] == 4 and det.config["epsilon"] == 1e-4
    assert OracleCornerSubPix(reject_unmoved="false").config["reject_unmoved"] is False


@pytest.mark.parametrize("name", sorted(NAMES))
@pytest.mark.parametrize("shape", [(1, 1), (3, 3), (5, 7), (9, 9), (24, 24)])
def test_blank_and_tiny_images_give_finite_output(name, shape):
    det = CLASSES[name]()
    got = run(det, np.zeros(shape, np.uint8), hint=np.array([0.0, 0.0]))
    assert isinstance(got, Detections)
    assert np.all(np.isfinite(got.xy)) and np.all(np.isfinite(got.score))
    assert len(got) == 0 or (name in ("corner-subpix",) and got.score.max() <= 1e-6)


@pytest.mark.parametrize("name", sorted(NAMES))
def test_bad_images_raise(name):
    det = CLASSES[name]()
    with pytest.raises(ValueError):
        run(det, np.zeros((24, 24, 3), np.uint8))
    with pytest.raises(ValueError):
        run(det, np.zeros((24, 24), np.float32))


@pytest.mark.parametrize("name", sorted(NAMES))
def test_deterministic_and_batch_equals_single(name, marker):
    det = CLASSES[name]()
    batch = np.stack([marker, marker[::-1].copy(), np.full_like(marker, 50)])
    if det.oracle:
        hints = np.array([TRUE_XY, [TRUE_XY[0], 23 - TRUE_XY[1]], [11.5, 11.5]])
        many = det.detect_batch_with_hints(batch, hints)
        singles = [det.detect_with_hint(im, h) for im, h in zip(batch, hints)]
    else:
        many = det.detect_batch(batch)
        singles = [CLASSES[name]().detect(im) for im in batch]
    for m, s in zip(many, singles):
        np.testing.assert_array_equal(m.xy, s.xy)
        np.testing.assert_array_equal(m.score, s.score)
