"""Patch-mode scoring: matching, the tuned decision threshold, and streaming metrics.

Definitions (DESIGN.md "Metrics"): a prediction matches the true centre when within
``radius`` px (default 4, the paper's limit). At threshold t a sample is called
positive when its top candidate scores >= t. A positive called positive but farther
than ``radius`` counts as a false positive AND a miss; accuracy counts it wrong.
``rmse_px`` is the Euclidean RMSE over true positives, ``rmse_axis_px`` the per-axis
one of the paper's Table I (= rmse_px / sqrt(2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from markerbench.scoring.table import compute_all

DEFAULT_RADIUS_PX = 4.0
# Error quantiles come from a histogram, so memory stays flat however many samples:
# bins of 1e-4 px make median and p95 exact to 1e-4 px.
HIST_BIN_PX = 1e-4
KEEP_MAX = 20_000
FIXED_SCALE = float(2**32)  # true-positive errors kept for plots (evenly thinned beyond that)


@dataclass
class PatchPredictions:
    """Top candidate per sample beside its ground truth, for one chunk or a whole split."""

    has_gt: np.ndarray  # (N,) bool
    gt_xy: np.ndarray  # (N, 2), NaN for negatives
    has_pred: np.ndarray  # (N,) bool
    pred_xy: np.ndarray  # (N, 2), NaN where no candidate
    score: np.ndarray  # (N,), -inf where no candidate

    def errors(self) -> np.ndarray:
        """Euclidean error per sample; inf where there is no truth or no candidate."""
        err = np.hypot(*(self.pred_xy - self.gt_xy).T)
        return np.where(self.has_gt & self.has_pred, err, np.inf)

    def hits(self, radius: float) -> np.ndarray:
        return self.errors() <= radius


def choose_threshold(pred: PatchPredictions, radius: float = DEFAULT_RADIUS_PX) -> tuple[float, float]:
    """The threshold maximising F1 on these predictions, and that F1.

    Candidates are the distinct scores; the threshold returned sits halfway between the
    best candidate and the next lower score, so it does not sit on a tune sample. With
    no candidate at all it is +inf (nothing is ever called positive).
    """
    return best_f1_threshold(pred.score[pred.has_pred], pred.hits(radius)[pred.has_pred], int(pred.has_gt.sum()))


def best_f1_threshold(score: np.ndarray, hit: np.ndarray, n_pos: int) -> tuple[float, float]:
    """The F1-maximising threshold over candidates (``score``, ``hit``) with ``n_pos`` truths.

    Shared by patch mode (one top candidate per sample) and frame mode (every detection).
    """
    s, h = np.asarray(score, dtype=np.float64), np.asarray(hit, dtype=bool)
    if s.size == 0:
        return math.inf, 0.0
    order = np.argsort(-s, kind="stable")
    s, h = s[order], h[order]
    tp = np.cumsum(h)
    fp = np.cumsum(~h)
    last_of_tie = np.r_[s[1:] != s[:-1], True]  # a threshold admits every tied score
    tp, fp, cand = tp[last_of_tie], fp[last_of_tie], s[last_of_tie]
    denom = tp + fp + n_pos
    f1 = np.where(denom > 0, 2 * tp / np.maximum(denom, 1), 0.0)
    k = int(np.argmax(f1))
    if f1[k] <= 0:
        return math.inf, 0.0
    threshold = float(cand[k]) if k + 1 == cand.size else float((cand[k] + cand[k + 1]) / 2)
    return threshold, float(f1[k])


@dataclass
class PatchScorer:
    """Accumulates patch-mode metrics chunk by chunk at a fixed threshold (a ``table.Tally``)."""

    mode: ClassVar[str] = "patch"

    threshold: float
    radius: float = DEFAULT_RADIUS_PX
    n: int = 0
    n_pos: int = 0
    tp: int = 0
    fp: int = 0
    tn: int = 0
    sum_sq: float = 0.0
    # Signed errors summed in fixed point (2^-32 px), so the sums do not depend on chunking.
    _dx_fixed: int = 0
    _dy_fixed: int = 0
    hist: np.ndarray = field(default=None)  # type: ignore[assignment]
    kept: list[np.ndarray] = field(default_factory=list)
    _seen_tp: int = 0
    _stride: int = 1

    def __post_init__(self) -> None:
        self.hist = np.zeros(int(math.ceil(self.radius / HIST_BIN_PX)) + 1, dtype=np.int64)

    def update(self, pred: PatchPredictions) -> None:
        called = pred.has_pred & (pred.score >= self.threshold)
        hit = pred.hits(self.radius) & called
        self.n += len(called)
        self.n_pos += int(pred.has_gt.sum())
        self.tp += int(hit.sum())
        self.fp += int((called & ~hit).sum())
        self.tn += int((~pred.has_gt & ~called).sum())
        d = (pred.pred_xy - pred.gt_xy)[hit]
        e2 = (d * d).sum(axis=1)
        self.sum_sq += float(e2.sum())
        fixed = np.rint(d * FIXED_SCALE).astype(np.int64)
        self._dx_fixed += int(fixed[:, 0].sum())
        self._dy_fixed += int(fixed[:, 1].sum())
        err = np.sqrt(e2)
        np.add.at(self.hist, np.minimum((err / HIST_BIN_PX).astype(np.int64), self.hist.size - 1), 1)
        self._thin(err)

    def _thin(self, err: np.ndarray) -> None:
        # Keep every stride-th true-positive error; when too many are kept, halve them and
        # double the stride. Deterministic, bounded (< 2 * KEEP_MAX) and spread evenly.
        idx = self._seen_tp + np.arange(err.size)
        self._seen_tp += err.size
        self.kept.append(err[idx % self._stride == 0])
        if sum(k.size for k in self.kept) > 2 * KEEP_MAX:
            pool = np.concatenate(self.kept)
            self.kept = [pool[::2]]
            self._stride *= 2

    def quantile(self, q: float) -> float | None:
        if self.tp == 0:
            return None
        cdf = np.cumsum(self.hist)
        k = int(np.searchsorted(cdf, q * self.tp, side="left"))
        return (k + 0.5) * HIST_BIN_PX

    def errors_sample(self) -> np.ndarray:
        return np.concatenate(self.kept) if self.kept else np.zeros(0)

    def worst_sum_sq(self, share: float) -> float | None:
        """dx^2 + dy^2 summed over the worst ``share`` of true positives, from the histogram's upper tail.

        Each error counts as its bin's centre: the tail holds the largest errors, where a
        1e-4 px bin is a small relative error. The boundary bin counts with the fraction needed.
        """
        if self.tp == 0:
            return None
        want = share * self.tp
        nz = np.flatnonzero(self.hist)[::-1]  # occupied bins, largest error first
        counts = self.hist[nz].astype(np.float64)
        before = np.cumsum(counts) - counts  # matches in the bins above each one
        take = np.clip(want - before, 0.0, counts)
        centre = (nz + 0.5) * HIST_BIN_PX
        return float(np.sum(take * centre * centre))

    @property
    def sum_dx(self) -> float:
        return self._dx_fixed / FIXED_SCALE

    @property
    def sum_dy(self) -> float:
        return self._dy_fixed / FIXED_SCALE

    def matched_within(self, t: np.ndarray) -> np.ndarray:
        """True positives with error <= t, from the 1e-4 px histogram (exact to one bin)."""
        cdf = np.cumsum(self.hist)
        k = np.clip(np.floor(np.asarray(t) / HIST_BIN_PX).astype(np.int64), 0, self.hist.size - 1)
        return cdf[k]

    def result(self) -> dict[str, float | int | None]:
        """Every patch metric of the metric table (scoring/table.py)."""
        return compute_all(self)
