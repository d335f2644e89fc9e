"""Tracking metrics against ground-truth tracks (CLEAR-MOT and identity measures) and pose error.

Per frame the tracker's reported points are matched to the true points within
``radius`` px the CLEAR-MOT way (Bernardin & Stiefelhagen 2008), as py-motmetrics does,
so the figures compare with published ones:

1. a true marker keeps the track it was last matched to (in any earlier frame) when that
   track reports a point within ``radius`` in this frame;
2. the remaining true points and reported points are paired by a minimum-cost assignment
   (Hungarian): as many pairs within ``radius`` as possible, then the least total distance;
   a pair whose true marker was last matched to another track is an ID switch.

From these matches:

- per-frame F1 (mean over frames with truth or output) and pooled precision/recall;
- ID switches (above) and fragmentations: a true marker's track interrupted (matched,
  then missed while still visible, then matched again) counts one per interruption;
- MOTA = 1 - (FN + FP + IDSW) / (number of true points), over all frames;
- MOTP = the mean Euclidean distance (px) of matched pairs (lower is better; py-motmetrics'
  ``motp`` with Euclidean distances); the 2-D RMSE and median error of the same pairs;
- IDF1 = 2 IDTP / (true points + reported points) (Ristani et al. 2016), IDTP from the
  one-to-one assignment of true markers to tracks that maximises the number of frames in
  which a marker and its track lie within ``radius`` of each other (independent of the
  per-frame matching); IDP = IDTP / reported points, IDR = IDTP / true points;
- pose error per body: translation (mm) and rotation (deg).

Without true marker ids (a dataset that gives none) identities cannot be scored: each true
point is its own marker, and ID switches, fragmentations, MOTA, IDF1, IDP and IDR are None.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from markerbench.workflows.tracking.pose import rotation_error_deg, translation_error_mm
from markerbench.workflows.tracking.tracker import FrameOutput


def _hungarian(cost: np.ndarray) -> list[tuple[int, int]]:
    """Minimum-cost assignment of every row of a finite (n, m) cost matrix, n <= m (rows, cols).

    The shortest-augmenting-path Hungarian algorithm with potentials, O(n^2 m), vectorised
    over the columns (the core depends on no optimisation library).
    """
    n, m = cost.shape
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, dtype=np.int64)  # p[j]: 1-based row assigned to column j (0: none); column 0 is a sentinel
    way = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            free = ~used[1:]
            cur = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            masked = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(masked)) + 1
            delta = masked[j1 - 1]
            cols = np.nonzero(used)[0]
            u[p[cols]] += delta
            v[cols] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:  # augment along the alternating path
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    return [(int(p[j]) - 1, j - 1) for j in range(1, m + 1) if p[j]]


def min_cost_assignment(cost: np.ndarray) -> list[tuple[int, int]]:
    """(row, col) pairs of a minimum-cost assignment; NaN or inf entries cannot be paired.

    As py-motmetrics: the most pairs possible, then the least total cost among them.
    Independent groups of rows and columns (connected through finite entries) are solved
    apart; in a tracked frame almost every group is a single true point and its track.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.size == 0:
        return []
    ok = np.isfinite(cost)
    n, m = cost.shape
    # Connected components of the bipartite graph of finite entries (rows 0..n-1, columns n..n+m-1).
    parent = list(range(n + m))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for r, c in np.argwhere(ok):
        ra, rb = find(int(r)), find(n + int(c))
        if ra != rb:
            parent[ra] = rb
    groups: dict[int, tuple[list[int], list[int]]] = {}
    for r in np.nonzero(ok.any(axis=1))[0]:
        groups.setdefault(find(int(r)), ([], []))[0].append(int(r))
    for c in np.nonzero(ok.any(axis=0))[0]:
        groups[find(n + int(c))][1].append(int(c))
    pairs: list[tuple[int, int]] = []
    for rows, cols in groups.values():
        sub = cost[np.ix_(rows, cols)]
        if len(rows) == 1 or len(cols) == 1:  # one pair at most: the cheapest
            k = int(np.nanargmin(np.where(np.isfinite(sub), sub, np.nan)))
            r, c = divmod(k, len(cols))
            pairs.append((rows[r], cols[c]))
            continue
        valid = np.isfinite(sub)
        # A forbidden pair costs more than any set of allowed ones could save, so the
        # assignment first maximises the number of allowed pairs (py-motmetrics' rule).
        big = 2 * min(sub.shape) * (np.abs(sub[valid]).max() + 1) + 1
        full = np.where(valid, sub, big)
        flip = full.shape[0] > full.shape[1]
        found = _hungarian(full.T if flip else full)
        for a, b in found:
            r, c = (b, a) if flip else (a, b)
            if valid[r, c]:
                pairs.append((rows[r], cols[c]))
    return sorted(pairs)


@dataclass
class TrackingScorer:
    """Accumulates the tracking metrics frame by frame (:meth:`update`), then :meth:`result`."""

    radius: float = 4.0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    idsw: int = 0
    frag: int = 0
    n_true: int = 0
    n_out: int = 0
    frames: int = 0
    sq: float = 0.0
    identities: bool = True  # False once a frame came without true ids
    f1s: list[float] = field(default_factory=list)
    last_track: dict[int, int] = field(default_factory=dict)  # true id -> track id at its last match
    state: dict[int, str] = field(default_factory=dict)  # true id -> "tracked" | "lost"
    together: Counter = field(default_factory=Counter)  # (true id, track id) -> frames within radius
    pose_t_mm: dict[str, list[float]] = field(default_factory=dict)
    pose_r_deg: dict[str, list[float]] = field(default_factory=dict)
    pose_frames: dict[str, int] = field(default_factory=dict)
    errors: list[float] = field(default_factory=list)
    _anonymous: Any = field(default_factory=lambda: itertools.count(-1, -1), repr=False)

    def match(self, true_xy: np.ndarray, ids: np.ndarray, out_xy: np.ndarray,
              tracks: np.ndarray) -> tuple[list[tuple[int, int]], int]:
        """This frame's CLEAR-MOT matches as (true index, output index) pairs, and the ID switches."""
        d = np.hypot(true_xy[:, None, 0] - out_xy[None, :, 0], true_xy[:, None, 1] - out_xy[None, :, 1])
        d = np.where(d <= self.radius, d, np.nan)
        pairs: list[tuple[int, int]] = []
        used_t = np.zeros(len(true_xy), dtype=bool)
        used_o = np.zeros(len(out_xy), dtype=bool)
        if d.size:
            for ti, gid in enumerate(ids):  # 1. continuity: the track it had, if still within radius
                prev = self.last_track.get(int(gid))
                if prev is None:
                    continue
                js = np.nonzero(~used_o & (tracks == prev))[0]
                if js.size and np.isfinite(d[ti, js[0]]):
                    used_t[ti] = used_o[js[0]] = True
                    pairs.append((ti, int(js[0])))
        rest_t, rest_o = np.nonzero(~used_t)[0], np.nonzero(~used_o)[0]
        switches = 0
        for a, b in min_cost_assignment(d[np.ix_(rest_t, rest_o)]):  # 2. the rest, minimum cost
            ti, oi = int(rest_t[a]), int(rest_o[b])
            prev = self.last_track.get(int(ids[ti]))
            switches += prev is not None and prev != int(tracks[oi])
            pairs.append((ti, oi))
        for ti, oi in np.argwhere(np.isfinite(d)):  # every pair within radius counts for IDF1
            self.together[(int(ids[ti]), int(tracks[oi]))] += 1
        return pairs, switches

    def update(self, out: FrameOutput, true_xy: np.ndarray, true_ids: np.ndarray | None,
               true_poses: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        """Score one frame: the tracker's output against the true points (and poses, where known)."""
        self.frames += 1
        true_xy = np.asarray(true_xy, np.float64).reshape(-1, 2)
        out_xy = np.asarray(out.xy, np.float64).reshape(-1, 2)
        tracks = np.asarray(out.track_ids, np.int64).reshape(-1)
        if true_ids is None:
            # No ids: each true point is a marker of its own, so nothing carries over between frames.
            self.identities = False
            ids = np.array([next(self._anonymous) for _ in range(len(true_xy))], dtype=np.int64)
        else:
            ids = np.asarray(true_ids, np.int64).reshape(-1)
        pairs, switches = self.match(true_xy, ids, out_xy, tracks)
        tp = len(pairs)
        fp = len(out_xy) - tp
        fn = len(true_xy) - tp
        self.tp, self.fp, self.fn = self.tp + tp, self.fp + fp, self.fn + fn
        self.n_true, self.n_out, self.idsw = self.n_true + len(true_xy), self.n_out + len(out_xy), self.idsw + switches
        if len(true_xy) or len(out_xy):
            self.f1s.append(2 * tp / (2 * tp + fp + fn))
        matched_true = set()
        for ti, oi in pairs:
            gid = int(ids[ti])
            matched_true.add(gid)
            e = float(np.hypot(*(out_xy[oi] - true_xy[ti])))
            self.sq += e * e
            self.errors.append(e)
            self.last_track[gid] = int(tracks[oi])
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

    def idtp(self) -> int:
        """Frames of true markers covered by their own track under the best one-to-one marker-track assignment."""
        if not self.together:
            return 0
        gids = sorted({g for g, _ in self.together})
        tids = sorted({t for _, t in self.together})
        gi = {g: i for i, g in enumerate(gids)}
        tj = {t: j for j, t in enumerate(tids)}
        weight = np.zeros((len(gids), len(tids)))
        for (g, t), k in self.together.items():
            weight[gi[g], tj[t]] = k
        return int(sum(weight[i, j] for i, j in min_cost_assignment(-weight)))

    def result(self) -> dict[str, Any]:
        """Every metric as a flat dict (None where undefined)."""
        p = self.tp / (self.tp + self.fp) if self.tp + self.fp else None
        r = self.tp / self.n_true if self.n_true else None
        ident = self.identities
        idtp = self.idtp() if ident else None
        out: dict[str, Any] = {
            "frames": self.frames, "n_true": self.n_true, "n_reported": self.n_out,
            "tp": self.tp, "fp": self.fp, "fn": self.fn,
            "precision": p, "recall": r,
            "f1_per_frame_mean": float(np.mean(self.f1s)) if self.f1s else None,
            "true_ids": ident,
            "id_switches": self.idsw if ident else None, "fragmentations": self.frag if ident else None,
            "mota": 1.0 - (self.fn + self.fp + self.idsw) / self.n_true if self.n_true and ident else None,
            "motp_px": float(np.mean(self.errors)) if self.errors else None,
            "idf1": 2 * idtp / (self.n_true + self.n_out) if idtp is not None and self.n_true + self.n_out else None,
            "idp": idtp / self.n_out if idtp is not None and self.n_out else None,
            "idr": idtp / self.n_true if idtp is not None and self.n_true else None,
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
