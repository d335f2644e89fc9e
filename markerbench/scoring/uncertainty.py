"""Bootstrap confidence intervals and paired comparisons, from a run's predictions cache.

After a run, each detector's top candidate per test sample is in ``predictions/``. At
the row's threshold (chosen on the tune split, held fixed here) every sample is a true
positive, a false positive, a miss or a true negative, with an error for true positives.
The bootstrap resamples the *samples* (stratified: positives and negatives separately,
so every resample keeps the split's 50/50 design), ``resamples`` times with a seeded
generator, and recomputes RMSE, per-axis RMSE, median error, precision, recall and F1.
The same resampled indices serve every detector, so the difference between two
detectors on one resample is a *paired* bootstrap draw: its 2.5-97.5 % percentiles give
the interval of the difference, and a difference whose interval contains 0 is "inside
the noise", never a win.

What the intervals cover: the sampling noise of the test set at fixed thresholds and
fixed options. They do not cover the noise of the threshold choice on the tune split,
of the option search, or of timing (throughput is reported as the median over repeats
with its IQR). No correction for multiple comparisons is applied.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench.scoring.metrics import HIST_BIN_PX
from markerbench.running.predictions import cache_name
from markerbench.running.variants import display_name, row_key

DEFAULT_RESAMPLES = 1000
DEFAULT_SEED = 0
LEVEL = 0.95
BLOCK = 100  # resamples per vectorised block (memory: BLOCK x n float64)
MAX_SAMPLES = 2_000_000  # bootstrap at most this many samples per row (the first ones)
METRICS = ("rmse_px", "rmse_axis_px", "median_err_px", "precision", "recall", "f1")
COMPARED = (("rmse_px", "lower"), ("f1", "higher"))
METHOD = ("percentile bootstrap over test samples, stratified by class (positives and negatives resampled "
          "separately), thresholds and options held fixed; the same resampled indices for every detector, so "
          "differences are paired")


class _Row:
    """Per-sample outcome of one results row at its threshold."""

    def __init__(self, row: Mapping[str, Any], rec: np.ndarray, radius: float) -> None:
        self.row = row
        self.index = np.asarray(rec["index"])
        self.has_gt = np.asarray(rec["has_gt"], dtype=bool)
        position_only = bool(row.get("constant_score"))
        thr = row.get("threshold")
        thr = -math.inf if thr is None or position_only else float(thr)
        has_pred = np.asarray(rec["has_pred"], dtype=bool)
        called = has_pred & (np.asarray(rec["score"]) >= thr)
        dx, dy = rec["x"] - rec["gt_x"], rec["y"] - rec["gt_y"]
        e2 = np.where(self.has_gt & has_pred, dx * dx + dy * dy, np.inf)
        hit = called & (e2 <= radius * radius)
        fp = called & ~hit
        if position_only:
            fp &= self.has_gt
        self.tp = hit.astype(np.float64)
        self.fp = fp.astype(np.float64)
        self.e2 = np.where(hit, e2, 0.0)
        self.position_only = position_only
        tp_idx = np.flatnonzero(hit)
        err = np.sqrt(e2[tp_idx])
        order = np.argsort(err, kind="stable")
        self.tp_sorted_idx = tp_idx[order]
        # quantised like PatchScorer's 1e-4 px histogram, so intervals and the reported median agree
        self.tp_sorted_err = (np.floor(err[order] / HIST_BIN_PX) + 0.5) * HIST_BIN_PX


def _metrics(tp: np.ndarray, fp: np.ndarray, pos: np.ndarray, e2: np.ndarray) -> dict[str, np.ndarray]:
    with np.errstate(divide="ignore", invalid="ignore"):
        rmse = np.where(tp > 0, np.sqrt(e2 / np.maximum(tp, 1)), np.nan)
        fn = pos - tp
        return {
            "rmse_px": rmse,
            "rmse_axis_px": rmse / math.sqrt(2),
            "precision": np.where(tp + fp > 0, tp / (tp + fp), np.nan),
            "recall": np.where(pos > 0, tp / pos, np.nan),
            "f1": np.where(2 * tp + fp + fn > 0, 2 * tp / (2 * tp + fp + fn), np.nan),
        }


def _weighted_median(w: np.ndarray, r: _Row) -> np.ndarray:
    """Lower median of the true-positive errors under per-sample weights ``w`` (b x n)."""
    if r.tp_sorted_err.size == 0:
        return np.full(w.shape[0], np.nan)
    cum = np.cumsum(w[:, r.tp_sorted_idx], axis=1)
    total = cum[:, -1]
    k = np.argmax(cum >= 0.5 * total[:, None], axis=1)
    return np.where(total > 0, r.tp_sorted_err[k], np.nan)


def _weights(rng: np.random.Generator, b: int, pos_idx: np.ndarray, neg_idx: np.ndarray, n: int) -> np.ndarray:
    w = np.zeros((b, n))
    for idx in (pos_idx, neg_idx):
        m = idx.size
        if m == 0:
            continue
        draws = rng.integers(0, m, (b, m)) + (np.arange(b) * m)[:, None]
        w[:, idx] = np.bincount(draws.ravel(), minlength=b * m).reshape(b, m)
    return w


def bootstrap(rows: Sequence[_Row], resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED
              ) -> dict[str, np.ndarray]:
    """Resampled metrics: {metric: (resamples, len(rows))}; rows must share their samples.

    Also ``"pair_rmse"`` (resamples, d, d): entry [:, i, j] is row i's rmse_px over the
    samples rows i and j both matched (the paired comparison's common subset).
    """
    n = rows[0].has_gt.size
    has_gt = rows[0].has_gt
    pos_idx, neg_idx = np.flatnonzero(has_gt), np.flatnonzero(~has_gt)
    d = len(rows)
    stats = np.empty((n, 3 * d + 1))
    for j, r in enumerate(rows):
        stats[:, 3 * j], stats[:, 3 * j + 1], stats[:, 3 * j + 2] = r.tp, r.fp, r.e2
    stats[:, -1] = has_gt
    hits = np.stack([r.tp for r in rows], axis=1)  # (n, d)
    e2 = np.stack([r.e2 for r in rows], axis=1)  # (n, d), 0 where not matched
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    out = {m: np.empty((resamples, d)) for m in METRICS}
    out["pair_rmse"] = np.empty((resamples, d, d))
    for start in range(0, resamples, BLOCK):
        b = min(BLOCK, resamples - start)
        w = _weights(rng, b, pos_idx, neg_idx, n)
        sums = w @ stats  # (b, 3d+1)
        pos = sums[:, -1]
        for j, r in enumerate(rows):
            m = _metrics(sums[:, 3 * j], sums[:, 3 * j + 1], pos, sums[:, 3 * j + 2])
            for key, value in m.items():
                out[key][start : start + b, j] = value
            out["median_err_px"][start : start + b, j] = _weighted_median(w, r)
        out["pair_rmse"][start : start + b] = _pair_rmse(w, hits, e2)
    return out


def _pair_rmse(w: np.ndarray, hits: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """(b, d, d): [k, i, j] = row i's rmse over the samples rows i and j both matched, weights w[k]."""
    b, d = w.shape[0], hits.shape[1]
    out = np.empty((b, d, d))
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(d):
            both = (w * hits[:, i]) @ hits  # (b, d): weighted count matched by i and j
            err = (w * e2[:, i]) @ hits  # e2 of i is 0 where i missed, so this sums over both
            out[:, i, :] = np.where(both > 0, np.sqrt(err / np.maximum(both, 1e-300)), np.nan)
    return out


def point(r: _Row) -> dict[str, float | None]:
    """The full-sample metrics, computed the way the bootstrap computes them."""
    m = _metrics(r.tp.sum(), r.fp.sum(), float(r.has_gt.sum()), r.e2.sum())
    out = {k: _f(v) for k, v in m.items()}
    out["median_err_px"] = _f(_weighted_median(np.ones((1, r.tp.size)), r)[0])
    return out


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _interval(values: np.ndarray) -> list[float] | None:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    lo, hi = np.percentile(v, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return [float(lo), float(hi)]


def _decision_metric(metric: str) -> bool:
    return metric in ("precision", "f1")


def compare(rows: Sequence[_Row], boot: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """Paired comparisons of every pair of ok, non-oracle rows on rmse_px and f1.

    RMSE is compared on the samples both rows matched (their count is ``n_both``), never
    over each row's own matches. A row flagged ``low_recall`` (scoring/coverage.py) is never
    called better on RMSE: it may be more precise on what it found, which is said instead.
    """
    out = []
    points = [point(r) for r in rows]
    full = np.ones((1, rows[0].tp.size))
    hits = np.stack([r.tp for r in rows], axis=1)
    pair_point = _pair_rmse(full, hits, np.stack([r.e2 for r in rows], axis=1))[0]
    n_both = (hits.T @ hits).astype(int)
    for metric, better in COMPARED:
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                a, b = rows[i], rows[j]
                if a.row.get("oracle") or b.row.get("oracle"):
                    continue
                if _decision_metric(metric) and (a.position_only or b.position_only):
                    continue
                paired = metric == "rmse_px"
                if paired:
                    pa, pb = _f(pair_point[i, j]), _f(pair_point[j, i])
                    diff = boot["pair_rmse"][:, i, j] - boot["pair_rmse"][:, j, i]
                else:
                    pa, pb = points[i][metric], points[j][metric]
                    diff = boot[metric][:, i] - boot[metric][:, j]
                if pa is None or pb is None:
                    continue
                ci = _interval(diff)
                if ci is None:
                    continue
                a_wins = ci[1] < 0 if better == "lower" else ci[0] > 0
                b_wins = ci[0] > 0 if better == "lower" else ci[1] < 0
                finite = diff[np.isfinite(diff)]
                p_a = float(np.mean(finite < 0 if better == "lower" else finite > 0)) if finite.size else None
                name_a = display_name(str(a.row["detector"]), a.row.get("variant"))
                name_b = display_name(str(b.row["detector"]), b.row.get("variant"))
                verdict = "A better" if a_wins else "B better" if b_wins else "inside the noise"
                winner = name_a if a_wins else name_b if b_wins else None
                note = None
                if paired and winner is not None:
                    if (a if a_wins else b).row.get("low_recall"):
                        note = (f"{winner} is more precise on the {int(n_both[i, j]):,} samples both matched, but "
                                "its recall is far below the best, so it is not called better")
                        verdict, winner = "not called: low recall", None
                entry = {
                    "metric": metric, "better": better, "a": name_a, "b": name_b,
                    "a_key": row_key(a.row), "b_key": row_key(b.row), "dataset": a.row.get("dataset"),
                    "a_value": pa, "b_value": pb, "delta": pa - pb, "ci": ci,
                    "verdict": verdict, "winner": winner, "p_a_better": p_a,
                }
                if paired:
                    entry["n_both"] = int(n_both[i, j])
                    entry["on"] = "samples both matched"
                if note:
                    entry["note"] = note
                out.append(entry)
    return out


def add_uncertainty(doc: dict[str, Any], pred_dir: str | Path, resamples: int = DEFAULT_RESAMPLES,
                    seed: int = DEFAULT_SEED, max_samples: int = MAX_SAMPLES) -> dict[str, Any]:
    """Add ``*_ci`` to every ok row, ``comparisons`` and ``bootstrap`` to ``doc`` (in place)."""
    pred_dir = Path(pred_dir)
    radius = float((doc.get("config") or {}).get("radius_px") or 4.0)
    info: dict[str, Any] = {"resamples": int(resamples), "seed": int(seed), "level": LEVEL, "method": METHOD,
                            "metrics": list(METRICS), "compared": [m for m, _ in COMPARED]}
    if resamples <= 0:
        info["skipped"] = "disabled (--bootstrap 0)"
        doc["bootstrap"] = info
        return doc
    groups: dict[tuple, list[_Row]] = {}
    truncated = False
    for row in doc.get("results") or []:
        if row.get("status") != "ok":
            continue
        path = pred_dir / cache_name(row_key(row), str(row["dataset"]), str(row["split"]))
        if not path.exists():
            continue
        rec = np.load(path, mmap_mode="r")
        if len(rec) > max_samples:
            rec, truncated = rec[:max_samples], True
        r = _Row(row, np.array(rec), radius)
        key = (row["dataset"], row["split"], len(r.index), hash(r.index.tobytes()), hash(r.has_gt.tobytes()))
        groups.setdefault(key, []).append(r)
    comparisons: list[dict[str, Any]] = []
    for rows in groups.values():
        boot = bootstrap(rows, resamples, seed)
        for j, r in enumerate(rows):
            for m in METRICS:
                value = r.row.get(m)
                r.row[f"{m}_ci"] = None if value is None else _interval(boot[m][:, j])
        comparisons += compare(rows, boot)
    if truncated:
        info["note"] = f"bootstrapped on the first {max_samples:,} samples of each row"
    if not groups:
        info["skipped"] = "no predictions cache"
    doc["bootstrap"] = info
    doc["comparisons"] = comparisons
    return doc
