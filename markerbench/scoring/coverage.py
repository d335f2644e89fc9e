"""Coverage-aware accuracy: what every row's RMSE means beside the others'.

Each row's RMSE is taken over the positives *it* matched, so a detector that finds only
the easy markers looks precise. After the rows are scored, this module adds, per
dataset and split, from the predictions cache:

* ``rmse_axis_common_px`` / ``n_common``: rmse_axis over the positives that every ok,
  non-oracle row matched (the same samples for every row), rows of low recall (below) left
  out of the set, since one row that finds almost nothing would empty it; those rows, and
  oracles, are scored on the common positives they matched;
* ``low_recall``: the row's recall is far below the best recall among the rows compared
  (below ``LOW_RECALL_SHARE`` of it), so it is never marked best on an error metric;
* ``crlb_axis_px`` and ``efficiency``: where the dataset knows its renderer and noise
  model (``Dataset.crlb_per_sample``), the Cramér–Rao bound over the row's matched
  positives and that bound over the row's rmse_axis on the same samples;
* ``warnings``: a mean signed offset above ``BIAS_WARN_PX``, no detections at all, F1
  = 0 with status ok, each with the likely cause, or an RMSE that rests on a few outliers
  (the worst 0.1 % of matches carry more than ``table.FRAGILE_MSE_SHARE`` of the MSE).

The dataset-level bound (RMS over all test positives) goes to ``doc["coverage"]``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from markerbench.running.predictions import cache_name
from markerbench.running.variants import display_name, row_key
from markerbench.scoring import table
from markerbench.scoring.crlb import LOCAL_LIMIT_PX
from markerbench.scoring.uncertainty import CHUNK, CacheReader, lockstep

#: A row whose recall is below this share of the best recall is not a candidate for "best" on errors.
LOW_RECALL_SHARE = 0.9
#: Mean signed offsets above this (px, either axis) get a warning: usually a pixel-convention slip.
BIAS_WARN_PX = 0.1
#: Positives the dataset-level bound is computed over at most (it is a smooth average; more adds nothing).
CRLB_MAX_SAMPLES = 4000
#: Samples per bound computation: its working memory grows with the chunk (~60 MB at 1,000, ~25 MB at 250),
#: the bounds do not change with it.
CRLB_CHUNK = 250


def _hits(row: Mapping[str, Any], rec: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool: positives the row matched at its threshold."""
    thr = row.get("threshold")
    thr = -math.inf if thr is None or row.get("constant_score") else float(thr)
    has_gt = np.asarray(rec["has_gt"], dtype=bool)
    called = np.asarray(rec["has_pred"], dtype=bool) & (np.asarray(rec["score"]) >= thr)
    dx, dy = rec["x"] - rec["gt_x"], rec["y"] - rec["gt_y"]
    with np.errstate(invalid="ignore"):
        return has_gt & called & (dx * dx + dy * dy <= radius * radius)


def _axis_rmse(rec: np.ndarray, mask: np.ndarray) -> float | None:
    if not mask.any():
        return None
    dx, dy = rec["x"][mask] - rec["gt_x"][mask], rec["y"][mask] - rec["gt_y"][mask]
    return float(math.sqrt(np.mean(np.r_[dx * dx, dy * dy])))


def row_warnings(row: Mapping[str, Any]) -> list[str]:
    """Warnings for an ok row whose numbers point at a convention or configuration slip."""
    if row.get("status") != "ok":
        return []
    out = []
    bx, by = row.get("bias_x_px"), row.get("bias_y_px")
    if any(b is not None and abs(b) > BIAS_WARN_PX for b in (bx, by)):
        out.append(f"mean signed offset ({bx:+.3f}, {by:+.3f}) px exceeds {BIAS_WARN_PX} px: check the pixel "
                   "convention (origin at the centre of the top-left pixel; a 0.5 px shift is the usual slip)")
    n_tp, n_fp = row.get("n_tp"), row.get("n_fp")
    if n_tp == 0 and n_fp == 0 and not row.get("n_detections"):
        out.append("no detections at all: check that the detector supports this image size and input kind, "
                   "and for coded markers the dictionary or tag family")
    elif row.get("f1") == 0:
        out.append("F1 = 0 with status ok: detections exist but none matched within the radius; check the corner "
                   "order and ids (coded markers), the dictionary, or the coordinate convention")
    note = fragile_rmse_note(row)
    if note:
        out.append(note)
    return out


def fragile_rmse_note(row: Mapping[str, Any]) -> str | None:
    """'rmse_px rests on N outliers; ...' when the worst 0.1 % of matches carry much of the MSE, else None."""
    share, trimmed, rmse = row.get("mse_share_worst_0p1pct"), row.get("rmse_trimmed_px"), row.get("rmse_px")
    if share is None or share <= table.FRAGILE_MSE_SHARE:
        return None
    n_tp = row.get("n_tp")
    n = table.n_worst(n_tp)
    who = f"{n} outlier{'s' if n != 1 else ''}" if n else "a few outliers"
    of = f" of the {n_tp:,} matches" if n_tp else " of the matches"
    # Both conventions: the Table I layout shows the per-axis RMSE, the other tables the Euclidean one.
    axis = math.sqrt(2)
    trim = f"{trimmed:.4f} px (per axis {trimmed / axis:.4f})" if trimmed is not None else "not known"
    was = f" (rmse_px {rmse:.4f}, per axis {rmse / axis:.4f})" if rmse is not None else ""
    return (f"rmse_px rests on {who}: the worst 0.1 %{of} carry {share * 100:.0f} % of the squared error; "
            f"the 99 % trimmed RMSE is {trim}{was}")


def add_coverage(doc: dict[str, Any], pred_dir: str | Path | None, dataset: Any = None) -> dict[str, Any]:
    """Fill the coverage fields of every row of ``doc`` (in place) and ``doc["coverage"]``.

    The caches are streamed in chunks (``CacheReader``), so memory does not grow with the
    number of samples: per chunk, each row's hits, their AND over the fair rows, and
    running sums of the squared errors over it.
    """
    rows = [r for r in doc.get("results") or [] if isinstance(r, dict)]
    for r in rows:
        r["warnings"] = row_warnings(r)
    _mark_low_recall(rows)
    info: dict[str, Any] = {"low_recall_share": LOW_RECALL_SHARE, "bias_warn_px": BIAS_WARN_PX}
    if pred_dir is None:
        info["skipped"] = "no output folder, so no predictions cache: common-subset RMSE and efficiency not computed"
        doc["coverage"] = info
        return doc
    radius = float((doc.get("config") or {}).get("radius_px") or 4.0)
    groups: dict[tuple, list[tuple[dict, CacheReader]]] = {}
    for r in rows:
        if r.get("status") != "ok" or r.get("mode") == "frame":
            continue
        path = Path(pred_dir) / cache_name(row_key(r), str(r["dataset"]), str(r["split"]))
        if not path.exists():
            continue
        reader = CacheReader(path)
        key = (r["dataset"], r["split"], reader.n, reader.digest(["index"]))
        groups.setdefault(key, []).append((r, reader))
    datasets: list[dict[str, Any]] = []
    for (name, split, n, _), members in groups.items():
        head_n = min(n, 2 * CRLB_MAX_SAMPLES)
        heads, head_hits, n_common = _common_subset(members, radius, head_n)
        entry: dict[str, Any] = {"dataset": name, "split": split, "n_common": n_common,
                                 "rows_in_common": [display_name(str(r["detector"]), r.get("variant"))
                                                    for r, _ in members if _in_common(r)],
                                 "rows_left_out": [display_name(str(r["detector"]), r.get("variant"))
                                                   for r, _ in members if not _in_common(r)]}
        bound = _bounds(dataset, name, split, heads[0])
        if bound is not None:
            _add_efficiency([(r, rec, hit) for (r, _), rec, hit in zip(members, heads, head_hits)], bound, entry)
        datasets.append(entry)
    datasets += _frame_common_subsets(rows, Path(pred_dir), radius)
    info["datasets"] = datasets
    doc["coverage"] = info
    return doc


def _common_subset(members: list[tuple[dict, CacheReader]], radius: float, head_n: int
                   ) -> tuple[list[np.ndarray], list[np.ndarray], int]:
    """Set every member's ``rmse_axis_common_px`` and ``n_common`` in one streamed pass.

    Returns the first ``head_n`` records (head_n,) of each member, their hits (head_n,) bool
    (the efficiency's samples) and the size of the common subset.
    """
    # The common set is over the fair rows that found most markers: one row that finds almost
    # nothing (a network outside its training conditions) would otherwise empty it for all.
    fair = [_in_common(r) for r, _ in members]
    sq = np.zeros(len(members))  # sum of dx^2 + dy^2 over each member's common samples
    count = np.zeros(len(members), dtype=np.int64)
    n_common = 0
    heads: list[list[np.ndarray]] = [[] for _ in members]
    head_hits: list[list[np.ndarray]] = [[] for _ in members]
    for start, recs in lockstep([reader for _, reader in members], CHUNK):
        hits = [_hits(r, rec, radius) for (r, _), rec in zip(members, recs)]
        fair_hits = [h for h, f in zip(hits, fair) if f]
        common = np.logical_and.reduce(fair_hits) if fair_hits else np.zeros(len(recs[0]), bool)
        n_common += int(common.sum())
        for j, ((r, _), rec, hit) in enumerate(zip(members, recs, hits)):
            # A row outside the set (oracle, low recall) is scored on the common positives it matched.
            mask = common if fair[j] else common & hit
            dx, dy = rec["x"][mask] - rec["gt_x"][mask], rec["y"][mask] - rec["gt_y"][mask]
            sq[j] += float(np.sum(dx * dx) + np.sum(dy * dy))
            count[j] += int(mask.sum())
            if start < head_n:
                heads[j].append(rec[: head_n - start].copy())  # not a view pinning the chunk
                head_hits[j].append(hit[: head_n - start])
        del recs, hits, fair_hits, common  # before the next chunk is read, so two chunks never coexist
    for j, (r, _) in enumerate(members):
        r["rmse_axis_common_px"] = float(math.sqrt(sq[j] / (2 * count[j]))) if count[j] else None
        r["n_common"] = int(count[j])
    cat = [np.concatenate(h) if h else np.zeros(0, members[0][1].dtype) for h in heads]
    cat_hits = [np.concatenate(h) if h else np.zeros(0, bool) for h in head_hits]
    return cat, cat_hits, n_common


def _in_common(row: Mapping[str, Any]) -> bool:
    """Whether ``row`` defines the common subset: ok, not an oracle, and not low-recall."""
    return not row.get("oracle") and not row.get("low_recall")


def _mark_low_recall(rows: list[dict[str, Any]]) -> None:
    by_ds: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        if r.get("status") == "ok" and not r.get("oracle") and r.get("recall") is not None:
            by_ds.setdefault((r.get("dataset"), r.get("split")), []).append(r)
    for r in rows:
        r["low_recall"] = False
    for group in by_ds.values():
        best = max(r["recall"] for r in group)
        for r in group:
            if r["recall"] < LOW_RECALL_SHARE * best:
                r["low_recall"] = True
                r["low_recall_note"] = (f"recall {r['recall']:.3f} is below {LOW_RECALL_SHARE:.0%} of the best "
                                        f"recall here ({best:.3f}): its errors are over the markers it found, "
                                        "so it is not marked best on an error metric")


def _bounds(dataset: Any, name: str, split: str, rec: np.ndarray) -> np.ndarray | None:
    """(N, 2) per-sample bounds on x and y for the cached records ``rec`` (N,) (NaN for negatives), or None.

    ``rec`` is the first samples of a cache (at most 2 x CRLB_MAX_SAMPLES): the bound is an
    average that more samples would not change, and its cost grows with them.
    """
    hook = getattr(dataset, "crlb_per_sample", None)
    if dataset is None or hook is None or getattr(dataset, "name", None) != name:
        return None
    index = np.asarray(rec["index"])
    out = np.full((len(index), 2), np.nan)
    start = 0
    # The first 2 x CRLB_MAX_SAMPLES samples (half positives); efficiency uses the same ones.
    for chunk in dataset.iter_chunks(split, min(len(index), 2 * CRLB_MAX_SAMPLES), CRLB_CHUNK):
        b = hook(chunk)
        if b is None:
            return None
        k = len(chunk)
        if not np.array_equal(np.asarray(chunk.index), index[start:start + k]):
            return None  # the cache is not this dataset's stream; never pair bounds with other samples
        out[start:start + k] = b
        start += k
    return out


def _local(b: np.ndarray) -> np.ndarray:
    """(N,) bool: bounds that are finite and local (a bound of several pixels means the sample's
    centre is not locally identifiable there, e.g. a marker of almost no contrast; see crlb.py)."""
    return np.all(np.isfinite(b), axis=1) & np.all(b <= LOCAL_LIMIT_PX, axis=1)


def _rms_axis(b: np.ndarray) -> float | None:
    v = b[_local(b)]
    return float(math.sqrt(np.mean(v * v))) if len(v) else None


def _add_efficiency(members: list[tuple[dict, np.ndarray, np.ndarray]], bound: np.ndarray,
                    entry: dict[str, Any]) -> None:
    positives = np.asarray(members[0][1]["has_gt"], dtype=bool)
    entry["crlb_axis_px"] = _rms_axis(bound[positives])
    entry["crlb_n"] = int(_local(bound[positives]).sum())
    entry["crlb_nonlocal"] = int((np.all(np.isfinite(bound[positives]), axis=1) & ~_local(bound[positives])).sum())
    entry["crlb_how"] = (f"per-sample Cramér–Rao bound on one coordinate, nuisance parameters unknown, RMS over "
                         f"the first {entry['crlb_n']:,} test positives whose bound is below {LOCAL_LIMIT_PX} px "
                         f"({entry['crlb_nonlocal']} left out); efficiency = bound / rmse_axis over the positives "
                         "of those samples the row matched")
    for r, rec, hit in members:
        ok = hit & _local(bound)
        r["crlb_axis_px"] = _rms_axis(bound[ok])
        rmse = _axis_rmse(rec, ok)
        r["efficiency"] = (r["crlb_axis_px"] / rmse) if rmse and r["crlb_axis_px"] is not None else None


# ----------------------------------------------------------------------------- frame mode


def _truth_errors(frames: list[Any], threshold: float | None, radius: float) -> np.ndarray:
    """(M, 2) prediction - truth for every true point of ``frames`` (in order), NaN where unmatched.

    The run's matching at the row's threshold (frame_metrics.match_frame): detections in
    descending score each take the nearest unmatched true point within the radius, by id
    where both sides carry ids. Detections under the threshold never match, and greedy
    matching in score order gives the same matches with or without them.
    """
    out = []
    thr = -math.inf if threshold is None else float(threshold)
    for f in frames:
        m = len(f.true_xy)
        err = np.full((m, 2), np.nan)
        keep = np.asarray(f.score) >= thr
        xy, score = np.asarray(f.pred_xy)[keep], np.asarray(f.score)[keep]
        ids = None if f.pred_ids is None else np.asarray(f.pred_ids)[keep]
        if len(xy) and m:
            d = xy[:, None, :] - np.asarray(f.true_xy)[None, :, :]
            dist = np.hypot(d[..., 0], d[..., 1])
            dist[dist > radius] = np.inf
            if ids is not None and f.true_ids is not None:
                dist[ids[:, None] != np.asarray(f.true_ids)[None, :]] = np.inf
            taken = np.zeros(m, dtype=bool)
            for i in np.argsort(-score, kind="stable"):
                row = np.where(taken, np.inf, dist[i])
                j = int(np.argmin(row))
                if math.isfinite(row[j]):
                    taken[j] = True
                    err[j] = d[i, j]
        out.append(err)
    return np.concatenate(out) if out else np.zeros((0, 2))


def _frame_common_subsets(rows: list[dict[str, Any]], pred_dir: Path, radius: float) -> list[dict[str, Any]]:
    """rmse_axis_common_px / n_common for frame rows: over the true points every in-common row matched."""
    from markerbench.running.predictions import frame_cache_name, read_frame_cache

    groups: dict[tuple, list[tuple[dict, np.ndarray]]] = {}
    for r in rows:
        if r.get("status") != "ok" or r.get("mode") != "frame":
            continue
        path = pred_dir / frame_cache_name(row_key(r), str(r["dataset"]), str(r["split"]))
        if not path.exists():
            continue
        frames = read_frame_cache(path)
        # Rows scored against another ground-truth set (chessboard vs marker corners) are compared apart.
        key = (r["dataset"], r["split"], r.get("target"), tuple(f.index for f in frames),
               sum(len(f.true_xy) for f in frames))
        groups.setdefault(key, []).append((r, _truth_errors(frames, r.get("threshold"), radius)))
    out = []
    for (name, split, target, _, _), members in groups.items():
        inside = [_in_common(r) for r, _ in members]
        matched = [np.all(np.isfinite(e), axis=1) for _, e in members]
        fair = [m for m, f in zip(matched, inside) if f]
        common = np.logical_and.reduce(fair) if fair else np.zeros(len(matched[0]), bool)
        for (r, e), hit, f in zip(members, matched, inside):
            mask = common if f else common & hit
            r["rmse_axis_common_px"] = float(math.sqrt(np.mean(e[mask] ** 2))) if mask.any() else None
            r["n_common"] = int(mask.sum())
        out.append({"dataset": name, "split": split, "target": target, "n_common": int(common.sum()),
                    "rows_in_common": [display_name(str(r["detector"]), r.get("variant"))
                                       for (r, _), f in zip(members, inside) if f],
                    "rows_left_out": [display_name(str(r["detector"]), r.get("variant"))
                                      for (r, _), f in zip(members, inside) if not f]})
    return out
