"""Bootstrap intervals and paired comparisons for frame-mode rows: the frame is the resampling unit.

A frame (one test image) holds many true points whose errors are not independent (one
lighting, one blur, one pose), so frames, not points, are resampled: resample k gives
frame s (its position in the cache) the Poisson(1) weight w[k, s] of
:func:`uncertainty.poisson_weights`, the very weights patch mode gives sample s. Every row
of one frame dataset thus shares its weights, and the difference of two rows on one
resample is a paired draw.

Per row, at its threshold and with the run's matching (``coverage._truth_errors``:
greedy in score order within the radius, by id where both sides carry ids), each frame
contributes its true positives, false positives (called detections left unmatched), true
points and squared errors over the matches; per pair of rows, the true points both
matched and each row's squared errors over them. Resampled metrics come from the
weighted per-frame sums (rmse_px, rmse_axis_px, precision, recall, F1), the median from
a weighted median of the matched errors (each error weighted by its frame's weight; with
unit weights it is ``np.quantile(errors, 0.5)``, the row's value). Comparisons use
:func:`uncertainty.paired_comparisons`: the same entries, verdicts and low-recall rule as
patch mode, RMSE over the true points both rows matched (``n_both``).

Memory: per-frame arrays (F,) and per-true-point arrays (M,), a (BLOCK, chunk) block of
weights at a time; never an array of resamples x points.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench.running.predictions import FrameRecord, frame_cache_name, read_frame_cache
from markerbench.running.variants import row_key
from markerbench.scoring import uncertainty as U
from markerbench.scoring.coverage import _truth_errors

FRAME_METHOD = ("percentile Poisson bootstrap over test frames (every frame, with all its true points and "
                "detections, an independent Poisson(1) weight per resample), thresholds and options held fixed; "
                "the same weights for every row of a frame dataset, so differences are paired")
UNIT = "true points"  # what a frame comparison's n_both counts


class FrameRow:
    """One frame-mode results row at its threshold, reduced to per-frame sums and per-point errors.

    Attributes: ``tp``, ``fp``, ``pos``, ``e2`` (F,) float64 per frame (true positives,
    false positives, true points, squared error over the matches); ``frame_of`` (M,) int
    (each true point's frame position), ``matched`` (M,) bool and ``e2_point`` (M,) float64
    (0 where unmatched); ``key`` groups the rows that share frames and truth.
    """

    def __init__(self, row: Mapping[str, Any], frames: Sequence[FrameRecord], radius: float) -> None:
        self.row = row
        self.n = len(frames)
        # Frame scoring thresholds every row (frame_metrics.FrameScorer), so no position-only rows here.
        self.position_only = False
        threshold = row.get("threshold")
        err = _truth_errors(list(frames), threshold, radius)  # (M, 2), NaN where unmatched
        counts = np.array([len(f.true_xy) for f in frames], dtype=np.int64)
        self.frame_of = np.repeat(np.arange(self.n), counts)
        self.matched = np.all(np.isfinite(err), axis=1)
        self.e2_point = np.where(self.matched, np.nansum(err * err, axis=1), 0.0)
        thr = -math.inf if threshold is None else float(threshold)
        called = np.array([int(np.count_nonzero(np.asarray(f.score) >= thr)) for f in frames], dtype=np.float64)
        self.tp = np.bincount(self.frame_of, weights=self.matched.astype(np.float64), minlength=self.n)
        self.fp = called - self.tp  # each match is one called detection
        self.pos = counts.astype(np.float64)
        self.e2 = np.bincount(self.frame_of, weights=self.e2_point, minlength=self.n)
        # Rows scored against another ground-truth set (chessboard vs marker corners) are compared apart,
        # as coverage._frame_common_subsets groups them.
        self.key = (row.get("dataset"), row.get("split"), row.get("target"), tuple(f.index for f in frames),
                    int(counts.sum()))
        order = np.argsort(self.e2_point[self.matched], kind="stable")
        self.sorted_err = np.sqrt(self.e2_point[self.matched][order])  # (P,) matched errors, ascending
        self.sorted_frame = self.frame_of[self.matched][order]  # (P,) their frames

    def point(self) -> dict[str, float | None]:
        """The full-sample metrics, computed as the bootstrap computes them."""
        m = U._metrics(*(np.float64(x.sum()) for x in (self.tp, self.fp, self.pos, self.e2)))
        out = {k: U._f(v) for k, v in m.items()}
        out["median_err_px"] = float(np.quantile(self.sorted_err, 0.5)) if self.sorted_err.size else None
        return out


def _design(rows: Sequence[FrameRow], lo: int, hi: int) -> np.ndarray:
    """(hi - lo, 3d + 1 + 2d^2) per-frame sums of frames lo..hi-1, laid out as uncertainty._design:
    per row tp, fp, e2; true points; per pair (i, j) true points both matched, then row i's e2 over them."""
    d, m = len(rows), hi - lo
    a, b = np.searchsorted(rows[0].frame_of, [lo, hi])  # true points are stored frame by frame
    f = rows[0].frame_of[a:b] - lo
    cols = [np.stack([r.tp[lo:hi], r.fp[lo:hi], r.e2[lo:hi]], axis=1) for r in rows]
    cols.append(rows[0].pos[lo:hi, None])
    both = np.zeros((m, d, d))
    err = np.zeros((m, d, d))
    for i, ri in enumerate(rows):
        mi = ri.matched[a:b]
        for j, rj in enumerate(rows):
            mask = (mi & rj.matched[a:b]).astype(np.float64)
            both[:, i, j] = np.bincount(f, weights=mask, minlength=m)
            err[:, i, j] = np.bincount(f, weights=mask * ri.e2_point[a:b], minlength=m)
    cols += [both.reshape(m, d * d), err.reshape(m, d * d)]
    return np.concatenate(cols, axis=1)


def _weighted_medians(r: FrameRow, w: np.ndarray) -> np.ndarray:
    """(B,) weighted medians of row ``r``'s matched errors under frame weights ``w`` (B, F); NaN where
    a resample holds no match. Where the cumulative weight hits exactly half, the mean of the two
    neighbours (so unit weights give ``np.quantile(errors, 0.5)``)."""
    out = np.full(len(w), np.nan)
    if r.sorted_err.size == 0:
        return out
    cum = np.cumsum(w[:, r.sorted_frame], axis=1)  # (B, P): one block of resamples, never all of them
    total = cum[:, -1]
    lo = np.argmax(2 * cum >= total[:, None], axis=1)
    at = cum[np.arange(len(w)), lo]
    exact = 2 * at == total
    hi = np.argmax(cum > at[:, None], axis=1)  # the next error with weight (exists when exact and total > 0)
    med = np.where(exact, 0.5 * (r.sorted_err[lo] + r.sorted_err[hi]), r.sorted_err[lo])
    ok = total > 0
    out[ok] = med[ok]
    return out


def bootstrap_frames(rows: Sequence[FrameRow], resamples: int = U.DEFAULT_RESAMPLES, seed: int = U.DEFAULT_SEED,
                     chunk: int | None = None) -> dict[str, np.ndarray]:
    """Resampled metrics of rows that share their frames: {metric: (resamples, d)} for ``uncertainty.METRICS``.

    Also ``"pair_rmse"`` (resamples, d, d): [:, i, j] is row i's rmse_px over the true
    points rows i and j both matched, its full-sample value ``"pair_rmse_point"`` (d, d)
    and ``"n_both"`` (d, d), the count of those points. ``chunk`` (frames per step, a
    multiple of 8) changes the memory, not the result.
    """
    d, n = len(rows), rows[0].n
    if any(r.key != rows[0].key for r in rows):
        raise ValueError("frame bootstrap rows must share their frames and truth")
    size = U._chunk_size(d) if chunk is None else int(chunk)
    if size % 8:
        raise ValueError(f"chunk must be a multiple of 8, got {size}")
    keys = U.resample_keys(seed, resamples)
    width = 3 * d + 1 + 2 * d * d
    sums = np.zeros((resamples, width))
    unit = np.zeros(width)
    for start in range(0, n, size):
        x = _design(rows, start, min(start + size, n))
        unit += x.sum(axis=0)
        for k0 in range(0, resamples, U.BLOCK):
            w = U.poisson_weights(keys[k0 : k0 + U.BLOCK], start, len(x))  # (B, frames of the chunk)
            sums[k0 : k0 + len(w)] += w @ x
        del x
    out = {m: np.empty((resamples, d)) for m in U.METRICS}
    pos = sums[:, 3 * d]
    for j in range(d):
        for key, value in U._metrics(sums[:, 3 * j], sums[:, 3 * j + 1], pos, sums[:, 3 * j + 2]).items():
            out[key][:, j] = value
    # The median needs every frame's weight at once: (BLOCK, F) weights, (BLOCK, P) per row at a time.
    for k0 in range(0, resamples, U.BLOCK):
        w = U.poisson_weights(keys[k0 : k0 + U.BLOCK], 0, n)
        for j, r in enumerate(rows):
            out["median_err_px"][k0 : k0 + len(w), j] = _weighted_medians(r, w)
    p = 3 * d + 1
    out["pair_rmse"] = U._pair_rmse(sums[:, p : p + d * d].reshape(resamples, d, d),
                                    sums[:, p + d * d :].reshape(resamples, d, d))
    out["pair_rmse_point"] = U._pair_rmse(unit[None, p : p + d * d].reshape(1, d, d),
                                          unit[None, p + d * d :].reshape(1, d, d))[0]
    out["n_both"] = np.rint(unit[p : p + d * d].reshape(d, d)).astype(np.int64)
    return out


def compare_frames(rows: Sequence[FrameRow], boot: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """Paired comparisons of every pair of ok, non-oracle frame rows on rmse_px (over the true points
    both matched, ``n_both``) and f1, as :func:`uncertainty.compare` (entries, verdicts, low-recall rule)."""
    return U.paired_comparisons([r.row for r in rows], [r.point() for r in rows], [r.position_only for r in rows],
                                boot, unit=UNIT)


def add_frame_uncertainty(doc: dict[str, Any], pred_dir: str | Path, resamples: int = U.DEFAULT_RESAMPLES,
                          seed: int = U.DEFAULT_SEED) -> dict[str, Any]:
    """Add ``*_ci`` to every ok frame row with a cache, append their comparisons to ``doc["comparisons"]``
    and say in ``doc["bootstrap"]`` that frames are their resampling unit (in place).

    Run after :func:`uncertainty.add_uncertainty`; a document without frame rows is left as it is.
    """
    if resamples <= 0:
        return doc
    pred_dir = Path(pred_dir)
    radius = float((doc.get("config") or {}).get("radius_px") or 4.0)
    groups: dict[tuple, list[FrameRow]] = {}
    for row in doc.get("results") or []:
        if not isinstance(row, dict) or row.get("status") != "ok" or row.get("mode") != "frame":
            continue
        path = pred_dir / frame_cache_name(row_key(row), str(row["dataset"]), str(row["split"]))
        if not path.exists():
            continue
        r = FrameRow(row, read_frame_cache(path), radius)
        groups.setdefault(r.key, []).append(r)
    if not groups:
        return doc
    comparisons: list[dict[str, Any]] = []
    for rows in groups.values():
        boot = bootstrap_frames(rows, resamples, seed)
        for j, r in enumerate(rows):
            for m in U.METRICS:
                r.row[f"{m}_ci"] = None if r.row.get(m) is None else U._interval(boot[m][:, j])
        comparisons += compare_frames(rows, boot)
    info = doc.setdefault("bootstrap", {"resamples": int(resamples), "seed": int(seed), "level": U.LEVEL,
                                        "metrics": list(U.METRICS), "compared": [m for m, _ in U.COMPARED]})
    if info.get("skipped") == "no predictions cache":  # no patch rows: the frame rows are the whole run
        del info["skipped"]
        info["method"] = FRAME_METHOD
    info["frame_rows"] = {"unit": "frame (a test image, with all its true points and detections)",
                          "method": FRAME_METHOD, "metrics": list(U.METRICS),
                          "rows": sum(len(g) for g in groups.values()), "comparisons_on": f"{UNIT} both matched"}
    doc["comparisons"] = list(doc.get("comparisons") or []) + comparisons
    return doc
