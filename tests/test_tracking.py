"""Tracking: association, ROI tracking, re-scan, PnP pose and the CLEAR-MOT counts."""

from __future__ import annotations

import json
from typing import Iterator

import cv2
import numpy as np
import pytest

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detections, Detector
from markerbench.hookspecs import hookimpl
from markerbench.plugins import build_registry
from markerbench.workflows.tracking import Pose, Tracker, TrackerConfig, TrackingScorer, track
from markerbench.workflows.tracking.pose import rotation_error_deg, solve_pose
from markerbench.workflows.tracking.tracker import FrameOutput, associate

K = np.array([[300.0, 0, 160.2], [0, 300.0, 120.3], [0, 0, 1]])  # off-centre: no rounding ties
LAYOUT = np.array([[x, y, 0.0] for x in (-0.2, 0.0, 0.2) for y in (-0.1, 0.1)])  # 6 markers on a plate


def _dots(shape: tuple[int, int], pts: np.ndarray) -> np.ndarray:
    """Gaussian spots (sigma 1.5 px) at exact sub-pixel centres."""
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    im = np.full(shape, 20.0)
    for x, y in pts:
        im += 235.0 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 1.5**2))
    return np.clip(np.rint(im), 0, 255).astype(np.uint8)


def plate_pose(i: int) -> tuple[np.ndarray, np.ndarray]:
    """A plate 1 m away that drops and pitches over time."""
    return np.array([0.02 * i * 0.1, 0.0, 0.0]), np.array([0.0, 0.004 * i, 1.0])


class PlateVideo(Dataset):
    """Frames of a moving plate with 6 bright dots, a camera and a known layout."""

    name = "plate-video"
    mode = "frame"
    description = "test video"
    image_shape = (240, 320)
    camera_matrix = K
    dist_coeffs = np.zeros(5)
    frames_per_split = 40

    def size(self, split: str) -> int:
        return self.frames_per_split

    def marker_layout(self) -> dict[int, dict]:
        return {i: {"body": "store", "xyz": LAYOUT[i]} for i in range(len(LAYOUT))}

    def body_pose(self, split: str, i: int, body: str) -> tuple[np.ndarray, np.ndarray]:
        return plate_pose(i)

    def truth(self, i: int) -> np.ndarray:
        r, t = plate_pose(i)
        return cv2.projectPoints(LAYOUT.reshape(-1, 1, 3), r, t, K, self.dist_coeffs)[0].reshape(-1, 2)

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        size = chunk_size or 8
        for s in range(start, start + n, size):
            idx = np.arange(s, min(s + size, start + n))
            pts = [self.truth(int(i)) for i in idx]
            images = np.stack([_dots(self.image_shape, p) for p in pts])
            ids = [np.arange(len(LAYOUT), dtype=np.int64) for _ in idx]
            yield Chunk(idx, images, pts, ids)


class BlobCentroids(Detector):
    name = "blob-centroids"
    description = "test: centroids of bright blobs"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        n, labels = cv2.connectedComponents((image > 60).astype(np.uint8))
        w = np.maximum(image.astype(np.float64) - 20.0, 0.0)
        yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
        xy, score = [], []
        for k in range(1, n):  # intensity-weighted centroids: sub-pixel accurate on the spots
            m = labels == k
            s = w[m].sum()
            xy.append([(w[m] * xx[m]).sum() / s, (w[m] * yy[m]).sum() / s])
            score.append(1.0)  # every spot is a marker here
        return Detections(np.array(xy).reshape(-1, 2), np.array(score))


class CountingBlobs(BlobCentroids):
    calls: list[tuple[int, int]] = []

    def detect(self, image: np.ndarray) -> Detections:
        CountingBlobs.calls.append(image.shape)
        return super().detect(image)


class _Plugin:
    @hookimpl
    def register_detectors(self) -> list[type]:
        return [BlobCentroids]

    @hookimpl
    def register_datasets(self) -> list[type]:
        return [PlateVideo]


def test_association_pairs_globally_nearest_first() -> None:
    pred = np.array([[0.0, 0.0], [3.0, 0.0]])
    det = np.array([[2.0, 0.0], [3.2, 0.0], [50.0, 0.0]])
    assert sorted(associate(pred, det, gate=5)) == [(0, 0), (1, 1)]
    assert associate(pred, det, gate=0.1) == []


def test_pnp_recovers_a_known_pose() -> None:
    r, t = np.array([0.1, -0.2, 0.05]), np.array([0.05, -0.02, 1.2])
    img = cv2.projectPoints(LAYOUT.reshape(-1, 1, 3), r, t, K, np.zeros(5))[0].reshape(-1, 2)
    pose = solve_pose(LAYOUT, img, K, np.zeros(5))
    assert pose is not None and np.allclose(pose.tvec, t, atol=1e-6)
    assert rotation_error_deg(pose.rvec, r) < 1e-4
    bad = img.copy()
    bad[0] += 30.0  # one gross outlier: RANSAC (6 points) rejects it
    pose = solve_pose(LAYOUT, bad, K, np.zeros(5), Pose(r + 0.01, t + 0.01))
    assert pose is not None and pose.n_inliers == 5 and np.allclose(pose.tvec, t, atol=1e-4)


def test_scorer_counts_id_switches_and_fragments() -> None:
    s = TrackingScorer(radius=2)
    truth = np.array([[10.0, 10.0]])

    def out(track: int | None) -> FrameOutput:
        ids = [] if track is None else [track]
        xy = np.zeros((0, 2)) if track is None else truth.copy()
        return FrameOutput(0, np.array(ids, np.int64), np.array(ids, np.int64), xy, np.ones(len(ids)), False, {},
                           1, 0.0, 0.0)

    for t in (1, 1, None, 1, 2):  # lost once (a fragment), then handed to another track (a switch)
        s.update(out(t), truth, np.array([7]))
    r = s.result()
    assert (r["tp"], r["fn"], r["fp"], r["id_switches"], r["fragmentations"]) == (4, 1, 0, 1, 1)
    assert r["mota"] == pytest.approx(1 - (1 + 0 + 1) / 5)


def test_roi_tracking_without_a_scene_keeps_ids_and_avoids_full_scans() -> None:
    CountingBlobs.calls = []
    ds = PlateVideo()
    tracker = Tracker(CountingBlobs(), TrackerConfig(roi=True, roi_size=32, threshold=0.0))
    seen = []
    for chunk in ds.iter_chunks("test", 30):
        for i in range(len(chunk)):
            seen.append(tracker.step(chunk.images[i]))
    assert seen[0].scanned and not any(o.scanned for o in seen[1:])
    assert all(len(o.track_ids) == 6 for o in seen)
    assert all(np.array_equal(o.track_ids, seen[0].track_ids) for o in seen)  # no identity changes
    assert CountingBlobs.calls[0] == (240, 320) and set(CountingBlobs.calls[1:]) == {(32, 32)}


def test_track_with_scene_gives_pose_and_metrics(tmp_path) -> None:
    reg = build_registry(extra_plugins=[_Plugin()], load_entrypoints=False)
    doc = track("blob-centroids", "plate-video", out=tmp_path, n=40, tune_n=4, roi_size=32, compare_frames=5,
                registry=reg, progress=False, gif_frames=5)
    row = doc["results"][0]
    assert row["id_switches"] == 0 and row["mota"] == pytest.approx(1.0)
    assert row["rmse_px"] < 0.1  # weighted centroids of truncated Gaussian spots: ~0.05 px
    assert row["pose_store_frames_solved"] == 40
    assert row["pose_store_t_mm_median"] < 2.0 and row["pose_store_r_deg_median"] < 0.3
    assert row["fps_tracking"] > 0 and row["fps_full_scan"] > 0
    for name in ("tracking.json", "tracking.md", "tracks_blob-centroids.csv", "pose_blob-centroids.csv",
                 "tracking_blob-centroids.gif", "trajectory_blob-centroids.png"):
        assert (tmp_path / name).exists(), name
    assert json.loads((tmp_path / "tracking.json").read_text())["results"][0]["detector"] == "blob-centroids"


def test_lost_markers_trigger_a_rescan() -> None:
    ds = PlateVideo()
    tracker = Tracker(BlobCentroids(), TrackerConfig(roi=True, roi_size=32, threshold=0.0))
    frames = [c.images[i] for c in ds.iter_chunks("test", 6) for i in range(len(c))]
    outs = [tracker.step(f) for f in frames[:3]]
    outs.append(tracker.step(np.full_like(frames[3], 20)))  # every marker vanishes for a frame
    outs.append(tracker.step(frames[4]))
    assert not outs[2].scanned and len(outs[3].track_ids) == 0 and outs[4].scanned


class CodedBlobs(BlobCentroids):
    """Returns ids (like ArUco/ChArUco): the id of a spot is its rank along x."""

    name = "coded-blobs"

    def detect(self, image: np.ndarray) -> Detections:
        d = super().detect(image)
        order = np.argsort(d.xy[:, 0] * 1000 + d.xy[:, 1])
        ids = np.empty(len(d), dtype=np.int64)
        ids[order] = np.arange(len(d))
        return Detections(d.xy, d.score, ids)


def test_coded_detections_are_tracked_by_their_ids() -> None:
    ds = PlateVideo()
    tracker = Tracker(CodedBlobs(), TrackerConfig(roi=True, threshold=0.0))
    outs = [tracker.step(c.images[i]) for c in ds.iter_chunks("test", 5) for i in range(len(c))]
    assert all(o.scanned for o in outs)  # a code needs the whole marker: always a full scan
    assert all(o.track_ids.tolist() == list(range(6)) for o in outs)
    assert np.allclose(outs[3].xy[np.argsort(outs[3].xy[:, 0] * 1000 + outs[3].xy[:, 1])],
                       outs[3].xy[outs[3].track_ids])
