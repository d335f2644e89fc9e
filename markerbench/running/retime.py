"""Re-timing the rows whose only regression is throughput, before the gate calls it one.

On a shared machine a load burst that outlasts most of a dataset's interleaved rounds
(throughput.py) still moves one detector's ratio to the baseline: CI once failed on
harris / shi-tomasi 0.99 -> 0.68 on one dataset while the same pair read 1.01 -> 1.01 on
the next one, minutes later. ``markerbench compare --retime`` therefore re-times each such
row in this process, with the baseline, the NEW run's timing settings (at least 256
images and 11 rounds) and its dataset seed, and the throughput regression stands only if the fresh ratio is past the same
tolerance too (``compare.confirm_fps``). A real slowdown reproduces; a burst does not.
Accuracy regressions are never re-run.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Mapping

from markerbench.workflows.compare import Comparison, FPS_KEYS, _key

MIN_IMAGES = 256
RatioTable = dict[tuple[str, str, str], dict[str, float | None]]


def fps_only_rows(comparison: Comparison) -> list[tuple[str, str, str]]:
    """Keys of rows whose regressions are all throughput-ratio regressions."""
    return [(r.detector, r.dataset, r.split) for r in comparison.rows
            if r.regressions and all(_is_fps(msg) for msg in r.regressions)]


def _is_fps(msg: str) -> bool:
    return any(msg.startswith(f"{k} / ") for k in FPS_KEYS)


def retime(new_doc: Mapping[str, Any], keys: list[tuple[str, str, str]], baseline: str,
           registry: Any = None) -> RatioTable:
    """Fresh fps ratios to ``baseline`` for ``keys`` (rows of ``new_doc``), timed interleaved here."""
    from markerbench.plugins import get_registry
    from markerbench.running.runner import RunSettings
    from markerbench.running.throughput import DEFAULT_ROUNDS, interleaved_timing

    registry = registry or get_registry()
    cfg = new_doc.get("config") or {}
    rows = {_key(r): r for r in new_doc.get("results", [])}
    seeds = {str(d.get("name")): d for d in new_doc.get("datasets") or []}
    by_dataset: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for key in keys:
        by_dataset[(key[1], key[2])].append(rows[key])
    out: RatioTable = {}
    for (name, split), wanted in by_dataset.items():
        base_row = rows.get((baseline, name, split))
        if base_row is None:
            continue
        info = seeds.get(name, {})
        dataset = registry.build_dataset(name, seed=info.get("seed"), **(info.get("options") or {}))
        picked = [base_row] + [r for r in wanted if r is not base_row]
        fresh = [{"detector": r["detector"], "status": "ok", "variant": r.get("variant", "default")} for r in picked]
        dets = [registry.build_detector(r["detector"], **(r.get("options") or {})) for r in picked]
        # The NEW run's settings, but never fewer than MIN_IMAGES images and DEFAULT_ROUNDS rounds:
        # a confirmation must not be noisier than the reference's own timing.
        settings = RunSettings(split=split, timing_n=max(int(cfg.get("timing_n") or 0), MIN_IMAGES),
                               threads=cfg.get("threads"))
        interleaved_timing(dets, fresh, dataset, settings, baseline,
                           rounds=max(int(cfg.get("repeats") or 0), DEFAULT_ROUNDS))
        for r, f in zip(picked, fresh):
            out[_key(r)] = {k: f.get(f"{k}_ratio") if f.get("status") == "ok" else None for k in FPS_KEYS}
    return out
