"""Scoring a patch row: the threshold from the tune split, the metrics on the test split.

The one place where "choose the threshold on tune, apply it unchanged on test" and the
position-only exception live; ``run``, ``report`` (rescoring a cache), ``tune`` and
``sweep`` all score through :func:`score_patch`, and frame runs (``run`` and ``report``)
through :func:`score_frames`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from markerbench.scoring.frame_metrics import FrameMatches, FrameScorer, choose_frame_threshold, match_frame
from markerbench.scoring.metrics import PatchPredictions, PatchScorer, choose_threshold

#: Metrics that a position-only row (constant score, positives only) does not have.
DECISION_METRICS = ("precision", "f1", "accuracy")


@dataclass
class PatchScore:
    """A scored patch row: its threshold (None = every candidate is called), metrics and error sample."""

    threshold: float | None
    tune_f1: float | None
    metrics: dict[str, Any]
    scorer: PatchScorer

    def errors_sample(self) -> np.ndarray:
        return self.scorer.errors_sample()

    def row_fields(self) -> dict[str, Any]:
        """What a results row gets: the metrics and the threshold (and the tune F1 if chosen)."""
        out = dict(self.metrics)
        out["threshold"] = self.threshold
        if self.tune_f1 is not None:
            out["tune_f1"] = self.tune_f1
        return out


def positives_only(pred: PatchPredictions) -> PatchPredictions:
    """The positive samples of ``pred`` (what a position-only row is scored on)."""
    keep = pred.has_gt
    return PatchPredictions(pred.has_gt[keep], pred.gt_xy[keep], pred.has_pred[keep], pred.pred_xy[keep],
                            pred.score[keep])


def concat(preds: list[PatchPredictions]) -> PatchPredictions:
    """One PatchPredictions of several chunks, in order."""
    return PatchPredictions(*(np.concatenate([getattr(p, f) for p in preds])
                              for f in ("has_gt", "gt_xy", "has_pred", "pred_xy", "score")))


def score_patch(tune: Iterable[PatchPredictions] | None, test: Iterable[PatchPredictions], radius: float,
                position_only: bool = False) -> PatchScore:
    """Threshold maximising F1 on ``tune``, metrics at it on ``test`` (both streams of chunks).

    Position-only rows (``position_only``: the score says nothing) have no decision to tune:
    every candidate is called, only positives are scored and the decision metrics are None;
    ``tune`` is not read and may be None.
    """
    if position_only:
        threshold, tune_f1 = -math.inf, None
    else:
        if tune is None:
            raise ValueError("a row with a score needs its tune predictions to choose the threshold")
        threshold, tune_f1 = choose_threshold(concat(list(tune)), radius)
    scorer = PatchScorer(threshold, radius)
    for pred in test:
        scorer.update(positives_only(pred) if position_only else pred)
    metrics = scorer.result()
    if position_only:
        for k in DECISION_METRICS:
            metrics[k] = None
    return PatchScore(threshold if math.isfinite(threshold) else None, tune_f1, metrics, scorer)


@dataclass
class FrameScore:
    """A scored frame row: threshold, tune F1, metrics (AP and PR curve included) and the scorer."""

    threshold: float | None
    tune_f1: float | None
    metrics: dict[str, Any]
    scorer: FrameScorer
    matched_by_id: bool
    tune_frames: int

    def errors_sample(self) -> np.ndarray:
        return self.scorer.errors_sample()

    def row_fields(self) -> dict[str, Any]:
        out = dict(self.metrics)
        out.update(threshold=self.threshold, tune_f1=self.tune_f1, matched_by_id=self.matched_by_id,
                   tune_frames=self.tune_frames)
        return out


def match_frames(frames: Iterable[Any], radius: float) -> tuple[FrameMatches, bool]:
    """Match each cached frame (``predictions.FrameRecord``) once; also whether any matched by id."""
    parts, by_id = [], False
    for f in frames:
        by_id |= f.pred_ids is not None and f.true_ids is not None
        parts.append(match_frame(f.pred_xy, f.score, f.pred_ids, f.true_xy, f.true_ids, radius))
    return FrameMatches.concat(parts), by_id


def score_frames(tune: Iterable[Any], test: Iterable[Any], radius: float) -> FrameScore:
    """Threshold maximising F1 over every tune detection, metrics at it on the test frames."""
    tune_m, _ = match_frames(tune, radius)
    threshold, tune_f1 = choose_frame_threshold(tune_m)
    test_m, by_id = match_frames(test, radius)
    scorer = FrameScorer(threshold, radius)
    scorer.update(test_m)
    return FrameScore(threshold if math.isfinite(threshold) else None, tune_f1, scorer.result(), scorer, by_id,
                      tune_m.n_frames)
