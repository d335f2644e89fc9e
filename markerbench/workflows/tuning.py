"""Option search on the ``tune`` split (``markerbench tune``) and the options file it writes.

Every detector declares the options worth tuning with ``Option(search=[...])``. The
search is a seeded grid (when the whole grid fits the budget) or a seeded random sample
of it (the declared defaults always first), run on the ``tune`` split only:

* the first ``tune_n`` samples of ``tune`` are read once and split into two disjoint
  halves: half A (samples 0 .. tune_n/2-1) picks each configuration's F1-maximising
  score threshold (the runner's rule), half B (the rest) scores it at that threshold;
* objective: the highest F1 on half B; configurations within max(``f1_tolerance``, one
  binomial standard error of the best F1 on half B) of the best F1 count as tied and the
  lowest Euclidean RMSE on half B among them wins (for
  position-only detectors, whose score carries no decision, the lowest RMSE wins);
* the ``test`` split is never read (a test wraps the dataset and checks it).

Budget: with more than 8 configurations, successive halving: all of them are scored on
the first quarter of each half, and the best quarter of them (the defaults always kept)
on the whole halves; the winner is chosen on the whole halves. Options that change speed
only (``batch_size``, ``threads``) are not searched.

The options file (``markerbench run --options FILE`` applies it)::

    {"format": "markerbench-options/1", "dataset": "synthetic-easy", "dataset_version": "1",
     "dataset_seed": 0, "created": "...", "detectors": {"harris": {"block_size": 5, ...}},
     "search": {"budget": 48, "seed": 0, "tune_n": 4000, "objective": "...",
                "scores": {"harris": {"default": {...}, "best": {...}, "method": "random",
                                      "grid_size": 3456, "evaluated": 48, "seconds": 2.1}}}}
"""

from __future__ import annotations

import datetime as _dt
import itertools
import json
import math
import time
import zlib
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detector
from markerbench.errors import UsageError
from markerbench.scoring.metrics import DEFAULT_RADIUS_PX
from markerbench.scoring.score import score_patch
from markerbench.plugins import Registry, get_registry
from markerbench.running.variants import TUNED

FORMAT = "markerbench-options/1"
DEFAULT_BUDGET = 48
DEFAULT_TUNE_N = 4000
DEFAULT_F1_TOLERANCE = 0.005
STAGE1_MIN = 100  # successive halving only when each quarter-half holds at least this many samples
SPEED_ONLY = frozenset({"batch_size", "threads", "num_threads"})
OBJECTIVE = ("maximise F1 on half B of the tune split's first tune_n samples at the threshold chosen (max F1) on "
             "half A; configurations within max(f1_tolerance, one binomial standard error of the best F1) of the "
             "best F1 are tied and the lowest Euclidean RMSE on half B among them wins (position-only detectors: "
             "lowest RMSE); the test split is never read")


# ----------------------------------------------------------------------------- search space


def search_space(cls: type[Detector]) -> dict[str, list[Any]]:
    """The declared ``search`` values of each tunable option (speed-only options left out)."""
    space: dict[str, list[Any]] = {}
    for key, opt in cls.options.items():
        if opt.search is None or key in SPEED_ONLY:
            continue
        values = []
        for v in opt.search:
            v = opt.coerce(cls.name, key, v)
            if v not in values:
                values.append(v)
        if values:
            space[key] = values
    return space


def candidates(cls: type[Detector], budget: int, seed: int) -> tuple[list[dict[str, Any]], str, int]:
    """Configurations to try: (list of option overrides, "grid"/"random", grid size).

    The first is always ``{}`` (the declared defaults). With a grid no larger than the
    budget every grid point is tried; otherwise a seeded random sample without repeats.
    """
    space = search_space(cls)
    keys = sorted(space)
    grid_size = int(np.prod([len(space[k]) for k in keys])) if keys else 1
    defaults = {k: cls.options[k].default for k in keys}
    out: list[dict[str, Any]] = [{}]
    seen = {tuple(defaults[k] for k in keys)}
    if grid_size <= budget:
        for combo in itertools.product(*(space[k] for k in keys)):
            if combo not in seen:
                seen.add(combo)
                out.append(dict(zip(keys, combo)))
        return out[:budget], "grid", grid_size
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(cls.name.encode())]))
    tries = 0
    while len(out) < budget and tries < 50 * budget:
        tries += 1
        combo = tuple(space[k][int(rng.integers(len(space[k])))] for k in keys)
        if combo not in seen:
            seen.add(combo)
            out.append({k: v for k, v in zip(keys, combo) if v != defaults[k]})
    return out, "random", grid_size


# ----------------------------------------------------------------------------- scoring


def _split_chunk(chunk: Chunk) -> tuple[Chunk, Chunk]:
    half = len(chunk) // 2

    def part(a: int, b: int) -> Chunk:
        return Chunk(index=chunk.index[a:b], images=chunk.images[a:b], points=chunk.points[a:b], ids=None,
                     meta={k: v[a:b] for k, v in chunk.meta.items()})

    return part(0, half), part(half, len(chunk))


def _head(chunk: Chunk, n: int) -> Chunk:
    return Chunk(index=chunk.index[:n], images=chunk.images[:n], points=chunk.points[:n], ids=None,
                 meta={k: v[:n] for k, v in chunk.meta.items()})


def score_config(det: Detector, half_a: Chunk, half_b: Chunk, radius: float) -> dict[str, Any]:
    """Threshold from half A, metrics on half B (see the module docstring)."""
    from markerbench.running.runner import patch_predictions

    tune = None if det.constant_score else [patch_predictions(det, half_a)]
    scored = score_patch(tune, [patch_predictions(det, half_b)], radius, position_only=det.constant_score)
    r = scored.metrics
    return {"f1": r["f1"], "rmse_px": r["rmse_px"], "precision": r["precision"], "recall": r["recall"],
            "threshold": scored.threshold, "f1_half_a": scored.tune_f1}


def _rank(scored: Sequence[tuple[dict[str, Any], dict[str, Any]]], tolerance: float,
          position_only: bool, n_pos: int = 0) -> list[int]:
    """Configuration indices, best first (see the module docstring); failed ones last.

    Ties: F1 within max(tolerance, SE) of the best, SE = sqrt(F1 (1 - F1) / n_pos) the
    binomial standard error of the best F1 on half B (the "one standard error" rule), so a
    difference in F1 inside the noise of half B does not buy a worse RMSE. The tied
    configurations come first by RMSE, then the others by F1.
    """
    def rmse(s: Mapping[str, Any]) -> float:
        return s["rmse_px"] if s.get("rmse_px") is not None else math.inf

    ok = [i for i, (_, s) in enumerate(scored) if "error" not in s]
    failed = [i for i in range(len(scored)) if i not in ok]
    if not ok:
        return failed
    if position_only:
        return sorted(ok, key=lambda i: (rmse(scored[i][1]), i)) + failed
    f1 = {i: scored[i][1]["f1"] if scored[i][1]["f1"] is not None else -1.0 for i in ok}
    top = max(f1.values())
    se = math.sqrt(max(top * (1 - top), 0.0) / n_pos) if n_pos > 0 and top > 0 else 0.0
    tied = {i for i in ok if f1[i] >= top - max(tolerance, se)}
    return sorted(ok, key=lambda i: (0, rmse(scored[i][1]), -f1[i], i) if i in tied
                  else (1, -f1[i], rmse(scored[i][1]), i)) + failed


def _score_one(cls: type[Detector], cfg: dict[str, Any], half_a: Chunk, half_b: Chunk, radius: float,
               threads: int | None) -> dict[str, Any]:
    try:
        det = cls(**cfg)
        det.set_threads(threads)
        return score_config(det, half_a, half_b, radius)
    except Exception as exc:  # an invalid combination is skipped, not fatal
        return {"error": f"{type(exc).__name__}: {exc}"}


def _halves_task(half_a: Chunk, half_b: Chunk, threads: int | None) -> None:
    """In a worker: keep the tune halves (sent once) and the thread budget for the configurations."""
    from markerbench.running.isolation import worker_state

    if threads is not None:
        import cv2

        cv2.setNumThreads(int(threads))
    worker_state()["halves"] = (half_a, half_b)


def _config_task(cls: type[Detector], cfg: dict[str, Any], radius: float, threads: int | None) -> dict[str, Any]:
    """In a worker: one configuration scored on the halves it keeps."""
    from markerbench.running.isolation import worker_state

    half_a, half_b = worker_state()["halves"]
    return _score_one(cls, cfg, half_a, half_b, radius, threads)


def _score_all(cls: type[Detector], configs: Sequence[dict[str, Any]], half_a: Chunk, half_b: Chunk,
               radius: float, threads: int | None,
               isolation: Any = None) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Every configuration scored; in a worker process by default (``isolation``: an Isolation, None =
    the default), where one that hangs, leaks, panics or exits is a failed configuration and the
    next gets a fresh worker."""
    from markerbench.running.isolation import DetectorSpec, Isolation, Worker, WorkerFailure, describe_exception

    isolation = isolation if isolation is not None else Isolation()
    if not isolation.enabled or isinstance(DetectorSpec.of(cls), str):
        scored = []
        for cfg in configs:
            try:
                s = _score_one(cls, cfg, half_a, half_b, radius, threads)
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # SystemExit or a panic: that configuration fails, not the search
                s = {"error": describe_exception(exc)}
            scored.append((dict(cfg), s))
        return scored
    budget = isolation.budget(samples=len(half_a) + len(half_b))
    scored = []
    worker: Worker | None = None
    try:
        for cfg in configs:
            try:
                if worker is None or not worker.alive:
                    worker = Worker(isolation, cls.name)
                    worker.call(_halves_task, half_a, half_b, threads, budget=budget, what="tuning set-up")
                s = worker.call(_config_task, cls, cfg, radius, threads, budget=budget, what=f"configuration {cfg}")
            except WorkerFailure as exc:
                s = {"error": exc.reason}
            scored.append((dict(cfg), s))
    finally:
        if worker is not None:
            worker.close()
    return scored


class RecordingDataset:
    """Wraps a dataset and records every split it is asked for (``requested``)."""

    def __init__(self, inner: Dataset) -> None:
        self.inner = inner
        self.requested: list[str] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def iter_chunks(self, split: str, *args: Any, **kwargs: Any):
        self.requested.append(split)
        return self.inner.iter_chunks(split, *args, **kwargs)


def _read_tune(ds: Any, tune_n: int) -> Chunk:
    parts = list(ds.iter_chunks("tune", tune_n, tune_n))
    if len(parts) == 1:
        return parts[0]
    return Chunk(index=np.concatenate([p.index for p in parts]), images=np.concatenate([p.images for p in parts]),
                 points=[q for p in parts for q in p.points], ids=None,
                 meta={k: np.concatenate([p.meta[k] for p in parts]) for k in parts[0].meta})


def tune(detectors: str | Sequence[str] | None = None, dataset: str = "synthetic-easy", seed: int | None = None,
         budget: int = DEFAULT_BUDGET, tune_n: int = DEFAULT_TUNE_N, search_seed: int = 0,
         radius: float = DEFAULT_RADIUS_PX, f1_tolerance: float = DEFAULT_F1_TOLERANCE,
         out: str | Path | None = None, registry: Registry | None = None, dataset_obj: Any = None,
         progress: Any = None, threads: int | None = None, isolation: Any = None) -> dict[str, Any]:
    """Search each detector's declared options on the tune split; return (and write) the options doc.

    ``detectors``: None/"all" = every non-oracle detector of the dataset's mode that declares
    searchable options. ``dataset_obj`` replaces the registry's dataset (tests wrap it).
    ``progress``: a callable taking one line of text, or None. ``isolation``: a
    ``markerbench.running.isolation.Isolation`` (None: each detector's configurations in a
    worker process under the default time and memory limits).
    """
    registry = registry or get_registry()
    if not isinstance(budget, (int, np.integer)) or budget < 1:
        raise UsageError(f"budget must be a positive integer, got {budget!r}")
    if not isinstance(tune_n, (int, np.integer)) or tune_n < 4:
        raise UsageError(f"tune_n must be an integer >= 4, got {tune_n!r}")
    ds = dataset_obj if dataset_obj is not None else registry.build_dataset(dataset, seed=seed)
    if ds.mode != "patch":
        raise UsageError(f"dataset {ds.name!r} is a {ds.mode}-mode dataset; tuning supports patch mode only")
    if detectors is None or detectors == "all" or detectors == ["all"]:
        names = [n for n, e in sorted(registry.detectors.items())
                 if ds.mode in e.cls.modes and not e.cls.oracle and e.cls.raw_input == bool(ds.raw_input)
                 and search_space(e.cls)]
    elif isinstance(detectors, str):
        names = [s.strip() for s in detectors.split(",") if s.strip()]
    else:
        names = list(detectors)
    if not names:
        raise UsageError("no detectors to tune")
    classes = {n: registry.detector_entry(n).cls for n in names}
    for n, cls in classes.items():
        if ds.mode not in cls.modes:
            raise UsageError(f"detector {n!r} does not support {ds.mode} mode")
    if threads is not None:
        import cv2

        cv2.setNumThreads(int(threads))
    half_a, half_b = _split_chunk(_read_tune(ds, int(tune_n)))
    best_options: dict[str, dict[str, Any]] = {}
    scores: dict[str, Any] = {}
    for name, cls in classes.items():
        t0 = time.perf_counter()
        configs, method, grid_size = candidates(cls, int(budget), search_seed)
        n_pos = int(half_b.has_marker.sum())
        position_only = bool(cls.constant_score)
        # Successive halving: every configuration on the first quarter of each half, the best
        # quarter of them (the defaults always kept) on the whole halves.
        keep = max(4, len(configs) // 4)
        stage1_n = None
        if len(configs) > keep and len(half_a) >= 4 * STAGE1_MIN:
            qa, qb = _head(half_a, len(half_a) // 4), _head(half_b, len(half_b) // 4)
            stage1 = _score_all(cls, configs, qa, qb, radius, threads, isolation)
            order = _rank(stage1, f1_tolerance, position_only, int(qb.has_marker.sum()))
            survivors = [0] + [i for i in order if i != 0][: keep - 1]
            stage1_n = len(qa) + len(qb)
        else:
            survivors = list(range(len(configs)))
        scored = _score_all(cls, [configs[i] for i in survivors], half_a, half_b, radius, threads, isolation)
        k = _rank(scored, f1_tolerance, position_only, n_pos)[0]
        ok_best = "error" not in scored[k][1]
        chosen = cls(**scored[k][0]).config if ok_best else cls().config
        defaults = cls().config
        best_options[name] = {key: chosen[key] for key in sorted(chosen) if chosen[key] != defaults[key]}
        scores[name] = {
            "method": method + (" + successive halving" if stage1_n else ""), "grid_size": grid_size,
            "evaluated": len(configs), "on_full_halves": len(survivors), "stage1_samples": stage1_n,
            "failed": sum("error" in s for _, s in scored), "seconds": round(time.perf_counter() - t0, 2),
            "default": scored[0][1], "best": scored[k][1], "best_options": best_options[name],
            "searched": {key: v for key, v in search_space(cls).items()},
        }
        if progress is not None:
            d, b = scored[0][1], scored[k][1]
            progress(f"{name}: {len(configs)} configs ({method}) in {scores[name]['seconds']:.1f}s; "
                     f"half-B F1 {_f(d.get('f1'))} -> {_f(b.get('f1'))}, RMSE {_f(d.get('rmse_px'))} -> "
                     f"{_f(b.get('rmse_px'))} px; options {json.dumps(best_options[name], sort_keys=True)}")
    doc = {
        "format": FORMAT,
        "dataset": ds.name,
        "dataset_version": str(ds.version),
        "dataset_seed": ds.seed,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "detectors": best_options,
        "search": {"budget": int(budget), "seed": int(search_seed), "tune_n": int(tune_n),
                   "half_a": [0, len(half_a)], "half_b": [len(half_a), len(half_a) + len(half_b)],
                   "split": "tune", "radius_px": float(radius), "f1_tolerance": float(f1_tolerance),
                   "objective": OBJECTIVE, "speed_only_not_searched": sorted(SPEED_ONLY), "scores": scores},
    }
    if out is not None:
        write_options(out, doc)
    return doc


def _f(x: Any) -> str:
    return "-" if x is None else f"{x:.4f}"


# ----------------------------------------------------------------------------- the options file


def write_options(path: str | Path, doc: Mapping[str, Any]) -> Path:
    from markerbench.io import atomic_write_json
    from markerbench.results import _clean

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_json(path, _clean(dict(doc)))


def load_options(source: str | Path | Mapping[str, Any]) -> dict[str, Any]:
    """Read and check an options file (or accept the doc itself)."""
    if isinstance(source, Mapping):
        doc = dict(source)
        where = "options"
    else:
        where = str(source)
        try:
            doc = json.loads(Path(source).read_text())
        except FileNotFoundError:
            raise UsageError(f"{where}: options file not found") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise UsageError(f"{where}: not a {FORMAT} file (made by `markerbench tune`)")
    if not isinstance(doc.get("detectors"), dict):
        raise UsageError(f"{where}: 'detectors' must map detector names to option dicts")
    return doc


def with_tuned(dets: list[Detector], source: str | Path | Mapping[str, Any] | None, registry: Registry,
               dataset: Dataset, tuned_only: bool = False) -> tuple[list[Detector], dict]:
    """Add (or, with ``tuned_only``, substitute) a tuned instance after each detector the file covers.

    Returns the detector list and a summary for results.json ``config.options_file``.
    Tuned instances carry ``variant = "tuned"``; the file's options override ``det.config``.
    """
    if source is None:
        return dets, {}
    doc = load_options(source)
    warnings = []
    if doc.get("dataset") != dataset.name:
        warnings.append(f"options were tuned on {doc.get('dataset')!r}, this run is on {dataset.name!r}")
    elif str(doc.get("dataset_version")) != str(dataset.version):
        warnings.append(f"options were tuned on {dataset.name} v{doc.get('dataset_version')}, "
                        f"this run uses v{dataset.version}")
    tuned_opts = doc["detectors"]
    out: list[Detector] = []
    used = []
    for det in dets:
        opts = tuned_opts.get(det.name)
        if opts is None or getattr(det, "variant", None) == TUNED:
            out.append(det)
            continue
        if not tuned_only:
            out.append(det)
        entry = registry.detector_entry(det.name)
        merged = {**det.config, **opts} if type(det) is entry.cls else dict(opts)
        t = entry.cls(**merged)
        t.variant = TUNED  # type: ignore[attr-defined]
        t.tuned_options = dict(opts)  # type: ignore[attr-defined]
        out.append(t)
        used.append(det.name)
    missing = sorted(set(tuned_opts) - set(used))
    summary = {"path": None if isinstance(source, Mapping) else str(source), "dataset": doc.get("dataset"),
               "dataset_version": doc.get("dataset_version"), "tuned": used, "not_in_run": missing,
               "tuned_only": bool(tuned_only), "search": {k: v for k, v in (doc.get("search") or {}).items()
                                                            if k != "scores"},
               "warnings": warnings}
    return out, summary
