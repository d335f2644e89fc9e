"""NAME-subpix: the CNN's point refined by cornerSubPix, all patches of a batch in one call."""

import cv2
import numpy as np
import pytest

import markerbench_hsmt4ft
from markerbench.testing.checks import KNOWN_CENTRES, marker_images
from markerbench_hsmt4ft.catalog import MODELS_DIR
from markerbench_hsmt4ft.subpix_refine import EPSILON, MOSAIC_MAX, SubpixRefinedDetector, refine_points

SHIPPED = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)


def _one_by_one(images, seeds, win):
    return np.array([cv2.cornerSubPix(im, np.float32(s).reshape(1, 1, 2), (win, win), (-1, -1), CRITERIA).reshape(2)
                     for im, s in zip(images, seeds)], dtype=np.float64)


def test_the_mosaic_call_equals_refining_each_patch_alone():
    """Margins wider than the window: no window sees a neighbour, borders behave as on a lone patch."""
    centres = np.concatenate([KNOWN_CENTRES, [[4.2, 5.1], [19.6, 18.7], [3.3, 19.9]]])  # some near the border
    images = marker_images(centres)
    seeds = centres + np.random.default_rng(0).uniform(-0.4, 0.4, centres.shape)
    for win in (3, 4, 5):
        together = refine_points(images, seeds, win, max_shift=100.0)
        alone = _one_by_one(images, seeds, win)
        assert np.allclose(together, alone, atol=2e-3), np.abs(together - alone).max()


def test_a_batch_larger_than_one_mosaic_keeps_every_point_precise():
    """Float32 points: a long single column of tiles would quantise far ones to 0.001 px and worse."""
    centres = np.tile(KNOWN_CENTRES, (MOSAIC_MAX * 3 // len(KNOWN_CENTRES) + 1, 1))[: MOSAIC_MAX * 3 + 5]
    images = marker_images(KNOWN_CENTRES)
    images = np.tile(images, (len(centres) // len(images) + 1, 1, 1))[: len(centres)]
    seeds = centres + 0.3
    together = refine_points(images, seeds, 4, max_shift=100.0)
    alone = refine_points(images[: len(KNOWN_CENTRES)], seeds[: len(KNOWN_CENTRES)], 4, max_shift=100.0)
    assert np.abs(together - np.tile(alone, (len(centres) // len(alone) + 1, 1))[: len(centres)]).max() < EPSILON


def test_refinement_finds_the_centre_from_a_rough_seed():
    images = marker_images()
    seeds = KNOWN_CENTRES + np.random.default_rng(1).uniform(-0.6, 0.6, KNOWN_CENTRES.shape)
    refined = refine_points(images, seeds)
    assert np.abs(seeds - KNOWN_CENTRES).max() > 0.3
    assert np.abs(refined - KNOWN_CENTRES).max() < 0.1


def test_a_refinement_moving_too_far_or_off_the_patch_keeps_the_seed():
    images = marker_images()[:2]
    seeds = KNOWN_CENTRES[:2] + np.array([[2.0, 0.0], [0.0, 0.3]])
    refined = refine_points(images, seeds, max_shift=1.0)
    assert np.array_equal(refined[0], seeds[0])  # converged 2 px away: not trusted
    assert np.abs(refined[1] - KNOWN_CENTRES[1]).max() < 0.1  # 0.3 px away: refined
    # a seed off the patch stays put rather than being pulled into it
    off = refine_points(images[:1], np.array([[30.0, 11.5]]), max_shift=100.0)
    assert np.array_equal(off[0], [30.0, 11.5])
    assert refine_points(np.zeros((0, 24, 24), np.uint8), np.zeros((0, 2))).shape == (0, 2)


def test_only_patches_scored_as_markers_are_refined():
    class Fake(SubpixRefinedDetector):
        name = "fake-subpix"
        model_path = MODELS_DIR / "absent.onnx"
        manifest_name = "absent"

        def run_raw(self, x):  # every patch: a point 0.4 px right of the first known centre
            n = len(x)
            score = np.where(np.arange(n) % 2 == 0, 0.9, 0.1)
            return np.stack([np.full(n, (KNOWN_CENTRES[0, 0] + 0.4 + 0.5) / 24),
                             np.full(n, (KNOWN_CENTRES[0, 1] + 0.5) / 24), score], axis=1)

    det = Fake()
    det.set_threads(1)
    ims = np.repeat(marker_images()[:1], 4, axis=0)
    out = det.detect_batch(ims)
    assert all(abs(out[i].xy[0, 0] - KNOWN_CENTRES[0, 0]) < 0.05 for i in (0, 2))  # refined
    assert all(abs(out[i].xy[0, 0] - (KNOWN_CENTRES[0, 0] + 0.4)) < 1e-6 for i in (1, 3))  # kept: score 0.1
    assert [float(d.score[0]) for d in out] == pytest.approx([0.9, 0.1, 0.9, 0.1])  # the network's scores


@pytest.mark.skipif("hsmt4ft-s2-subpix" not in SHIPPED, reason="models/hsmt4ft-s2.onnx not exported yet")
def test_fused_shares_give_what_one_thread_and_the_unfused_path_give():
    """Each worker takes its share through network + refinement: the same points and scores,
    in the same order, as one thread and as the two fan-outs (uneven shares included)."""
    rng = np.random.default_rng(3)
    centres = rng.uniform(7.0, 16.0, (301, 2))
    images = marker_images(centres)
    images[::7] = rng.integers(0, 256, images[::7].shape, dtype=np.uint8)  # some without a marker
    got = {}
    for label, threads, fused in (("one", 1, True), ("fused", 2, True), ("unfused", 2, False)):
        det = SHIPPED["hsmt4ft-s2-subpix"]()
        det.fused = fused
        det.set_threads(threads)
        out = det.detect_batch(images)
        got[label] = (np.array([d.xy[0] for d in out]), np.array([d.score[0] for d in out]))
    for label in ("fused", "unfused"):
        # the grid places a patch elsewhere per share; float32 rounding of the placed seed can
        # end the iteration one step apart, within its stopping tolerance (EPSILON = 1e-3 px)
        assert np.allclose(got[label][0], got["one"][0], atol=EPSILON), label
        assert np.allclose(got[label][1], got["one"][1], atol=1e-6), label
    assert np.sqrt(((got["fused"][0] - centres)[1::7] ** 2).mean()) < 0.1  # and it did refine


@pytest.mark.skipif("hsmt4ft-s2-subpix" not in SHIPPED, reason="models/hsmt4ft-s2.onnx not exported yet")
def test_shipped_hybrid_beats_its_network_on_clean_markers():
    images = marker_images()
    plain, hybrid = SHIPPED["hsmt4ft-s2"](), SHIPPED["hsmt4ft-s2-subpix"]()
    err = {}
    for name, det in (("plain", plain), ("hybrid", hybrid)):
        det.set_threads(1)
        xy = np.array([d.xy[0] for d in det.detect_batch(images)])
        err[name] = np.sqrt(((xy - KNOWN_CENTRES) ** 2).mean())
    assert err["hybrid"] < 0.05 and err["hybrid"] < err["plain"] / 2, err


def test_refine_in_frame_moves_rough_points_onto_the_centres_and_guards_the_rest():
    from markerbench.testing.checks import FRAME_CENTRES, frame_scene
    from markerbench_hsmt4ft.subpix_refine import refine_in_frame

    frame = frame_scene()
    rough = FRAME_CENTRES + np.random.default_rng(2).uniform(-0.6, 0.6, FRAME_CENTRES.shape)
    refined = refine_in_frame(frame, rough)
    assert np.abs(refined - FRAME_CENTRES).max() < 0.1 < np.abs(rough - FRAME_CENTRES).max()
    far = refine_in_frame(frame, FRAME_CENTRES[:1] + [2.5, 0.0], max_shift=1.0)
    assert np.array_equal(far, FRAME_CENTRES[:1] + [2.5, 0.0])
    outside = np.array([[-3.0, 10.0], [np.nan, 5.0]])
    assert np.array_equal(refine_in_frame(frame, outside), outside, equal_nan=True)


@pytest.mark.skipif("hsmt4ft-frame" not in SHIPPED, reason="models/hsmt4ft.onnx not exported yet")
def test_frame_detector_subpix_stage_sharpens_the_kit_scene():
    from markerbench.testing.checks import FRAME_CENTRES, frame_scene

    frame = frame_scene()
    err = {}
    for win in (0, 4):
        det = SHIPPED["hsmt4ft-frame"](subpix_win=win)
        det.set_threads(1)
        d = det.detect(frame)
        nearest = np.array([d.xy[np.hypot(*(d.xy - c).T).argmin()] for c in FRAME_CENTRES])
        err[win] = np.sqrt(((nearest - FRAME_CENTRES) ** 2).mean())
    assert err[4] < 0.05 and err[4] < err[0], err
