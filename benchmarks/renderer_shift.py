"""Renderer shift: how much each detector's rmse_axis moves when only the rasteriser changes.

    python benchmarks/renderer_shift.py [--detectors NAME[,NAME...]] [--n 8000] [--tune-n 4000]
                                        [--seed 0] [--resamples 2000] [--bound 0.10] [--threads 1]
                                        [--out DIR] [--json PATH]

Each detector runs twice through ``markerbench.api.run`` (no timing pass) on the same N
test samples and ``--tune-n`` tune samples: once on ``synthetic-easy`` and once on
``synthetic-easy-vector`` with ``paired=True``, which draws synthetic-easy's own markers,
negatives and noise and rasterises the markers with matplotlib's Agg instead of the exact
box filter. Sample i is the same marker in both runs, so the two predictions caches are
sample-aligned (checked: same indices and truth points), and each run chooses its own
threshold on its own tune split, as a user's run would.

Printed per detector: rmse_axis_px of each run (over that run's own true positives, as
``markerbench run`` reports it), the number of positives both runs matched, and the ratio
vector / easy of rmse_axis over those shared positives, with a 95 % percentile bootstrap
interval from resampling the shared positive indices (the same draw for both runs, so the
interval is paired). ``within`` compares that interval with the acceptance bound (a
detector that learned markers, not the renderer, loses at most ``--bound``, 10 %): "yes"
when the whole interval is at most 1 + bound, "no" when the whole interval is above it,
"unclear" when it straddles it (a larger ``--n`` narrows it).

Default detectors: every grey patch detector of the markerbench-hsmt4ft plugin in the
registry (the shipped HSMT4FT-family CNNs and their TTA, saddle and subpix variants),
plus corner-subpix and shi-tomasi-saddle as classical references. Rows that fail in
either run are listed with their error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from markerbench import api
from markerbench.datasets.synthetic.vector_easy import SyntheticEasyVector
from markerbench.datasets.synthetic.datasets import SyntheticEasy
from markerbench.plugins import Registry, get_registry
from markerbench.running.predictions import cache_name, cache_path
from markerbench.running.variants import row_key

CNN_PLUGIN = "markerbench-hsmt4ft"
CLASSICAL = ("corner-subpix", "shi-tomasi-saddle")
EASY = SyntheticEasy.name
VECTOR = SyntheticEasyVector.name
LEVEL = 0.95
BOOT_BLOCK = 100  # resamples per step: a (100, M) count matrix, a few MiB at M = 4,000


def default_detectors(registry: Registry) -> list[str]:
    """Every grey, 24x24-capable, non-oracle patch detector of the CNN plugin, then the classical references."""
    shape = SyntheticEasy.shape
    cnn = sorted(name for name, e in registry.detectors.items()
                 if e.plugin.name == CNN_PLUGIN and "patch" in e.cls.modes and not e.cls.raw_input
                 and not e.cls.oracle and e.cls.input_shape in (None, tuple(shape)))
    return cnn + [name for name in CLASSICAL if name in registry.detectors]


def run_pair(detectors: list[str], n: int, tune_n: int, seed: int, threads: int, out: Path
             ) -> tuple[dict[str, dict[str, Any]], dict[str, float]]:
    """Run ``detectors`` on synthetic-easy and on synthetic-easy-vector paired; write both run folders under ``out``.

    Returns ({dataset name: {detector: results row}}, {dataset name: wall time in s}).
    """
    rows: dict[str, dict[str, Any]] = {}
    wall: dict[str, float] = {}
    for dataset, options in ((EASY, {}), (VECTOR, {"paired": True})):
        t0 = time.perf_counter()
        res = api.run(detectors, dataset=dataset, n=n, tune_n=tune_n, seed=seed, out=out / dataset, threads=threads,
                      fps=False, bootstrap=0, dataset_options=options, progress=False, all_figures=False,
                      command="benchmarks/renderer_shift.py")
        wall[dataset] = time.perf_counter() - t0
        rows[dataset] = {r["detector"]: r for r in res.rows if r.get("variant") in (None, "default")}
    return rows, wall


def true_positives(run_dir: Path, row: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(index (N,), gt_xy (N, 2), squared error (N,) with NaN where not a true positive) of a row's test cache.

    A true positive as the scorer counts it: a positive whose top candidate scores at least
    the row's threshold (every candidate for position-only rows) and lies within its radius.
    """
    path = cache_path(run_dir / "predictions", cache_name(row_key(row), row["dataset"], row["split"]))
    rec = np.load(path)  # the sealing trailer after the array data is ignored by numpy
    threshold = -math.inf if row.get("threshold") is None else float(row["threshold"])
    gt = np.column_stack([rec["gt_x"], rec["gt_y"]])
    e2 = (rec["x"] - rec["gt_x"]) ** 2 + (rec["y"] - rec["gt_y"]) ** 2
    hit = rec["has_gt"] & rec["has_pred"] & (rec["score"] >= threshold) & (np.sqrt(e2) <= float(row["radius_px"]))
    return np.asarray(rec["index"]), gt, np.where(hit, e2, np.nan)


def paired_ratio(e2_easy: np.ndarray, e2_vector: np.ndarray, resamples: int, seed: int
                 ) -> tuple[float, list[float] | None]:
    """Ratio vector / easy of rmse over the positives both matched, and its 95 % paired bootstrap interval.

    ``e2_easy``, ``e2_vector``: (M,) squared errors of the same M shared positives. Each
    resample draws M of them with replacement, the same draw for both runs.
    """
    m = len(e2_easy)
    if m == 0 or not np.sum(e2_easy) > 0:
        return math.nan, None
    ratio = math.sqrt(float(np.sum(e2_vector) / np.sum(e2_easy)))
    if resamples <= 0 or m < 2:
        return ratio, None
    rng = np.random.default_rng(seed)
    p = np.full(m, 1.0 / m)
    boot = []
    for k in range(0, resamples, BOOT_BLOCK):
        counts = rng.multinomial(m, p, size=min(BOOT_BLOCK, resamples - k)).astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            boot.append(np.sqrt((counts @ e2_vector) / (counts @ e2_easy)))
    values = np.concatenate(boot)
    values = values[np.isfinite(values)]
    lo, hi = np.percentile(values, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return ratio, [float(lo), float(hi)]


def verdict(ci: list[float] | None, bound: float) -> str:
    """"yes" when the whole interval is within 1 + bound, "no" when all of it is above, else "unclear"."""
    if ci is None:
        return "unclear"
    return "yes" if ci[1] <= 1 + bound else "no" if ci[0] > 1 + bound else "unclear"


def compare(rows: dict[str, dict[str, Any]], out: Path, detectors: list[str], resamples: int, seed: int,
            bound: float) -> list[dict[str, Any]]:
    """One entry per detector: both rows' rmse_axis, the shared-positive ratio and its interval, or the failure."""
    entries = []
    for name in detectors:
        easy, vector = rows[EASY].get(name), rows[VECTOR].get(name)
        entry: dict[str, Any] = {"detector": name}
        failed = [f"{ds}: {r.get('error') if r else 'no row'}" for ds, r in ((EASY, easy), (VECTOR, vector))
                  if r is None or r.get("status") != "ok"]
        if failed:
            entry["failed"] = "; ".join(failed)
            entries.append(entry)
            continue
        index_e, gt_e, e2_e = true_positives(out / EASY, easy)
        index_v, gt_v, e2_v = true_positives(out / VECTOR, vector)
        if not (np.array_equal(index_e, index_v) and np.array_equal(gt_e, gt_v, equal_nan=True)):
            raise RuntimeError(f"{name}: the two runs' caches are not sample-aligned (indices or truth differ)")
        shared = np.isfinite(e2_e) & np.isfinite(e2_v)
        ratio, ci = paired_ratio(e2_e[shared], e2_v[shared], resamples, seed)
        entry.update({
            "rmse_axis_easy": easy.get("rmse_axis_px"), "rmse_axis_vector": vector.get("rmse_axis_px"),
            "recall_easy": easy.get("recall"), "recall_vector": vector.get("recall"),
            "n_positives": int(np.sum(np.isfinite(gt_e[:, 0]))), "n_shared": int(shared.sum()),
            "ratio": None if math.isnan(ratio) else ratio, "ratio_ci": ci, "within": verdict(ci, bound),
        })
        entries.append(entry)
    return entries


def _num(x: float | None, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def print_table(entries: list[dict[str, Any]], bound: float) -> None:
    """The table: detector, both rmse_axis, shared positives, ratio with its interval, verdict."""
    width = max(len("detector"), *(len(e["detector"]) for e in entries))
    head = (f"{'detector':<{width}}  {'rmse_axis easy':>14}  {'rmse_axis vector':>16}  {'shared':>7}  "
            f"{'ratio v/e':>9}  {'95 % interval':>17}  within {bound * 100:g} %")
    print(head)
    print("-" * len(head))
    for e in entries:
        if "failed" in e:
            print(f"{e['detector']:<{width}}  failed: {e['failed']}")
            continue
        ci = e["ratio_ci"]
        interval = "-" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]"
        print(f"{e['detector']:<{width}}  {_num(e['rmse_axis_easy']):>14}  {_num(e['rmse_axis_vector']):>16}  "
              f"{e['n_shared']:>7,}  {_num(e['ratio'], 3):>9}  {interval:>17}  {e['within']}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n".join(__doc__.splitlines()[2:]))
    ap.add_argument("--detectors", default=None, metavar="NAME[,NAME...]",
                    help="detectors to compare (default: every grey HSMT4FT-family patch CNN in the registry, plus "
                         f"{' and '.join(CLASSICAL)})")
    ap.add_argument("--n", type=int, default=8000, help="test samples per run, half positives (default 8,000)")
    ap.add_argument("--tune-n", type=int, default=4000, help="tune samples per run for the threshold (default 4,000)")
    ap.add_argument("--seed", type=int, default=None, help="dataset seed, the same for both runs (default: standard)")
    ap.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples of the ratio (default 2,000)")
    ap.add_argument("--bootstrap-seed", type=int, default=0, help="seed of those resamples (default 0)")
    ap.add_argument("--bound", type=float, default=0.10,
                    help="acceptance bound: the ratio may exceed 1 by at most this (default 0.10)")
    ap.add_argument("--threads", type=int, default=1, help="thread budget of each run (default 1)")
    ap.add_argument("--out", type=Path, default=None,
                    help="keep the two run folders in DIR/<dataset> (default: a temporary folder, removed)")
    ap.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the figures to PATH as JSON")
    args = ap.parse_args(argv)

    registry = get_registry()
    detectors = ([s.strip() for s in args.detectors.split(",") if s.strip()] if args.detectors
                 else default_detectors(registry))
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"{platform.processor() or platform.machine()}")
    print(f"{len(detectors)} detectors; {EASY} vs {VECTOR} (paired=True): n={args.n:,} test, tune_n={args.tune_n:,}, "
          f"seed={'standard' if args.seed is None else args.seed}, {args.resamples:,} resamples, "
          f"threads={args.threads}", flush=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="renderer-shift-") as tmp:
        out = args.out if args.out is not None else Path(tmp)
        rows, wall = run_pair(detectors, args.n, args.tune_n, args.seed, args.threads, out)
        entries = compare(rows, out, detectors, args.resamples, args.bootstrap_seed, args.bound)
    total = time.perf_counter() - t0
    print()
    print_table(entries, args.bound)
    print()
    print("rmse_axis: each run's own true positives; ratio and interval: rmse_axis over the positives both runs "
          f"matched, {LEVEL * 100:g} % paired percentile bootstrap")
    print(f"wall time: {EASY} {wall[EASY]:.1f} s, {VECTOR} {wall[VECTOR]:.1f} s, total {total:.1f} s")
    if args.json is not None:
        doc = {"datasets": [EASY, {"name": VECTOR, "options": {"paired": True}}], "n": args.n,
               "tune_n": args.tune_n, "seed": args.seed, "resamples": args.resamples,
               "bootstrap_seed": args.bootstrap_seed, "bound": args.bound, "threads": args.threads,
               "level": LEVEL, "wall_s": {**wall, "total": total}, "detectors": entries}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    bad = [e["detector"] for e in entries if "failed" in e]
    return 2 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
