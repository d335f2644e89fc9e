"""Tracking metrics (MOTA, MOTP, IDF1 and their counts) against py-motmetrics, and how ``track`` shows them."""

from __future__ import annotations

import itertools
import json
from typing import Any, Iterator

import numpy as np
import pytest

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detections, Detector
from markerbench.hookspecs import hookimpl
from markerbench.plugins import build_registry, set_registry
from markerbench.workflows.tracking import TrackingScorer
from markerbench.workflows.tracking.metrics import min_cost_assignment
from markerbench.workflows.tracking.tracker import FrameOutput, associate

RADIUS = 4.0
#: py-motmetrics name -> TrackingScorer.result() key.
SAME = {"mota": "mota", "motp": "motp_px", "idf1": "idf1", "idp": "idp", "idr": "idr",
        "num_switches": "id_switches", "num_fragmentations": "fragmentations", "num_misses": "fn",
        "num_false_positives": "fp", "num_objects": "n_true", "num_predictions": "n_reported",
        "precision": "precision", "recall": "recall"}

Frame = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # true ids, true xy, track ids, reported xy


def _output(xy: np.ndarray, tracks: np.ndarray) -> FrameOutput:
    tracks = np.asarray(tracks, np.int64)
    return FrameOutput(0, tracks, tracks, np.asarray(xy, np.float64).reshape(-1, 2), np.ones(len(tracks)), False,
                       {}, 0, 0.0, 0.0)


def _ours(frames: list[Frame]) -> dict[str, Any]:
    scorer = TrackingScorer(RADIUS)
    for gids, gxy, tids, txy in frames:
        scorer.update(_output(txy, tids), gxy, gids)
    return scorer.result()


def _motmetrics(frames: list[Frame]) -> dict[str, float]:
    mm = pytest.importorskip("motmetrics")
    acc = mm.MOTAccumulator(auto_id=True)
    for gids, gxy, tids, txy in frames:
        d = np.hypot(gxy[:, None, 0] - txy[None, :, 0], gxy[:, None, 1] - txy[None, :, 1])
        acc.update(list(gids), list(tids), np.where(d <= RADIUS, d, np.nan))  # Euclidean px; NaN: too far to pair
    summary = mm.metrics.create().compute(acc, metrics=list(SAME), name="seq")
    return {k: float(summary[k].iloc[0]) for k in SAME}


def _sequence(seed: int, markers: int = 8, n_frames: int = 50) -> list[Frame]:
    """Markers drifting over a field; a tracker that misses, jumps, swaps ids, starts new tracks, reports clutter."""
    rng = np.random.default_rng(seed)
    start, velocity = rng.uniform(0, 60, (markers, 2)), rng.normal(0, 0.8, (markers, 2))
    track_of = {k: 100 + k for k in range(markers)}
    new_ids = itertools.count(1000)
    frames = []
    for f in range(n_frames):
        visible = [k for k in range(markers) if rng.uniform() > 0.1]  # markers leave the view and come back
        gxy = np.array([start[k] + f * velocity[k] for k in visible]).reshape(-1, 2)
        if len(visible) >= 2 and rng.uniform() < 0.1:  # two tracks swap their markers
            a, b = rng.choice(visible, 2, replace=False)
            track_of[a], track_of[b] = track_of[b], track_of[a]
        txy, tids = [], []
        for i, k in enumerate(visible):
            u = rng.uniform()
            if u < 0.1:  # missed this frame
                continue
            if u < 0.15:  # picked up again under a new track id
                track_of[k] = next(new_ids)
            jump = 6.0 if rng.uniform() < 0.05 else 1.0  # now and then beyond the radius: an FN and an FP
            txy.append(gxy[i] + rng.normal(0, 1.5, 2) * jump)
            tids.append(track_of[k])
        for _ in range(rng.poisson(0.5)):  # clutter
            txy.append(rng.uniform(0, 80, 2))
            tids.append(next(new_ids))
        frames.append((np.array(visible, np.int64), gxy, np.array(tids, np.int64), np.array(txy).reshape(-1, 2)))
    return frames


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_metrics_equal_py_motmetrics_on_a_sequence_with_switches_misses_and_false_positives(seed: int) -> None:
    frames = _sequence(seed)
    ref, ours = _motmetrics(frames), _ours(frames)
    assert ref["num_switches"] > 0 and ref["num_misses"] > 0 and ref["num_false_positives"] > 0
    assert ref["num_fragmentations"] > 0 and 0 < ref["idf1"] < ref["recall"]
    for mm_name, key in SAME.items():
        assert ours[key] == pytest.approx(ref[mm_name], abs=1e-9, rel=0), mm_name


def test_a_marker_keeps_its_track_while_in_radius_even_when_another_point_is_nearer() -> None:
    # Frame 0: marker 1 on track 10, marker 2 on track 20. Frame 1: track 20's point is nearer
    # marker 1 than track 10's is, but track 10 is still within the radius: no switch (CLEAR-MOT).
    # Greedy nearest-first pairing would give marker 1 to track 20 and count two switches.
    g = np.array([[10.0, 10.0], [15.0, 10.0]])
    frames = [(np.array([1, 2]), g, np.array([10, 20]), g + [[0.1, 0.0], [-0.2, 0.0]]),
              (np.array([1, 2]), g, np.array([10, 20]), np.array([[13.0, 10.3], [11.2, 10.0]]))]
    assert sorted(associate(frames[1][1], frames[1][3], RADIUS)) == [(0, 1), (1, 0)]  # greedy: swapped
    ours = _ours(frames)
    assert (ours["tp"], ours["id_switches"], ours["mota"], ours["idf1"]) == (4, 0, 1.0, 1.0)
    assert ours["motp_px"] == pytest.approx((0.1 + 0.2 + np.hypot(3.0, 0.3) + 3.8) / 4)
    ref = _motmetrics(frames)
    assert all(ours[k] == pytest.approx(ref[m], abs=1e-9, rel=0) for m, k in SAME.items())


def test_the_assignment_pairs_the_most_points_then_the_least_distance() -> None:
    # Nearest-first would take (0, 0) at 1.0 and leave row 1 alone; two pairs (1.5 + 1.2) are better.
    cost = np.array([[1.0, 1.5], [1.2, np.nan]])
    assert min_cost_assignment(cost) == [(0, 1), (1, 0)]
    rng = np.random.default_rng(7)
    for _ in range(300):  # against brute force over every injective pairing
        n, m = (int(v) for v in rng.integers(1, 6, 2))
        c = rng.uniform(0, 4, (n, m))
        c[rng.uniform(size=(n, m)) < 0.4] = np.nan
        got = min_cost_assignment(c)
        assert len({r for r, _ in got}) == len(got) == len({k for _, k in got})
        assert all(np.isfinite(c[r, k]) for r, k in got)
        best = (0, 0.0)
        for pick in itertools.permutations(range(max(n, m)), min(n, m)):  # columns per row, or rows per column
            cand = zip(range(n), pick) if n <= m else zip(pick, range(m))
            pairs = [(r, k) for r, k in cand if np.isfinite(c[r, k])]
            best = max(best, (len(pairs), -sum(c[r, k] for r, k in pairs)))
        assert (len(got), -sum(c[r, k] for r, k in got)) == pytest.approx(best)


def test_without_true_ids_identities_are_not_scored() -> None:
    # The same two points listed in a different order each frame: with no ids, the order says nothing.
    g = np.array([[10.0, 10.0], [30.0, 10.0]])
    scorer = TrackingScorer(RADIUS)
    for k in range(4):
        order = [0, 1] if k % 2 == 0 else [1, 0]
        scorer.update(_output(g + 0.5, np.array([1, 2])), g[order], None)
    r = scorer.result()
    assert r["true_ids"] is False and (r["tp"], r["fp"], r["fn"]) == (8, 0, 0)
    assert r["id_switches"] is None and r["mota"] is None and r["idf1"] is None
    assert r["motp_px"] == pytest.approx(np.hypot(0.5, 0.5)) and r["recall"] == 1.0


# -- track on the command line ---------------------------------------------------------


class ThreeDots(Dataset):
    """Three bright dots drifting right, with ids."""

    name = "three-dots"
    mode = "frame"
    description = "test: three moving dots"

    def size(self, split: str) -> int:
        return 12

    def truth(self, i: int) -> np.ndarray:
        return np.array([[20.0 + 0.7 * i, 20.3], [50.2 + 0.7 * i, 40.6], [30.4 + 0.7 * i, 60.1]])

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        yy, xx = np.mgrid[:80, :96]
        for s in range(start, start + n, chunk_size or 8):
            idx = np.arange(s, min(s + (chunk_size or 8), start + n))
            pts = [self.truth(int(i)) for i in idx]
            ims = [np.clip(20 + sum(235 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / 4.5) for x, y in p), 0, 255)
                   for p in pts]
            yield Chunk(idx, np.stack(ims).astype(np.uint8), pts, [np.arange(3, dtype=np.int64) for _ in idx])


class Centroids(Detector):
    name = "dot-centroids"
    description = "test: intensity-weighted centroids of bright blobs"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        import cv2

        n, labels = cv2.connectedComponents((image > 60).astype(np.uint8))
        w = np.maximum(image.astype(np.float64) - 20.0, 0.0)
        yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
        xy = [[(w[labels == k] * xx[labels == k]).sum() / w[labels == k].sum(),
               (w[labels == k] * yy[labels == k]).sum() / w[labels == k].sum()] for k in range(1, n)]
        return Detections(np.array(xy).reshape(-1, 2), np.ones(len(xy)))


class _Plugin:
    @hookimpl
    def register_detectors(self) -> list[type]:
        return [Centroids]

    @hookimpl
    def register_datasets(self) -> list[type]:
        return [ThreeDots]


def test_track_prints_a_summary_table_and_writes_the_metrics(tmp_path, capsys) -> None:
    from markerbench.commands.cli import main

    set_registry(build_registry(extra_plugins=[_Plugin()], load_entrypoints=False))
    try:
        code = main(["track", "three-dots", "--detectors", "dot-centroids", "--n", "12", "--tune-n", "4",
                     "--roi-size", "24", "--compare-frames", "3", "--gif-frames", "0", "--quiet",
                     "--out", str(tmp_path)])
    finally:
        set_registry(None)
    assert code == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["detector", "frames", "recall", "precision", "rmse", "px", "MOTA", "IDF1", "MOTP", "px",
                                "frames/s"]
    cells = lines[1].split()
    assert cells[:2] == ["dot-centroids", "12"] and cells[2:4] == ["1.000", "1.000"]  # every dot found, nothing else
    assert cells[5:7] == ["1.000", "1.000"]  # MOTA, IDF1: one track per dot throughout
    assert "# markerbench tracking" not in out and "|" not in out  # the Markdown report stays in its file
    row = json.loads((tmp_path / "tracking.json").read_text())["results"][0]
    assert row["idf1"] == 1.0 and row["motp_px"] < 0.1 and row["mota"] == 1.0
    md = (tmp_path / "tracking.md").read_text()
    assert "| IDF1 |" in md and "| MOTP px |" in md
