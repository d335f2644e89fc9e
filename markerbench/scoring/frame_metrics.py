"""Frame-mode scoring: greedy matching, the tuned threshold, average precision, PR curves.

Definitions (DESIGN.md "Metrics"): in a frame, detections are taken in descending score
order and each is matched to the nearest still-unmatched true point within ``radius``
px (default 4). Where both the ground truth and the detector carry ids, a detection may
only match a true point with the same id (ArUco corners, ChArUco corners). Because the
matching is greedy in score order, the matches of the detections scoring >= t are the
same whatever lower-scored detections exist, so one matching per frame serves every
threshold: TP(t) = matched detections scoring >= t, FP(t) = the other detections
scoring >= t, FN(t) = true points - TP(t).

Average precision is the area under the precision envelope (all-point interpolation,
as PASCAL VOC 2010+ and COCO's per-category AP at one radius), over the test split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from markerbench.scoring.metrics import DEFAULT_RADIUS_PX, KEEP_MAX, best_f1_threshold
from markerbench.scoring.table import compute_all

#: PR curves kept in results.json are resampled to this many recall levels.
PR_POINTS = 101


@dataclass
class FrameMatches:
    """Every detection of some frames, matched once: score, hit, error; and the truth count."""

    score: np.ndarray  # (K,) float64
    hit: np.ndarray  # (K,) bool: matched a true point
    dxy: np.ndarray  # (K, 2) prediction - truth for hits, NaN otherwise
    n_true: int  # true points in these frames
    n_frames: int

    @classmethod
    def empty(cls) -> "FrameMatches":
        return cls(np.zeros(0), np.zeros(0, dtype=bool), np.zeros((0, 2)), 0, 0)

    @classmethod
    def concat(cls, parts: list["FrameMatches"]) -> "FrameMatches":
        if not parts:
            return cls.empty()
        return cls(np.concatenate([p.score for p in parts]), np.concatenate([p.hit for p in parts]),
                   np.concatenate([p.dxy for p in parts]), sum(p.n_true for p in parts),
                   sum(p.n_frames for p in parts))


def match_frame(pred_xy: np.ndarray, score: np.ndarray, pred_ids: np.ndarray | None, true_xy: np.ndarray,
                true_ids: np.ndarray | None, radius: float = DEFAULT_RADIUS_PX) -> FrameMatches:
    """Greedy matching of one frame's detections to its true points (see module doc)."""
    pred_xy = np.asarray(pred_xy, dtype=np.float64).reshape(-1, 2)
    true_xy = np.asarray(true_xy, dtype=np.float64).reshape(-1, 2)
    k, m = len(pred_xy), len(true_xy)
    hit = np.zeros(k, dtype=bool)
    dxy = np.full((k, 2), np.nan)
    if k and m:
        order = np.argsort(-np.asarray(score), kind="stable")
        d = pred_xy[:, None, :] - true_xy[None, :, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        dist[dist > radius] = np.inf
        if pred_ids is not None and true_ids is not None:
            dist[np.asarray(pred_ids)[:, None] != np.asarray(true_ids)[None, :]] = np.inf
        taken = np.zeros(m, dtype=bool)
        for i in order:
            row = np.where(taken, np.inf, dist[i])
            j = int(np.argmin(row))
            if math.isfinite(row[j]):
                taken[j] = True
                hit[i] = True
                dxy[i] = d[i, j]
    return FrameMatches(np.asarray(score, dtype=np.float64).reshape(-1), hit, dxy, m, 1)


def choose_frame_threshold(matches: FrameMatches) -> tuple[float, float]:
    """The threshold maximising F1 over these frames' detections, and that F1."""
    return best_f1_threshold(matches.score, matches.hit, matches.n_true)


def pr_curve(matches: FrameMatches) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(recall, precision, threshold) at every distinct score, highest score first."""
    if matches.score.size == 0 or matches.n_true == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    order = np.argsort(-matches.score, kind="stable")
    s, h = matches.score[order], matches.hit[order]
    tp, fp = np.cumsum(h), np.cumsum(~h)
    last_of_tie = np.r_[s[1:] != s[:-1], True]
    tp, fp, s = tp[last_of_tie], fp[last_of_tie], s[last_of_tie]
    return tp / matches.n_true, tp / (tp + fp), s


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float | None:
    """Area under the precision envelope (all-point interpolation); None without truth."""
    if recall.size == 0:
        return 0.0
    r = np.r_[0.0, recall]
    p = np.r_[precision[0], precision]
    envelope = np.maximum.accumulate(p[::-1])[::-1]
    return float(np.sum((r[1:] - r[:-1]) * envelope[1:]))


def resample_pr(recall: np.ndarray, precision: np.ndarray, points: int = PR_POINTS) -> dict[str, list[float]]:
    """The precision envelope at ``points`` recall levels (what results.json keeps for plots)."""
    levels = np.linspace(0.0, 1.0, points)
    if recall.size == 0:
        return {"recall": levels.round(4).tolist(), "precision": [0.0] * points}
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, levels, side="left")
    prec = np.where(idx < recall.size, envelope[np.minimum(idx, recall.size - 1)], 0.0)
    keep = levels <= recall.max() + 1e-12
    return {"recall": levels[keep].round(4).tolist(), "precision": prec[keep].round(5).tolist()}


@dataclass
class FrameScorer:
    """Accumulates frame-mode metrics chunk by chunk at a fixed threshold, plus the PR data."""

    threshold: float
    radius: float = DEFAULT_RADIUS_PX
    parts: list[FrameMatches] = field(default_factory=list)

    def update(self, matches: FrameMatches) -> None:
        self.parts.append(matches)

    def matches(self) -> FrameMatches:
        if len(self.parts) > 1:
            self.parts = [FrameMatches.concat(self.parts)]
        return self.parts[0] if self.parts else FrameMatches.empty()

    def errors_sample(self) -> np.ndarray:
        m = self.matches()
        called = m.hit & (m.score >= self.threshold)
        err = np.hypot(*m.dxy[called].T) if called.any() else np.zeros(0)
        stride = max(1, int(math.ceil(err.size / KEEP_MAX)))
        return err[::stride]

    def result(self) -> dict[str, object]:
        """Every frame metric of the metric table (scoring/table.py), plus AP and the PR curve."""
        m = self.matches()
        called = m.score >= self.threshold
        recall, precision, _ = pr_curve(m)
        out: dict[str, object] = compute_all(_FrameTally(m, m.hit & called, int((~m.hit & called).sum())))
        out.update({
            "ap": average_precision(recall, precision) if m.n_true else None,
            "n_detections": int(m.score.size),
            "pr_curve": resample_pr(recall, precision),
        })
        return out


class _FrameTally:
    """A frame split's matches at a threshold, as the metric table's ``Tally``."""

    mode = "frame"

    def __init__(self, m: FrameMatches, tp_mask: np.ndarray, fp: int) -> None:
        d = m.dxy[tp_mask]
        self.n, self.n_pos = m.n_frames, m.n_true
        self.tp = int(tp_mask.sum())
        self.fp = fp
        self.tn = None
        e2 = (d ** 2).sum(axis=1)
        self.sum_sq = float(e2.sum())
        self.sum_dx, self.sum_dy = (float(d[:, 0].sum()), float(d[:, 1].sum())) if len(d) else (0.0, 0.0)
        self._e2 = np.sort(e2)
        self._err = np.sqrt(self._e2)

    def quantile(self, q: float) -> float | None:
        return float(np.quantile(self._err, q)) if self.tp else None  # exact: frame errors are few

    def matched_within(self, t: np.ndarray) -> np.ndarray:
        return np.searchsorted(self._err, np.asarray(t), side="right")

    def worst_sum_sq(self, share: float) -> float | None:
        """Exact: the largest ``floor(share * tp)`` squared errors, plus the next one by its fraction."""
        if not self.tp:
            return None
        want = share * self.tp
        whole = min(math.floor(want), self.tp)
        worst = self._e2[::-1]
        total = float(worst[:whole].sum())
        if whole < self.tp:
            total += (want - whole) * float(worst[whole])
        return total
