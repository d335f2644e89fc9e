"""Frame-mode bootstrap: frames are the resampling unit, comparisons paired over the true points both
rows matched, the low-recall rule as in patch mode, and the run/rescore path fills them."""

from __future__ import annotations

import copy
import json
import math

import cv2
import numpy as np
import pytest

from fake_plugins import DotFrames

import markerbench
from markerbench.detector import Detections, Detector
from markerbench.hookspecs import hookimpl
from markerbench.plugins import build_registry
from markerbench.running.predictions import FrameCacheWriter, FrameRecord, frame_cache_name
from markerbench.scoring import coverage
from markerbench.scoring import frame_uncertainty as FU
from markerbench.scoring.score import score_frames

RADIUS = 4.0


# -- synthetic frame caches ---------------------------------------------------------------

def _truth(n_frames: int) -> list[np.ndarray]:
    """(M_f, 2) true points per frame, 50 px apart, so a detection within 4 px has one candidate."""
    rng = np.random.default_rng(99)
    out = []
    for _ in range(n_frames):
        m = int(rng.integers(3, 9))
        out.append(np.stack([np.arange(m) * 50.0 + 20, np.full(m, 30.0)], axis=1) + rng.uniform(-2, 2, (m, 2)))
    return out


def _detector(truth: list[np.ndarray], sigma: float, p_find: float, seed: int
              ) -> tuple[list[FrameRecord], list[np.ndarray], list[np.ndarray]]:
    """Frames of a detector finding each true point with probability ``p_find`` (error N(0, sigma) per axis,
    far below the radius) plus, in some frames, one far-off false detection; with the found masks and
    the errors of the found points (per frame)."""
    rng = np.random.default_rng(seed)
    frames, found, errs = [], [], []
    for i, t in enumerate(truth):
        hit = rng.random(len(t)) < p_find
        e = rng.normal(0, sigma, (int(hit.sum()), 2))
        pred = t[hit] + e
        if rng.random() < 0.3:
            pred = np.r_[pred, [[1000.0, 1000.0]]]
        frames.append(FrameRecord(i, pred, rng.uniform(0.5, 1.0, len(pred)), None, t, None))
        found.append(hit)
        errs.append(e)
    return frames, found, errs


def _write(pred_dir, name: str, frames: list[FrameRecord]) -> None:
    w = FrameCacheWriter(pred_dir / frame_cache_name(name, "toy-frames", "test"), len(frames))
    for f in frames:
        w.write(f)
    w.close()


def _doc(tmp_path, specs: dict[str, list[FrameRecord]]) -> dict:
    """A results document of frame rows scored as a run scores them (threshold from the same frames)."""
    pred_dir = tmp_path / "predictions"
    pred_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, frames in specs.items():
        _write(pred_dir, name, frames)
        row = {"detector": name, "dataset": "toy-frames", "split": "test", "status": "ok", "mode": "frame",
               "target": "x-corner"}
        row.update(score_frames(frames, frames, RADIUS).row_fields())
        rows.append(row)
    doc = {"config": {"radius_px": RADIUS}, "results": rows}
    coverage.add_coverage(doc, pred_dir)  # the low-recall flags, as fairness.finish sets them first
    return doc


@pytest.fixture(scope="module")
def pair():
    truth = _truth(120)
    full = _detector(truth, 0.3, 0.98, 1)
    few = _detector(truth, 0.05, 0.3, 2)
    return truth, full, few


def test_low_recall_precise_row_is_not_called_better_and_counts_the_points_both_matched(tmp_path, pair):
    _, (full, found_a, _), (few, found_b, _) = pair
    doc = _doc(tmp_path, {"complete": full, "few-but-precise": few})
    a, b = doc["results"]
    assert not a["low_recall"] and b["low_recall"] and b["rmse_px"] < 0.5 * a["rmse_px"]
    FU.add_frame_uncertainty(doc, tmp_path / "predictions", 300, seed=0)
    (c,) = [c for c in doc["comparisons"] if c["metric"] == "rmse_px"]
    assert c["a"] == "complete" and c["b"] == "few-but-precise"
    assert c["ci"][0] > 0  # b is clearly more precise on the common points ...
    assert c["verdict"] == "not called: low recall" and c["winner"] is None  # ... but not called better
    assert "few-but-precise is more precise" in c["note"] and "true points both matched" in c["note"]
    n_both = int(sum(np.count_nonzero(fa & fb) for fa, fb in zip(found_a, found_b)))
    assert c["n_both"] == n_both > 0 and c["on"] == "true points both matched"
    (f1,) = [c for c in doc["comparisons"] if c["metric"] == "f1"]
    assert f1["verdict"] == "A better" and f1["winner"] == "complete"
    info = doc["bootstrap"]["frame_rows"]
    assert info["unit"].startswith("frame") and info["rows"] == 2 and "median_err_px" in info["metrics"]


def test_point_estimates_equal_a_direct_computation(tmp_path, pair):
    truth, (full, found_a, err_a), (few, found_b, err_b) = pair
    doc = _doc(tmp_path, {"complete": full, "few-but-precise": few})
    rows = [FU.FrameRow(r, f, RADIUS) for r, f in zip(doc["results"], (full, few))]
    boot = FU.bootstrap_frames(rows, 50, seed=3)
    # The paired RMSE: each row over the true points both matched, from the generated errors.
    both = [fa & fb for fa, fb in zip(found_a, found_b)]
    sq_a = np.concatenate([np.sum(e[m[fa]] ** 2, axis=1) for e, m, fa in zip(err_a, both, found_a)])
    sq_b = np.concatenate([np.sum(e[m[fb]] ** 2, axis=1) for e, m, fb in zip(err_b, both, found_b)])
    assert boot["pair_rmse_point"][0, 1] == pytest.approx(math.sqrt(sq_a.mean()), rel=1e-12)
    assert boot["pair_rmse_point"][1, 0] == pytest.approx(math.sqrt(sq_b.mean()), rel=1e-12)
    (c,) = [c for c in FU.compare_frames(rows, boot) if c["metric"] == "rmse_px"]
    assert c["a_value"] == pytest.approx(math.sqrt(sq_a.mean()), rel=1e-12)
    assert c["delta"] == pytest.approx(math.sqrt(sq_a.mean()) - math.sqrt(sq_b.mean()), rel=1e-12)
    # Each row's full-sample metrics are the run's (frame_metrics), so the intervals are about them.
    for r, row in zip(rows, doc["results"]):
        p = r.point()
        for m in ("rmse_px", "rmse_axis_px", "precision", "recall", "f1", "median_err_px"):
            assert p[m] == pytest.approx(row[m], rel=1e-12), m
        assert int(r.tp.sum()) == row["n_tp"] and int(r.fp.sum()) == row["n_fp"]
        # Unit frame weights give the plain median.
        assert FU._weighted_medians(r, np.ones((1, r.n)))[0] == pytest.approx(row["median_err_px"], rel=1e-12)


def test_intervals_are_seeded_cover_the_estimate_and_shrink_with_more_frames(tmp_path):
    def widths(n_frames: int, seed: int = 0) -> tuple[dict, dict]:
        truth = _truth(n_frames)
        doc = _doc(tmp_path / f"n{n_frames}", {"a": _detector(truth, 0.3, 0.9, 1)[0],
                                               "b": _detector(truth, 0.2, 0.8, 2)[0]})
        FU.add_frame_uncertainty(doc, tmp_path / f"n{n_frames}" / "predictions", 200, seed=seed)
        return doc, {m: doc["results"][0][f"{m}_ci"][1] - doc["results"][0][f"{m}_ci"][0]
                     for m in ("rmse_px", "f1", "recall", "median_err_px")}

    small, w_small = widths(40)
    again, _ = widths(40)
    other, _ = widths(40, seed=1)
    assert [r["rmse_px_ci"] for r in again["results"]] == [r["rmse_px_ci"] for r in small["results"]]
    assert again["comparisons"] == small["comparisons"]
    assert other["results"][0]["rmse_px_ci"] != small["results"][0]["rmse_px_ci"]
    for r in small["results"]:
        for m in FU.U.METRICS:
            lo, hi = r[f"{m}_ci"]
            assert lo <= r[m] + 1e-12 and r[m] <= hi + 1e-12 and lo < hi, (r["detector"], m)
    _, w_large = widths(640)
    for m, w in w_small.items():
        assert w_large[m] < 0.6 * w, m  # 16x the frames: about a quarter of the width


# -- end to end: a run on a small frame dataset, then `markerbench report` ------------------

class OffsetBlobs(Detector):
    name = "offset-blobs"
    description = "test: blob centroids, 0.25 px off in x"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        _, _, stats, centroids = cv2.connectedComponentsWithStats((image > 127).astype(np.uint8))
        return Detections(centroids[1:] + [0.25, 0.0], stats[1:, cv2.CC_STAT_AREA].astype(float))


class LeftBlobs(Detector):
    name = "left-blobs"
    description = "test: exact blob centroids, left third of the frame only"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        _, _, stats, centroids = cv2.connectedComponentsWithStats((image > 127).astype(np.uint8))
        keep = centroids[1:, 0] < 30
        return Detections(centroids[1:][keep], stats[1:, cv2.CC_STAT_AREA][keep].astype(float))


class _Plugin:
    @hookimpl
    def register_detectors(self) -> list[type]:
        return [OffsetBlobs, LeftBlobs]

    @hookimpl
    def register_datasets(self) -> list[type]:
        return [DotFrames]


def test_frame_run_and_report_fill_comparisons(tmp_path):
    reg = build_registry(extra_plugins=[_Plugin()], load_entrypoints=False)
    out = tmp_path / "run"
    res = markerbench.run(detectors="offset-blobs,left-blobs", dataset="dot-frames", n=24, tune_n=6, out=out,
                          registry=reg, progress=False, fps=False, in_process=True, bootstrap=200)
    offset, left = res.rows
    assert offset["status"] == left["status"] == "ok" and offset["recall"] == 1.0 and left["recall"] < 0.6
    doc = copy.deepcopy(res.doc)
    frame = doc["comparisons"]  # filled by api.run itself, frames as the resampling unit
    assert sorted(c["metric"] for c in frame) == ["f1", "rmse_px"]
    (rmse,) = [c for c in frame if c["metric"] == "rmse_px"]
    assert rmse["on"] == "true points both matched"
    assert rmse["verdict"] == "not called: low recall" and rmse["n_both"] == left["n_tp"]
    assert rmse["a_value"] == pytest.approx(0.25) and rmse["b_value"] == pytest.approx(0.0, abs=1e-9)
    assert doc["bootstrap"]["method"] == FU.FRAME_METHOD and "skipped" not in doc["bootstrap"]
    assert offset["rmse_px"] is not None and doc["results"][0]["rmse_px_ci"] == pytest.approx([0.25, 0.25])
    # `markerbench report` rescores from the caches and bootstraps the frame rows again, identically.
    again = markerbench.api.rescore(out)
    assert again.doc["comparisons"] == doc["comparisons"]
    assert json.loads((out / "results.json").read_text())["results"][1]["f1_ci"] == doc["results"][1]["f1_ci"]
    md = (out / "report.md").read_text()
    section = md.split("## Pairwise comparisons")[1].split("\n## ")[0]
    assert f"{rmse['n_both']:,} true points both matched" in section and "not called: low recall" in section
    assert "test frames resampled" in md and "Compared on" in (out / "report.html").read_text()
