"""Frame mode: greedy matching, id matching, threshold, AP and the end-to-end run."""

from __future__ import annotations

import json
import cv2
import numpy as np
import pytest

from fake_plugins import DotFrames

import markerbench
from markerbench.detector import Detections, Detector
from markerbench.scoring.frame_metrics import (FrameMatches, FrameScorer, average_precision, choose_frame_threshold,
                                       match_frame, pr_curve)
from markerbench.plugins import build_registry
from markerbench.hookspecs import hookimpl


def test_greedy_matching_takes_the_higher_score_first() -> None:
    truth = np.array([[10.0, 10.0]])
    pred = np.array([[10.5, 10.0], [10.1, 10.0]])  # the closer one scores lower
    m = match_frame(pred, np.array([0.9, 0.2]), None, truth, None, radius=4)
    assert m.hit.tolist() == [True, False]
    assert m.dxy[0].tolist() == [0.5, 0.0]
    assert m.n_true == 1


def test_each_truth_matched_once_and_radius_respected() -> None:
    truth = np.array([[0.0, 0.0], [20.0, 0.0]])
    pred = np.array([[1.0, 0.0], [0.5, 0.0], [24.5, 0.0], [23.9, 0.0]])
    m = match_frame(pred, np.array([4.0, 3.0, 2.0, 1.0]), None, truth, None, radius=4)
    assert m.hit.tolist() == [True, False, False, True]


def test_ids_restrict_matching_when_both_sides_have_them() -> None:
    truth = np.array([[0.0, 0.0], [2.0, 0.0]])
    pred = np.array([[0.1, 0.0]])
    by_id = match_frame(pred, np.array([1.0]), np.array([7]), truth, np.array([3, 7]), radius=4)
    assert by_id.hit.tolist() == [True] and by_id.dxy[0, 0] == pytest.approx(-1.9)
    wrong_id = match_frame(pred, np.array([1.0]), np.array([5]), truth, np.array([3, 7]), radius=4)
    assert wrong_id.hit.tolist() == [False]
    no_pred_ids = match_frame(pred, np.array([1.0]), None, truth, np.array([3, 7]), radius=4)
    assert no_pred_ids.hit.tolist() == [True] and no_pred_ids.dxy[0, 0] == pytest.approx(0.1)


def test_threshold_ap_and_pr_curve_on_a_known_ranking() -> None:
    # Scores 5..1 with hits T, T, F, T, F over 4 truths.
    m = FrameMatches(np.array([5.0, 4, 3, 2, 1]), np.array([True, True, False, True, False]),
                     np.zeros((5, 2)), n_true=4, n_frames=2)
    recall, precision, thr = pr_curve(m)
    assert recall.tolist() == [0.25, 0.5, 0.5, 0.75, 0.75]
    assert precision.tolist() == pytest.approx([1, 1, 2 / 3, 0.75, 0.6])
    # Envelope: 1 up to recall 0.5, then 0.75 up to 0.75: AP = 0.5 * 1 + 0.25 * 0.75.
    assert average_precision(recall, precision) == pytest.approx(0.6875)
    t, f1 = choose_frame_threshold(m)
    assert 1 < t < 3 and f1 == pytest.approx(2 * 3 / (2 * 3 + 1 + 1))  # keep the top four
    res = FrameScorer(t).__class__(t)
    res.update(m)
    out = res.result()
    assert (out["n_tp"], out["n_fp"], out["n_fn"]) == (3, 1, 1)
    assert out["ap"] == pytest.approx(0.6875)
    assert out["accuracy"] is None


# -- end to end: a fake frame dataset of bright dots and a blob detector ---------------

class BlobCentroids(Detector):
    name = "blob-centroids"
    description = "test: centroids of bright blobs"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        n, _, stats, centroids = cv2.connectedComponentsWithStats((image > 127).astype(np.uint8))
        return Detections(centroids[1:] + [0.25, 0.0], stats[1:, cv2.CC_STAT_AREA].astype(float))


class _Plugin:
    @hookimpl
    def register_detectors(self) -> list[type]:
        return [BlobCentroids]

    @hookimpl
    def register_datasets(self) -> list[type]:
        return [DotFrames]


def test_frame_run_end_to_end(tmp_path) -> None:
    reg = build_registry(extra_plugins=[_Plugin()], load_entrypoints=False)
    res = markerbench.run(detectors="blob-centroids", dataset="dot-frames", n=12, tune_n=6, out=tmp_path / "run",
                          registry=reg, progress=False, timing_n=4, repeats=1)
    row = res.rows[0]
    assert row["status"] == "ok", row.get("error")
    assert row["mode"] == "frame" and row["n_samples"] == 12
    assert row["recall"] == 1.0 and row["precision"] == 1.0 and row["ap"] == pytest.approx(1.0)
    assert row["rmse_px"] == pytest.approx(0.25)  # the detector's deliberate +0.25 px x offset
    assert row["fps_unit"] == "frames/s" and row["frame_size"] == "80x60" and row["fps_single"] > 0
    # Frame detectors are timed one after another, not in interleaved rounds (api.run).
    assert res.doc["config"]["timing"] == "sequential" and "fps_batch_ratio" not in row
    doc = json.loads((tmp_path / "run" / "results.json").read_text())
    assert doc["results"][0]["pr_curve"]["precision"][0] == 1.0
    assert (tmp_path / "run" / "report.md").exists()


def test_frame_defaults_are_frames_not_patches() -> None:
    from markerbench.api import DEFAULT_FRAME_N, default_sizes

    assert default_sizes(DotFrames(), "test", None, None) == (DEFAULT_FRAME_N, 50)


def test_each_detector_is_scored_on_the_truth_it_detects() -> None:
    """charuco-synthetic holds chessboard and ArUco corners: marker-corner detectors get the latter."""
    from markerbench.datasets.synthetic.charuco_frames import CharucoSynthetic

    ds = CharucoSynthetic()
    aruco_view = ds.for_target("marker-corner")
    assert aruco_view.config["targets"] == "aruco" and ds.for_target("x-corner") is ds
    a = next(ds.iter_chunks("test", 1))
    b = next(aruco_view.iter_chunks("test", 1))
    assert np.array_equal(a.images, b.images)  # same frames, other truth
    assert not np.array_equal(a.ids[0][:4], b.ids[0][:4]) or len(a.points[0]) != len(b.points[0])
    assert DotFrames().for_target("marker-corner").name == "dot-frames"  # single-truth datasets: unchanged
