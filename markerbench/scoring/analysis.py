"""Error analysis data: error vs nuisance, sub-pixel bias maps and the worst failures.

Computed after a run from the predictions cache and the dataset itself: the samples'
metadata (scale, rotation, contrast, blur, noise) and the images of the worst failures
are regenerated deterministically from the dataset's name, seed and split (the cache
holds each sample's ``index``), so the cache stays small. At most ``max_samples`` (first)
samples are analysed, which bounds memory whatever ``n``. The arrays go to
``analysis.npz`` in the run folder and a summary to results.json ``error_analysis``;
``markerbench.reporting.analysis`` draws the figures from them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from markerbench.io import atomic_write_bytes
from markerbench.running.predictions import cache_name
from markerbench.running.variants import display_name, row_key
from markerbench.scoring.uncertainty import CacheReader

ANALYSIS_FILE = "analysis.npz"
MAX_SAMPLES = 50_000
WORST_K = 8
N_BINS = 8
PHASE_BINS = 8

#: (name, how it is computed, the metadata columns it needs)
VARIABLES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("scale", "sqrt(sx*sy), the marker's geometric-mean semi-axis in px", ("sx", "sy")),
    ("rotation", "r1_deg, the first rotation in degrees", ("r1_deg",)),
    ("contrast", "contrast, bright minus dark grey level", ("contrast",)),
    ("blur", "blur (Gaussian blur radius, px)", ("blur",)),
    ("noise", "noise amplitude, grey levels", ("noise",)),
)


#: Metadata columns each variable may come from, in order of preference ("scale" prefers sqrt(sx*sy)).
_ALIASES: dict[str, tuple[str, ...]] = {
    "scale": ("radius", "scale"),
    "rotation": ("r1_deg", "angle_deg", "angle", "rotation"),
    "contrast": ("contrast",),
    "blur": ("blur", "blur_px", "blur_radius"),
    "noise": ("noise",),
}
#: The only metadata columns kept (n,) each: the others would cost memory and are never read.
_WANTED = frozenset({"sx", "sy"}.union(*_ALIASES.values()))


def _variable(name: str, meta: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """(n,) float values of a nuisance variable from the samples' metadata, or None."""
    if name == "scale" and "sx" in meta and "sy" in meta:
        return np.sqrt(np.asarray(meta["sx"], float) * np.asarray(meta["sy"], float))
    for alt in _ALIASES.get(name, (name,)):
        if alt in meta:
            return np.asarray(meta[alt], float)
    return None


def _edges(values: np.ndarray) -> np.ndarray | None:
    v = values[np.isfinite(values)]
    if v.size < 2 * N_BINS or np.ptp(v) <= 0:
        return None
    edges = np.unique(np.quantile(v, np.linspace(0, 1, N_BINS + 1)))
    return edges if edges.size >= 3 else None


def _load_rows(doc: Mapping[str, Any], pred_dir: Path, n: int) -> list[tuple[dict, np.ndarray]]:
    """(row, its first ``n`` cache records (<= n,)) for every ok row with a predictions cache.

    Read with plain reads of those records only (``CacheReader``): memory is bounded by
    ``n`` per row whatever the cache's length.
    """
    out = []
    for row in doc.get("results") or []:
        if row.get("status") != "ok":
            continue
        path = pred_dir / cache_name(row_key(row), str(row["dataset"]), str(row["split"]))
        if path.exists():
            out.append((row, CacheReader(path, n).read(0, n)))
    return out


def _outcome(row: Mapping[str, Any], rec: np.ndarray, radius: float) -> dict[str, np.ndarray]:
    thr = row.get("threshold")
    thr = -math.inf if thr is None or row.get("constant_score") else float(thr)
    has_gt = rec["has_gt"].astype(bool)
    has_pred = rec["has_pred"].astype(bool)
    dx, dy = rec["x"] - rec["gt_x"], rec["y"] - rec["gt_y"]
    err = np.where(has_gt & has_pred, np.hypot(dx, dy), np.inf)
    called = has_pred & (rec["score"] >= thr)
    return {"has_gt": has_gt, "has_pred": has_pred, "called": called, "hit": called & (err <= radius),
            "err": err, "dx": dx, "dy": dy}


def compute(doc: dict[str, Any], pred_dir: str | Path, dataset: Any, max_samples: int = MAX_SAMPLES,
            worst_k: int = WORST_K) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(summary for results.json, arrays for analysis.npz)."""
    pred_dir = Path(pred_dir)
    radius = float((doc.get("config") or {}).get("radius_px") or 4.0)
    split = str((doc.get("config") or {}).get("split") or "test")
    n_total = int((doc.get("config") or {}).get("n") or 0)
    loaded = _load_rows(doc, pred_dir, max_samples)
    summary: dict[str, Any] = {"max_samples": max_samples, "rows": [], "variables": {}, "worst_k": worst_k,
                               "phase_bins": PHASE_BINS, "split": split}
    arrays: dict[str, np.ndarray] = {}
    if not loaded:
        summary["skipped"] = "no predictions cache"
        return summary, arrays
    n = min(len(rec) for _, rec in loaded)
    summary["n_analysed"] = n
    summary["n_total"] = n_total
    if n_total > n:
        summary["note"] = f"analysed the first {n:,} of {n_total:,} samples"
    outcomes = [_outcome(row, rec[:n], radius) for row, rec in loaded]
    index0 = loaded[0][1]["index"][:n]

    # Worst failures per row: positives not found (far-off or no candidate; largest error
    # first, then the largest-error true positives), negatives called positive (highest score).
    picks: list[tuple[np.ndarray, np.ndarray]] = []
    for (row, rec), o in zip(loaded, outcomes):
        pos = np.flatnonzero(o["has_gt"])
        bad = np.where(o["hit"][pos], o["err"][pos], o["err"][pos] + 1e6)  # misses rank first
        bad = np.where(np.isfinite(bad), bad, 1e12)
        pos_pick = pos[np.argsort(-bad, kind="stable")[:worst_k]]
        neg = np.flatnonzero(~o["has_gt"] & o["called"])
        neg_pick = neg[np.argsort(-rec["score"][:n][neg], kind="stable")[:worst_k]]
        picks.append((pos_pick, neg_pick))
    wanted = np.unique(np.concatenate([np.concatenate(p) for p in picks] + [np.zeros(0, np.int64)]).astype(np.int64))

    # One pass over the dataset: metadata of every analysed sample, images of the picked ones.
    meta: dict[str, list[np.ndarray]] = {}
    images: dict[int, np.ndarray] = {}
    pos = 0
    for chunk in dataset.iter_chunks(split, n, min(n, 1000)):
        k = len(chunk)
        for key, col in (chunk.meta or {}).items():
            if key not in _WANTED:
                continue
            arr = np.asarray(col)
            if arr.dtype.kind in "fiub":
                meta.setdefault(key, []).append(arr.astype(np.float64))
        sel = wanted[(wanted >= pos) & (wanted < pos + k)]
        for i in sel:
            images[int(i)] = np.asarray(chunk.images[int(i) - pos]).copy()
        if not np.array_equal(chunk.index, index0[pos : pos + k]):
            summary["skipped"] = "the dataset's samples do not match the predictions cache"
            return summary, {}
        pos += k
    metas = {key: np.concatenate(v) for key, v in meta.items() if sum(x.size for x in v) == n}

    has_gt = outcomes[0]["has_gt"]
    for name, how, _ in VARIABLES:
        values = _variable(name, metas)
        if values is None:
            continue
        edges = _edges(values[has_gt])
        if edges is None:
            continue
        summary["variables"][name] = {"how": how, "edges": edges.tolist()}
        arrays[f"var_{name}_edges"] = edges
        which = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, edges.size - 2)
        for j, o in enumerate(outcomes):
            counts, tps, med, rmse = [], [], [], []
            for b in range(edges.size - 1):
                m = o["has_gt"] & (which == b) & np.isfinite(values)
                e = o["err"][m & o["hit"]]
                counts.append(int(m.sum()))
                tps.append(int(e.size))
                med.append(float(np.median(e)) if e.size else np.nan)
                rmse.append(float(np.sqrt(np.mean(e * e))) if e.size else np.nan)
            arrays[f"r{j}_bin_{name}_count"] = np.array(counts)
            arrays[f"r{j}_bin_{name}_tp"] = np.array(tps)
            arrays[f"r{j}_bin_{name}_median"] = np.array(med)
            arrays[f"r{j}_bin_{name}_rmse"] = np.array(rmse)

    for j, ((row, rec), o, (pos_pick, neg_pick)) in enumerate(zip(loaded, outcomes, picks)):
        hit = o["hit"]
        gx, gy = rec["gt_x"][:n][hit], rec["gt_y"][:n][hit]
        fx, fy = gx - np.floor(gx), gy - np.floor(gy)  # 0 = on a pixel centre, 0.5 = between pixels
        ix = np.minimum((fx * PHASE_BINS).astype(int), PHASE_BINS - 1)
        iy = np.minimum((fy * PHASE_BINS).astype(int), PHASE_BINS - 1)
        flat = iy * PHASE_BINS + ix
        size = PHASE_BINS * PHASE_BINS
        arrays[f"r{j}_bias_count"] = np.bincount(flat, minlength=size).reshape(PHASE_BINS, PHASE_BINS)
        arrays[f"r{j}_bias_sdx"] = np.bincount(flat, o["dx"][hit], size).reshape(PHASE_BINS, PHASE_BINS)
        arrays[f"r{j}_bias_sdy"] = np.bincount(flat, o["dy"][hit], size).reshape(PHASE_BINS, PHASE_BINS)
        for kind, pick in (("pos", pos_pick), ("neg", neg_pick)):
            arrays[f"r{j}_{kind}_index"] = index0[pick]
            arrays[f"r{j}_{kind}_images"] = (np.stack([images[int(i)] for i in pick]) if pick.size
                                             else np.zeros((0, 1, 1), np.uint8))
            arrays[f"r{j}_{kind}_gt"] = np.stack([rec["gt_x"][:n][pick], rec["gt_y"][:n][pick]], axis=1)
            arrays[f"r{j}_{kind}_pred"] = np.stack([rec["x"][:n][pick], rec["y"][:n][pick]], axis=1)
            arrays[f"r{j}_{kind}_score"] = rec["score"][:n][pick]
            arrays[f"r{j}_{kind}_called"] = o["called"][pick]
            arrays[f"r{j}_{kind}_err"] = o["err"][pick]
        summary["rows"].append({"key": row_key(row), "label": display_name(str(row["detector"]), row.get("variant")),
                                "prefix": f"r{j}", "oracle": bool(row.get("oracle")),
                                "n_true_positives": int(hit.sum()),
                                "mean_dx_px": float(np.mean(o["dx"][hit])) if hit.any() else None,
                                "mean_dy_px": float(np.mean(o["dy"][hit])) if hit.any() else None})
    return summary, arrays


def write(out: str | Path, doc: dict[str, Any], dataset: Any, max_samples: int = MAX_SAMPLES) -> None:
    """Compute the analysis for the run in ``out`` and store it (``analysis.npz``, doc["error_analysis"])."""
    import io

    out = Path(out)
    try:
        summary, arrays = compute(doc, out / "predictions", dataset, max_samples)
    except Exception as exc:  # the analysis must never sink a finished run
        doc["error_analysis"] = {"skipped": f"{type(exc).__name__}: {exc}"}
        return
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(out / ANALYSIS_FILE, buf.getvalue())
    doc["error_analysis"] = summary


def load(out: str | Path) -> dict[str, np.ndarray]:
    path = Path(out) / ANALYSIS_FILE
    if not path.exists():
        return {}
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
