"""NAME-saddle: the CNN finds and scores the marker, markerbench's saddle-point refiner places it."""

import numpy as np
import pytest

import markerbench_hsmt4ft
from markerbench.testing import DetectorContract
from markerbench.testing.checks import KNOWN_CENTRES, marker_images
from markerbench_hsmt4ft.catalog import MODELS_DIR
from markerbench_hsmt4ft.saddle_refine import SADDLE_MODELS, SaddleRefinedDetector, shipped_saddle_detectors

SHIPPED = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
needs_s2 = pytest.mark.skipif("hsmt4ft-s2-saddle" not in SHIPPED, reason="models/hsmt4ft-s2.onnx not exported yet")


@needs_s2
class TestS2SaddleContract(DetectorContract):
    detector_name = "hsmt4ft-s2-saddle"


@needs_s2
class TestS2SaddleOtherWindowContract(DetectorContract):
    detector_name = "hsmt4ft-s2-saddle"
    detector_options = {"sigma": 1.0, "half_window": 4, "window_sigma": 3.0, "min_score": 0.0}


@pytest.mark.skipif("hsmt4ft-wider-saddle" not in SHIPPED, reason="models/hsmt4ft-wider.onnx not exported yet")
class TestWiderSaddleContract(DetectorContract):
    detector_name = "hsmt4ft-wider-saddle"


def _fake(points: np.ndarray, scores: np.ndarray, **options) -> SaddleRefinedDetector:
    """A SaddleRefinedDetector whose 'network' returns ``points`` (pixel-centre (x, y)) and ``scores``."""

    class Fake(SaddleRefinedDetector):
        name = "fake-saddle"
        model_path = MODELS_DIR / "absent.onnx"
        manifest_name = "absent"

        def run_raw(self, x):
            xy = (points[: len(x)] + 0.5) / 24.0  # the networks' pixel-edge units
            return np.c_[xy, scores[: len(x)]]

    det = Fake(**options)
    det.set_threads(1)
    return det


def test_only_trusted_refinements_of_patches_scored_as_markers_move_the_point():
    images = np.concatenate([marker_images()[:3], np.full((1, 24, 24), 90, np.uint8)])
    cnn = np.r_[KNOWN_CENTRES[:3] + [[0.4, -0.3], [0.4, -0.3], [1.6, 0.0]], [[11.5, 11.5]]]
    scores = np.array([0.9, 0.1, 0.9, 0.9])
    out = _fake(cnn, scores, max_shift=1.0).detect_batch(images)
    assert np.abs(out[0].xy[0] - KNOWN_CENTRES[0]).max() < 0.02  # refined
    assert np.array_equal(out[1].xy[0], cnn[1])  # score 0.1 < min_score: the network's point
    assert np.array_equal(out[2].xy[0], cnn[2])  # would move 1.6 px > max_shift: the network's point
    assert np.array_equal(out[3].xy[0], cnn[3])  # flat patch: no saddle, the network's point
    assert [float(d.score[0]) for d in out] == pytest.approx(scores.tolist())  # the network's scores
    wide = _fake(cnn, scores, max_shift=3.0, min_score=0.0).detect_batch(images)
    assert all(np.abs(wide[i].xy[0] - KNOWN_CENTRES[i]).max() < 0.02 for i in range(3))


def test_no_model_file_no_detector(tmp_path):
    assert shipped_saddle_detectors(tmp_path) == []
    assert set(SADDLE_MODELS) == {"hsmt4ft-s2", "hsmt4ft-wider", "hsmt4ft-s2-robust", "hsmt4ft-wider-robust"}


@needs_s2
def test_fused_shares_give_what_one_thread_and_the_unfused_path_give():
    """Each worker takes its share through network + refinement: the same points and scores, in the
    same order, as one thread and as the two fan-outs (uneven shares and marker-less patches included).
    Every patch is refined on its own, so this holds to round-off, not to a stopping tolerance."""
    rng = np.random.default_rng(3)
    centres = rng.uniform(7.0, 16.0, (301, 2))
    images = marker_images(centres)
    images[::7] = rng.integers(0, 256, images[::7].shape, dtype=np.uint8)
    got = {}
    for label, threads, fused in (("one", 1, True), ("fused", 2, True), ("unfused", 2, False)):
        det = SHIPPED["hsmt4ft-s2-saddle"]()
        det.fused = fused
        det.set_threads(threads)
        out = det.detect_batch(images)
        got[label] = (np.array([d.xy[0] for d in out]), np.array([d.score[0] for d in out]))
    for label in ("fused", "unfused"):
        assert np.allclose(got[label][0], got["one"][0], atol=1e-9), label
        assert np.allclose(got[label][1], got["one"][1], atol=1e-6), label
    markers = np.ones(len(centres), bool)
    markers[::7] = False
    assert np.sqrt(((got["fused"][0] - centres)[markers] ** 2).mean()) < 0.03


@needs_s2
def test_shipped_hybrid_beats_its_network_and_the_cornersubpix_hybrid_on_clean_markers():
    """The kit's markers: measured rms 0.004 px after the saddle refiner, 0.029 after cornerSubPix,
    0.16 from hsmt4ft-s2 alone."""
    images = marker_images()
    err = {}
    for name in ("hsmt4ft-s2", "hsmt4ft-s2-subpix", "hsmt4ft-s2-saddle"):
        det = SHIPPED[name]()
        det.set_threads(1)
        xy = np.array([d.xy[0] for d in det.detect_batch(images)])
        err[name] = np.sqrt(((xy - KNOWN_CENTRES) ** 2).mean())
    assert err["hsmt4ft-s2-saddle"] < 0.015, err
    assert err["hsmt4ft-s2-saddle"] < err["hsmt4ft-s2-subpix"] / 2 < err["hsmt4ft-s2"] / 2, err
