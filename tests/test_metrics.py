"""Patch-mode metric definitions (DESIGN.md "Metrics") on hand-made predictions."""

import math

import numpy as np
import pytest

from markerbench.scoring.metrics import HIST_BIN_PX, PatchPredictions, PatchScorer, choose_threshold


def preds(rows):
    """rows: (gt or None, pred or None, score)."""
    has_gt = np.array([g is not None for g, _, _ in rows])
    gt = np.array([g if g is not None else (np.nan, np.nan) for g, _, _ in rows], dtype=float)
    has_pred = np.array([p is not None for _, p, _ in rows])
    xy = np.array([p if p is not None else (np.nan, np.nan) for _, p, _ in rows], dtype=float)
    score = np.array([s if p is not None else -np.inf for _, p, s in rows], dtype=float)
    return PatchPredictions(has_gt, gt, has_pred, xy, score)


def test_counts_and_rmse_definitions():
    p = preds([
        ((10, 10), (10.3, 10.4), 0.9),   # TP, error 0.5
        ((10, 10), (10, 10), 0.8),       # TP, error 0
        ((10, 10), (16, 10), 0.95),      # called positive but 6 px away: FP and a miss
        ((10, 10), None, 0.0),           # no candidate: FN
        (None, (5, 5), 0.7),             # negative called positive: FP
        (None, (5, 5), 0.1),             # negative below threshold: TN
        (None, None, 0.0),               # negative, nothing: TN
    ])
    s = PatchScorer(threshold=0.5, radius=4.0)
    s.update(p)
    r = s.result()
    assert (r["n_tp"], r["n_fp"], r["n_fn"], r["n_tn"]) == (2, 2, 2, 2)
    assert r["precision"] == pytest.approx(0.5)
    assert r["recall"] == pytest.approx(0.5)
    assert r["f1"] == pytest.approx(0.5)
    assert r["accuracy"] == pytest.approx(4 / 7)
    assert r["rmse_px"] == pytest.approx(math.sqrt((0.25 + 0) / 2))
    assert r["rmse_axis_px"] == pytest.approx(r["rmse_px"] / math.sqrt(2))
    assert r["n_samples"] == 7 and r["n_positive"] == 4


def test_streaming_equals_one_pass_and_quantiles_are_exact_to_a_bin():
    rng = np.random.default_rng(0)
    n = 5000
    gt = rng.uniform(4, 20, (n, 2))
    err = rng.normal(0, 0.3, (n, 2))
    p = PatchPredictions(np.ones(n, bool), gt, np.ones(n, bool), gt + err, rng.random(n))
    whole = PatchScorer(0.2)
    whole.update(p)
    parts = PatchScorer(0.2)
    for idx in np.array_split(np.arange(n), 7):
        parts.update(PatchPredictions(p.has_gt[idx], p.gt_xy[idx], p.has_pred[idx], p.pred_xy[idx], p.score[idx]))
    assert whole.result() == parts.result()
    called = p.score >= 0.2
    e = np.hypot(*err.T)[called & (np.hypot(*err.T) <= 4)]
    assert parts.result()["median_err_px"] == pytest.approx(np.median(e), abs=HIST_BIN_PX)
    assert parts.result()["p95_err_px"] == pytest.approx(np.quantile(e, 0.95), abs=2 * HIST_BIN_PX)
    assert parts.errors_sample().size == e.size  # under the keep limit every error is kept


def test_error_sample_is_bounded_for_long_runs():
    s = PatchScorer(0.0)
    n = 100_000
    for _ in range(5):
        gt = np.zeros((n, 2))
        s.update(PatchPredictions(np.ones(n, bool), gt, np.ones(n, bool), gt + 0.1, np.ones(n)))
    from markerbench.scoring.metrics import KEEP_MAX

    assert KEEP_MAX <= s.errors_sample().size <= 2 * KEEP_MAX
    assert s.result()["n_tp"] == 5 * n


def test_threshold_maximises_f1_and_sits_between_scores():
    # Positives score 0.6..0.9, negatives 0.1..0.4: any threshold in (0.4, 0.6) is perfect.
    rows = [((10, 10), (10, 10), s) for s in (0.6, 0.7, 0.8, 0.9)] + [(None, (3, 3), s) for s in (0.1, 0.2, 0.3, 0.4)]
    t, f1 = choose_threshold(preds(rows))
    assert f1 == pytest.approx(1.0)
    assert t == pytest.approx(0.5)


def test_threshold_counts_far_detections_as_errors():
    # A confident far-off detection must not be rewarded.
    rows = [((10, 10), (20, 20), 0.99), ((10, 10), (10, 10), 0.5), (None, None, 0)]
    t, f1 = choose_threshold(preds(rows))
    assert t == pytest.approx(0.5) and f1 == pytest.approx(0.5)
    s = PatchScorer(t)
    s.update(preds(rows))
    assert s.result()["f1"] == pytest.approx(f1)


def test_no_candidates_gives_infinite_threshold():
    t, f1 = choose_threshold(preds([((10, 10), None, 0), (None, None, 0)]))
    assert math.isinf(t) and f1 == 0
