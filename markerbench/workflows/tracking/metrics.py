"""Tracking metrics against ground-truth tracks (CLEAR-MOT style) and pose error.

Per frame the tracker's reported points are matched to the true points within
``radius`` px, globally nearest pairs first (a tracker reports at most one point per
track, so no score order is needed).
- per-frame F1 (mean over frames with truth or output) and pooled precision/recall;
- ID switches: a true marker matched to a different track id than at its last match;
- fragmentation: a true marker's track interrupted (tracked, then missed while still
  visible, then tracked again) counts one fragment per interruption;
- MOTA = 1 - (FN + FP + IDSW) / (number of true points), over all frames;
- 2-D RMSE of matched points; pose error per body: translation (mm) and rotation (deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from markerbench.workflows.tracking.pose import rotation_error_deg, translation_error_mm
from markerbench.workflows.tracking.tracker import FrameOutput, associate


@dataclass
class TrackingScorer:
    radius: float = 4.0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    idsw: int = 0
    frag: int = 0
    n_true: int = 0
    frames: int = 0
    sq: float = 0.0
    f1s: list[float] = field(default_factory=list)
    last_track: dict[int, int] = field(default_factory=dict)  # true id -> track id at its last match
    state: dict[int, str] = field(default_factory=dict)  # true id -> "tracked" | "lost"
    pose_t_mm: dict[str, list[float]] = field(default_factory=dict)
    pose_r_deg: dict[str, list[float]] = field(default_factory=dict)
    pose_frames: dict[str, int] = field(default_factory=dict)
    errors: list[float] = field(default_factory=list)

    def update(self, out: FrameOutput, true_xy: np.ndarray, true_ids: np.ndarray | None,
               true_poses: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        self.frames += 1
        true_xy = np.asarray(true_xy, np.float64).reshape(-1, 2)
        ids = (np.asarray(true_ids, np.int64) if true_ids is not None
               else np.arange(len(true_xy), dtype=np.int64) - 10**9)  # no ids: IDSW not meaningful
        pairs = associate(true_xy, out.xy, self.radius)
        tp = len(pairs)
        fp = len(out.xy) - tp
        fn = len(true_xy) - tp
        self.tp, self.fp, self.fn, self.n_true = self.tp + tp, self.fp + fp, self.fn + fn, self.n_true + len(true_xy)
        if len(true_xy) or len(out.xy):
            self.f1s.append(2 * tp / (2 * tp + fp + fn))
        matched_true = set()
        for ti, oi in pairs:
            gid = int(ids[ti])
            matched_true.add(gid)
            d = out.xy[oi] - true_xy[ti]
            e2 = float(d @ d)
            self.sq += e2
            self.errors.append(math.sqrt(e2))
            track = int(out.track_ids[oi])
            if gid in self.last_track and self.last_track[gid] != track:
                self.idsw += 1
            self.last_track[gid] = track
            if self.state.get(gid) == "lost":
                self.frag += 1
            self.state[gid] = "tracked"
        for gid in ids:
            gid = int(gid)
            if gid not in matched_true and self.state.get(gid) == "tracked":
                self.state[gid] = "lost"
        for body, (rvec, tvec) in (true_poses or {}).items():
            self.pose_frames[body] = self.pose_frames.get(body, 0) + 1
            est = out.poses.get(body)
            if est is None:
                continue
            self.pose_t_mm.setdefault(body, []).append(translation_error_mm(est.tvec, tvec))
            self.pose_r_deg.setdefault(body, []).append(rotation_error_deg(est.rvec, rvec))

    def result(self) -> dict[str, Any]:
        p = self.tp / (self.tp + self.fp) if self.tp + self.fp else None
        r = self.tp / self.n_true if self.n_true else None
        out: dict[str, Any] = {
            "frames": self.frames, "n_true": self.n_true, "tp": self.tp, "fp": self.fp, "fn": self.fn,
            "precision": p, "recall": r,
            "f1_per_frame_mean": float(np.mean(self.f1s)) if self.f1s else None,
            "id_switches": self.idsw, "fragmentations": self.frag,
            "mota": 1.0 - (self.fn + self.fp + self.idsw) / self.n_true if self.n_true else None,
            "rmse_px": math.sqrt(self.sq / self.tp) if self.tp else None,
            "median_err_px": float(np.median(self.errors)) if self.errors else None,
        }
        for body, n in self.pose_frames.items():
            t, rot = self.pose_t_mm.get(body, []), self.pose_r_deg.get(body, [])
            out[f"pose_{body}_frames_solved"] = len(t)
            out[f"pose_{body}_frames"] = n
            out[f"pose_{body}_t_mm_median"] = float(np.median(t)) if t else None
            out[f"pose_{body}_t_mm_rms"] = float(np.sqrt(np.mean(np.square(t)))) if t else None
            out[f"pose_{body}_r_deg_median"] = float(np.median(rot)) if rot else None
            out[f"pose_{body}_r_deg_rms"] = float(np.sqrt(np.mean(np.square(rot)))) if rot else None
        return out
