"""Multi-marker tracking over a video: ROI prediction, association, re-scan, PnP pose.

Per frame:
1. Predict where every marker is: with a known marker layout (a :class:`Scene`), by
   reprojecting the layout through the last PnP pose of the marker's body (the nominal
   installation pose before the first fix); otherwise from each track's last position
   and velocity.
2. Detect: a full-frame scan on the first frame, after a divergence or loss, every
   ``rescan_every`` frames, or always when ROI tracking is off; otherwise the detector
   runs on one ``roi_size`` square crop per predicted marker (batched).
3. Associate detections scoring >= ``threshold`` with predictions: globally nearest
   pairs first, within ``gate_px`` (``acquire_gate_px`` while acquiring).
4. Pose: cv2.solvePnP (RANSAC from 6 points) per body with >= 4 matched markers.
5. Divergence: a pose whose reprojection RMS exceeds ``divergence_px``, or fewer than
   ``min_matched_fraction`` of the expected markers found, triggers a re-scan next frame.

The tracker never sees ground truth; a Scene holds only what is known before a flight:
camera intrinsics and distortion, the marker layout on each body, and the nominal
installation pose of each body.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from markerbench.detector import Detections, Detector, validate_detections
from markerbench.workflows.tracking.pose import Pose, solve_pose


@dataclass
class Scene:
    """What is known of the set-up before the flight (no per-frame truth)."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    layout: dict[int, tuple[str, np.ndarray]]  # marker id -> (body, xyz in the body frame)
    nominal: dict[str, Pose]  # body -> camera-from-body installation pose

    def bodies(self) -> list[str]:
        return sorted({b for b, _ in self.layout.values()})

    def markers_of(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        ids = np.array(sorted(m for m, (b, _) in self.layout.items() if b == body), dtype=np.int64)
        return ids, np.array([self.layout[int(m)][1] for m in ids], dtype=np.float64).reshape(-1, 3)


@dataclass
class TrackerConfig:
    roi: bool = True
    roi_size: int = 64
    gate_px: float = 6.0
    acquire_gate_px: float = 25.0
    threshold: float = 0.5
    max_missed: int = 5
    rescan_every: int = 0
    divergence_px: float = 3.0
    min_matched_fraction: float = 0.5
    max_markers: int | None = None
    dedupe_px: float = 3.0
    margin_px: float = 2.0


@dataclass
class Track:
    track_id: int
    marker_id: int  # layout id, or -1 without a scene
    xy: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    last_frame: int = -1
    missed: int = 0
    hits: int = 0


@dataclass
class FrameOutput:
    """What the tracker reports for one frame (only markers observed in this frame)."""

    index: int
    track_ids: np.ndarray
    marker_ids: np.ndarray
    xy: np.ndarray
    score: np.ndarray
    scanned: bool
    poses: dict[str, Pose]
    n_predicted: int
    step_s: float
    detect_s: float


class Tracker:
    def __init__(self, detector: Detector, config: TrackerConfig | None = None, scene: Scene | None = None) -> None:
        self.det = detector
        self.cfg = config or TrackerConfig()
        self.scene = scene
        self.tracks: dict[int, Track] = {}
        self.poses: dict[str, Pose] = {}
        self.next_id = 0
        self.rescan = True
        self.frames = 0
        self.last_found = 0
        self.coded = False  # set once the detector returns ids (ArUco/ChArUco)

    # -- prediction -------------------------------------------------------------------
    def predictions(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(keys, xy) of where markers should be: layout ids with a scene, else track ids."""
        h, w = shape
        if self.scene is not None:
            keys, pts = [], []
            for body in self.scene.bodies():
                ids, xyz = self.scene.markers_of(body)
                pose = self.poses.get(body) or self.scene.nominal.get(body)
                if pose is None:
                    continue
                proj = pose.project(xyz, self.scene.camera_matrix, self.scene.dist_coeffs)
                for m, p in zip(ids, proj):
                    t = self.tracks.get(int(m))
                    if body not in self.poses and t is not None and t.last_frame == self.frames - 1:
                        p = t.xy + t.velocity  # no fresh pose for this body: constant velocity
                    keys.append(int(m))
                    pts.append(p)
            xy = np.array(pts, dtype=np.float64).reshape(-1, 2)
            keys_a = np.array(keys, dtype=np.int64)
        else:
            keys_a = np.array(list(self.tracks), dtype=np.int64)
            xy = np.array([t.xy + t.velocity for t in self.tracks.values()], dtype=np.float64).reshape(-1, 2)
        inside = ((xy[:, 0] >= -self.cfg.margin_px) & (xy[:, 0] <= w - 1 + self.cfg.margin_px)
                  & (xy[:, 1] >= -self.cfg.margin_px) & (xy[:, 1] <= h - 1 + self.cfg.margin_px))
        return keys_a[inside], xy[inside]

    # -- detection --------------------------------------------------------------------
    def _scan(self, frame: np.ndarray) -> Detections:
        return validate_detections(self.det.name, self.det.detect(frame))

    def _rois(self, frame: np.ndarray, centres: np.ndarray) -> Detections:
        """Detect in one square crop per centre (clamped inside the frame, so all crops
        share a size and go through detect_batch together); duplicates merged."""
        h, w = frame.shape[:2]
        s = int(min(self.cfg.roi_size, h, w))
        if len(centres) == 0 or s < 8:
            return Detections.empty()
        x0 = np.clip(np.rint(centres[:, 0] - s / 2).astype(int), 0, w - s)
        y0 = np.clip(np.rint(centres[:, 1] - s / 2).astype(int), 0, h - s)
        crops = np.stack([frame[y : y + s, x : x + s] for x, y in zip(x0, y0)])
        outs = self.det.detect_batch(crops)
        xy, sc = [], []
        for d, x, y in zip(outs, x0, y0):
            d = validate_detections(self.det.name, d)
            keep = d.score >= self.cfg.threshold  # before merging: clutter needs no dedupe
            if keep.any():
                xy.append(d.xy[keep] + [x, y])
                sc.append(d.score[keep])
        if not xy:
            return Detections.empty()
        return dedupe(Detections(np.concatenate(xy), np.concatenate(sc)), self.cfg.dedupe_px)

    # -- one frame --------------------------------------------------------------------
    def step(self, frame: np.ndarray) -> FrameOutput:
        t0 = time.perf_counter()
        cfg = self.cfg
        index = self.frames
        keys, pred = self.predictions(frame.shape[:2])
        scan = (not cfg.roi or self.rescan or self.coded or (cfg.rescan_every and index % cfg.rescan_every == 0)
                or (self.scene is None and not self.tracks))
        td = time.perf_counter()
        dets = self._scan(frame) if scan else self._rois(frame, pred)
        detect_s = time.perf_counter() - td
        keep = dets.score >= cfg.threshold
        if dets.ids is not None and self.scene is None:
            return self._coded_step(index, dets, keep, t0, detect_s)
        dxy, dsc = dets.xy[keep], dets.score[keep]
        if scan and cfg.max_markers and len(dsc) > cfg.max_markers:
            top = np.argsort(-dsc, kind="stable")[: cfg.max_markers]
            dxy, dsc = dxy[top], dsc[top]
        acquiring = self.scene is not None and not self.poses
        gate = cfg.acquire_gate_px if acquiring else cfg.gate_px
        pairs = associate(pred, dxy, gate)
        matched_keys, matched_det = [], []
        for pi, di in pairs:
            matched_keys.append(int(keys[pi]))
            matched_det.append(di)
        # Tracks of markers seen now; new tracks from unmatched detections (no scene, scans only).
        seen = set()
        for k, di in zip(matched_keys, matched_det):
            self._update(k, dxy[di], index)
            seen.add(k)
        if self.scene is None and scan:
            used = set(matched_det)
            for di in range(len(dxy)):
                if di not in used:
                    k = self.next_id
                    self.next_id += 1
                    self.tracks[k] = Track(k, -1, dxy[di].copy(), last_frame=-1)
                    self._update(k, dxy[di], index)
                    seen.add(k)
                    matched_keys.append(k)
                    matched_det.append(di)
        for k in list(self.tracks):
            if k not in seen:
                t = self.tracks[k]
                t.missed += 1
                if t.missed > cfg.max_missed:
                    del self.tracks[k]
        poses = self._poses(matched_keys, dxy[matched_det] if matched_det else np.zeros((0, 2)))
        expected = len(keys)
        found = len(matched_keys)
        diverged = any(p.reproj_rms_px > cfg.divergence_px for p in poses.values())
        # Lost: far fewer markers than last frame (markers hidden by the pylon are
        # predicted too, so the prediction count would make a poor yardstick).
        lost = self.last_found > 0 and found < cfg.min_matched_fraction * self.last_found
        self.rescan = bool(diverged or lost or found == 0)
        self.last_found = found
        self.frames += 1
        order = np.argsort(matched_keys, kind="stable") if matched_keys else np.zeros(0, dtype=int)
        mk = np.array(matched_keys, dtype=np.int64)[order] if matched_keys else np.zeros(0, dtype=np.int64)
        xy = dxy[np.array(matched_det, dtype=int)[order]] if matched_det else np.zeros((0, 2))
        sc = dsc[np.array(matched_det, dtype=int)[order]] if matched_det else np.zeros(0)
        marker_ids = mk if self.scene is not None else np.full(len(mk), -1, dtype=np.int64)
        return FrameOutput(index, mk, marker_ids, xy, sc, bool(scan), poses, int(expected),
                           time.perf_counter() - t0, detect_s)

    def _coded_step(self, index: int, dets: Detections, keep: np.ndarray, t0: float, detect_s: float) -> FrameOutput:
        """Coded markers (ArUco, ChArUco ids): the id is the association; a whole marker
        is needed to decode one, so these detectors always scan the full frame."""
        self.coded = True
        ids = dets.ids[keep]  # type: ignore[index]
        xy, sc = dets.xy[keep], dets.score[keep]
        first = {}
        for i in np.argsort(-sc, kind="stable"):  # one point per id: the best-scoring
            first.setdefault(int(ids[i]), int(i))
        order = np.array([first[k] for k in sorted(first)], dtype=int)
        for k in sorted(first):
            self._update(k, xy[first[k]], index)
        for k in list(self.tracks):
            if k not in first:
                self.tracks[k].missed += 1
                if self.tracks[k].missed > self.cfg.max_missed:
                    del self.tracks[k]
        self.frames += 1
        keys = np.array(sorted(first), dtype=np.int64)
        return FrameOutput(index, keys, keys.copy(), xy[order].reshape(-1, 2), sc[order], True, {}, len(keys),
                           time.perf_counter() - t0, detect_s)

    def _update(self, key: int, xy: np.ndarray, index: int) -> None:
        t = self.tracks.get(key)
        if t is None:
            t = self.tracks[key] = Track(key, key if self.scene is not None else -1, xy.copy())
        if t.last_frame == index - 1 and t.hits:
            t.velocity = xy - t.xy
        else:
            t.velocity = np.zeros(2)
        t.xy = np.array(xy, dtype=np.float64)
        t.last_frame = index
        t.missed = 0
        t.hits += 1

    def _poses(self, keys: list[int], xy: np.ndarray) -> dict[str, Pose]:
        if self.scene is None:
            return {}
        out: dict[str, Pose] = {}
        for body in self.scene.bodies():
            sel = [i for i, k in enumerate(keys) if self.scene.layout.get(k, ("", None))[0] == body]
            if len(sel) < 4:
                self.poses.pop(body, None)
                continue
            obj = np.array([self.scene.layout[keys[i]][1] for i in sel])
            guess = self.poses.get(body) or self.scene.nominal.get(body)
            pose = solve_pose(obj, xy[sel], self.scene.camera_matrix, self.scene.dist_coeffs, guess)
            if pose is None:
                self.poses.pop(body, None)
                continue
            self.poses[body] = pose
            out[body] = pose
        return out


def associate(pred: np.ndarray, det: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """Nearest-neighbour association: globally closest (prediction, detection) pairs first."""
    if len(pred) == 0 or len(det) == 0:
        return []
    d = np.hypot(pred[:, None, 0] - det[None, :, 0], pred[:, None, 1] - det[None, :, 1])
    cand = np.argwhere(d <= gate)
    order = np.argsort(d[cand[:, 0], cand[:, 1]], kind="stable")
    used_p, used_d, pairs = set(), set(), []
    for pi, di in cand[order]:
        if pi in used_p or di in used_d:
            continue
        used_p.add(int(pi))
        used_d.add(int(di))
        pairs.append((int(pi), int(di)))
    return pairs


def dedupe(dets: Detections, radius: float) -> Detections:
    """Drop detections within ``radius`` of a higher-scoring one (overlapping ROIs)."""
    n = len(dets)
    if n <= 1:
        return dets
    order = np.argsort(-dets.score, kind="stable")
    xy = dets.xy[order]
    near = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) <= radius
    gone = np.zeros(n, dtype=bool)
    kept = []
    for i in range(n):  # greedy in score order; each step is one vectorised row
        if not gone[i]:
            kept.append(i)
            gone |= near[i]
    idx = order[np.array(kept, dtype=int)]
    return Detections(dets.xy[idx], dets.score[idx])


def scene_from_dataset(dataset: Any, split: str) -> Scene | None:
    """A Scene from a dataset that publishes its set-up (``camera_matrix``, ``marker_layout``)."""
    if not (hasattr(dataset, "camera_matrix") and hasattr(dataset, "marker_layout")):
        return None
    layout_raw: Mapping[int, Mapping[str, Any]] = dataset.marker_layout()
    layout = {int(m): (str(v["body"]), np.asarray(v["xyz"], np.float64)) for m, v in layout_raw.items()}
    nominal: dict[str, Pose] = {}
    for body in sorted({b for b, _ in layout.values()}):
        # The installation pose, known before the flight: the dataset's nominal pose if it
        # publishes one, else its pose at frame 0 (the store is still attached then).
        if hasattr(dataset, "nominal_pose"):
            r, t = dataset.nominal_pose(body)
        else:
            r, t = dataset.body_pose(split, 0, body)
        nominal[body] = Pose(np.asarray(r, np.float64).reshape(3), np.asarray(t, np.float64).reshape(3))
    return Scene(np.asarray(dataset.camera_matrix, np.float64), np.asarray(dataset.dist_coeffs, np.float64),
                 layout, nominal)
