"""The Python API that the CLI, notebooks and scripts share."""

from __future__ import annotations

import datetime as _dt
import math
import sys
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench import __version__, environment
from markerbench.dataset import Dataset
from markerbench.detector import Detector
from markerbench.errors import UsageError
from markerbench.scoring.metrics import DEFAULT_RADIUS_PX
from markerbench.scoring.score import score_frames, score_patch
from markerbench.plugins import PluginWarning, Registry, get_registry
from markerbench.io import RunFolder, aborts_unfinished_folders
from markerbench.running.predictions import (cache_name, cache_path, check_cache, frame_cache_name, read_chunks,
                                             read_frame_cache, seal_caches)
from markerbench.scoring import fairness
from markerbench.results import SCHEMA, Results, kept_entries, new_run_id, present
from markerbench.workflows.tuning import with_tuned
from markerbench.running.variants import row_key
from markerbench.running.frame_runner import evaluate_frames
from markerbench.running.isolation import DEFAULT_MEMORY_LIMIT_MIB, Isolation, WorkerPool
from markerbench.running.runner import TIMING_WHERE, RunSettings, evaluate, keep_finished
from markerbench.running.throughput import DEFAULT_ROUNDS, TIMING_MODES, WORKLOAD_NOTE, choose_baseline, time_rows

DEFAULT_DATASET = "synthetic-easy"
DEFAULT_N = 32000
DEFAULT_TUNE_N = 4000
# Frame datasets: whole images with many markers each, so far fewer samples.
DEFAULT_FRAME_N = 200
DEFAULT_FRAME_TUNE_N = 50
DEFAULT_REPEATS = 5  # sequential timing (and frame datasets): repeats after one warm-up


def _dataset_defaults(cls: type[Detector], defaults: Mapping[str, Mapping[str, Any]] | None) -> dict[str, Any]:
    import fnmatch

    out: dict[str, Any] = {}
    for pattern, opts in (defaults or {}).items():
        if fnmatch.fnmatchcase(cls.name, pattern):
            out.update({k: v for k, v in opts.items() if k in cls.options})
    return out


def _shape_ok(needs: tuple[int, int] | None, has: tuple[int, int] | None) -> bool:
    return needs is None or has is None or tuple(needs) == tuple(has)


def resolve_detectors(spec: str | Sequence[str | Detector] | None, registry: Registry, mode: str,
                      options: Mapping[str, Mapping[str, Any]] | None = None,
                      raw_input: bool = False, image_shape: tuple[int, int] | None = None,
                      defaults: Mapping[str, Mapping[str, Any]] | None = None) -> list[Detector]:
    """Detector instances for a spec: None/'all', 'a,b', or a list of names or instances.

    'all' means every detector for the dataset's mode, input kind (grey or raw Bayer) and
    image size (fixed-size patch models only where the size matches). ``defaults``: the
    dataset's recommended options per detector name pattern (its board or dictionary,
    ``Dataset.detector_options``); the user's ``options`` win, and a default a detector
    does not declare is skipped.
    """
    options = dict(options or {})
    if spec is None or spec == "all" or spec == ["all"]:
        names: list[str | Detector] = [n for n in sorted(registry.detectors)
                                       if mode in registry.detectors[n].cls.modes
                                       and registry.detectors[n].cls.raw_input == raw_input
                                       and _shape_ok(registry.detectors[n].cls.input_shape, image_shape)]
    elif isinstance(spec, str):
        names = [s.strip() for s in spec.split(",") if s.strip()]
    else:
        names = list(spec)
    if not names:
        raise UsageError("no detectors selected")
    out: list[Detector] = []
    for item in names:
        if isinstance(item, Detector):
            out.append(item)
            continue
        entry = registry.detector_entry(item)
        if mode not in entry.cls.modes:
            raise UsageError(f"detector {item!r} does not support {mode} mode (it supports {sorted(entry.cls.modes)})")
        if not _shape_ok(entry.cls.input_shape, image_shape):
            raise UsageError(f"detector {item!r} takes {entry.cls.input_shape[0]}x{entry.cls.input_shape[1]} images; "
                             f"the dataset's are {image_shape[0]}x{image_shape[1]}")
        out.append(entry.cls(**{**_dataset_defaults(entry.cls, defaults), **options.pop(item, {})}))
    if options:
        raise UsageError(f"options given for detectors not in the run: {', '.join(sorted(options))}")
    return out


def protocol_notes(settings: RunSettings, dataset_name: str, mode: str = "patch") -> dict[str, str]:
    """The protocol block of every report, generated from the run's settings."""
    if mode == "frame":
        from markerbench.running.frame_runner import FRAME_TIMING_N

        return {
            "matching_radius_px": settings.radius,
            "matching": ("per frame, detections in descending score order each take the nearest unmatched true "
                         "point within the radius; by id where both the truth and the detector carry ids"),
            "threshold_rule": (f"per detector, the score threshold maximising F1 over every detection of the first "
                               f"{settings.tune_n} tune frames, applied unchanged on {settings.split}"),
            "ap_definition": "area under the precision envelope over all score thresholds (all-point interpolation)",
            "rmse_definition": ("rmse_px over matched detections at the threshold (Euclidean); rmse_axis_px = "
                                "rmse_px/sqrt(2)"),
            "accuracy_definition": "not defined in frame mode (no per-image marker/no-marker decision)",
            "coordinate_convention": "(x, y) px, x right, y down, origin at the centre of the top-left pixel",
            "timing": (f"separate pass after accuracy: {min(settings.timing_n, FRAME_TIMING_N)} test frames at their "
                       f"own resolution, 1 warm-up, median of {settings.repeats} repeats; frames/s"),
        }
    return {
        "matching_radius_px": settings.radius,
        "threshold_rule": (f"per detector, the score threshold maximising F1 on the first {settings.tune_n} samples "
                           "of the tune split (halfway to the next lower score), applied unchanged on "
                           f"{settings.split}"),
        "rmse_definition": ("rmse_px = sqrt(mean(dx^2+dy^2)) over true positives (Euclidean); rmse_axis_px = "
                            "sqrt(mean over both axes of d^2) = rmse_px/sqrt(2), the paper's Table I RMSE"),
        "accuracy_definition": ("patch mode: top candidate only; a positive called positive but farther than the "
                                "radius is a false positive and a miss, and counts wrong for accuracy"),
        "coordinate_convention": "(x, y) px, x right, y down, origin at the centre of the top-left pixel",
        "negatives": ("half of each split: random crops of real photos without markers plus constant images "
                      f"({dataset_name} manifest in datasets/)"),
        "timing": _patch_timing_note(settings),
        "oracle": ("rows flagged oracle are seeded with the rounded true position (the paper's cornerSubPix "
                   "protocol; negatives seeded at the patch centre) and are not fair detectors"),
    }


def _patch_timing_note(settings: RunSettings) -> str:
    calls = ("fps_single calls detect() one image at a time, fps_batch detect_batch() in batches; threads as "
             "recorded")
    if not settings.fps:
        return "no timing pass (--no-fps)"
    if settings.timing == "sequential":
        return (f"separate pass after accuracy, one detector after another: {settings.timing_n} test images, "
                f"1 warm-up, median of {settings.repeats} repeats; {calls}")
    return (f"separate pass after every accuracy pass, interleaved: {settings.repeats} rounds, each timing every "
            f"detector once back to back on the same {settings.timing_n} test images after one warm-up ({WORKLOAD_NOTE}); "
            f"fps_single/fps_batch are medians over rounds, fps_single_ratio/fps_batch_ratio the median over rounds "
            f"of the ratio to {settings.baseline} timed in the same round; {calls}")


def _progress_factory(enabled: bool | None):
    if enabled is False:
        from markerbench.running.runner import _no_progress

        return _no_progress
    from tqdm.auto import tqdm

    def make(total: int, desc: str):
        return tqdm(total=total, desc=desc, unit="img", leave=False, file=sys.stderr,
                    disable=None if enabled is None else not enabled)

    return make


@aborts_unfinished_folders  # a run that raises drops its staging folder and frees the lock
def run(detectors: str | Sequence[str | Detector] | None = None, dataset: str = DEFAULT_DATASET, split: str = "test",
        n: int | None = None, tune_n: int | None = None, seed: int | None = None, out: str | Path | None = None,
        threads: int | None = None, fps: bool = True, radius: float = DEFAULT_RADIUS_PX,
        options: Mapping[str, Mapping[str, Any]] | None = None, progress: bool | None = None,
        timing_n: int = 512, repeats: int | None = None, chunk_size: int = 1000, registry: Registry | None = None,
        command: str | None = None, executor: Any = None, address: str | None = None,
        options_file: str | Path | Mapping[str, Any] | None = None, tuned_only: bool = False,
        bootstrap: int = 1000, bootstrap_seed: int = 0,
        dataset_options: Mapping[str, Any] | None = None, timing: str = "interleaved",
        baseline: str | None = None, in_process: bool = False, time_limit: float | None = None,
        memory_limit: int | None = DEFAULT_MEMORY_LIMIT_MIB, all_figures: bool = True) -> Results:
    """Run detectors on a dataset split and return the results (written to ``out`` if given).

    Args:
        detectors: None or "all" (every detector for the dataset's mode), "a,b", or a list
            of names / Detector instances.
        dataset: a registered dataset name (or ``folder:PATH`` / ``video:PATH``).
        n: samples of ``split`` (patch datasets: half positives; default 32,000; frame
            datasets: frames, default 200, at most the split's size for fixed datasets).
        tune_n: samples of the tune split used to choose each threshold (4,000; frames: 50).
        seed: dataset seed (None = the standard seed). threads: thread budget given to
            OpenCV and the detectors. fps: run the timing pass. options: per-detector
            keyword options, ``{"harris": {"k": 0.05}}``.
        executor: where the accuracy passes run: None/"local" (in-process), "dask" (with
            ``address`` HOST:PORT, else a LocalCluster), or a ``markerbench.executors.Executor``.
            The numbers are the same either way; timing passes always run in this process.
        options_file: a ``markerbench tune`` options file (or its content): each covered
            detector also runs as a "tuned" variant (``tuned_only``: instead of its default).
        bootstrap: resamples for the confidence intervals and paired comparisons (0: none;
            needs ``out``), seeded by ``bootstrap_seed``.
        dataset_options: keyword options of the dataset, e.g. ``{"strict": True}`` or
            ``{"tune_on_test": True, "origin": "corner"}`` for ``folder:PATH``.
        timing: patch datasets: "interleaved" (default; every detector timed once per round,
            back to back, and ``fps_*_ratio`` the median over rounds of its ratio to
            ``baseline`` in the same round: throughput.py) or "sequential" (one detector
            after another). Frame datasets are timed sequentially.
        baseline: the detector those ratios are taken against (default: corner-subpix when
            it runs, else the first detector).
        repeats: interleaved rounds (default 11) or sequential repeats (default 5).
        in_process: run the detectors in this process (debugging). By default each detector
            runs in its own worker process, where hanging, leaking, raising anything (a panic,
            SystemExit), exiting or crashing fails only its row.
        time_limit: seconds one pass of one detector may take (None: 120 s + 20 ms per sample,
            5 s per frame); memory_limit: MiB of resident memory its worker may use (None: no cap).
        all_figures: draw every figure (False: the report's tables and its cheap summary plots
            only, for runs read through a summary such as the robustness points; the
            localisation-recall curves, error-vs-variable figures, bias maps and failure
            galleries then come later from ``rescore(out, all_figures=True)``).

    Ctrl-C stops the detector that is running; the rows finished so far are kept (and written),
    the others have status "interrupted" (``markerbench run`` then exits 130).
    """
    registry = registry or get_registry()
    for name, value in (("n", n), ("tune_n", tune_n), ("timing_n", timing_n), ("repeats", repeats),
                        ("chunk_size", chunk_size)):
        if value is None and name in ("n", "tune_n", "repeats"):
            continue
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise UsageError(f"{name} must be a positive integer, got {value!r}")
    if threads is not None and threads < 1:
        raise UsageError(f"threads must be >= 1, got {threads}")
    if not (radius > 0 and math.isfinite(radius)):
        raise UsageError(f"radius must be a positive number of pixels, got {radius}")
    if timing not in TIMING_MODES:
        raise UsageError(f"timing must be one of {', '.join(TIMING_MODES)}, got {timing!r}")
    ds = registry.build_dataset(dataset, seed=seed, **dict(dataset_options or {}))
    ds.check_split(split)
    if split == "tune":
        raise UsageError("evaluating on the tune split would choose and test thresholds on the same data")
    n, tune_n = default_sizes(ds, split, n, tune_n)
    dataset_defaults = ds.detector_options()
    dets = resolve_detectors(detectors, registry, ds.mode, options, raw_input=bool(ds.raw_input),
                             image_shape=ds.image_shape, defaults=dataset_defaults)
    dets, tuned_info = with_tuned(dets, options_file, registry, ds, tuned_only)
    for message in registry.clash_warnings(detectors=[d.name for d in dets], datasets=[ds.name]):
        warnings.warn(message, PluginWarning, stacklevel=2)
    if ds.mode == "frame":
        timing = "sequential"  # frame detectors: timed one after another (frame_runner.py)
        baseline = None
    else:
        baseline = choose_baseline(dets, baseline) if timing == "interleaved" else None
        if not fps:
            baseline = None  # nothing is timed, so no ratio has a baseline
    if repeats is None:
        repeats = DEFAULT_ROUNDS if timing == "interleaved" else DEFAULT_REPEATS
    # Written into a fresh staging folder beside ``out`` and swapped in when complete (io.RunFolder):
    # never a mix of two runs, nothing stale, one run per folder at a time.
    folder = RunFolder(out) if out is not None else None
    import cv2

    if threads is not None:
        cv2.setNumThreads(int(threads))
    # Detectors get the effective budget (OpenCV's default is one thread per core), so
    # every row records the thread count it was measured with.
    settings = RunSettings(split=split, n=int(n), tune_n=int(tune_n), radius=float(radius), fps=fps,
                           timing_n=int(timing_n), repeats=int(repeats), chunk_size=int(chunk_size),
                           threads=int(threads) if threads is not None else cv2.getNumThreads(),
                           timing=timing, baseline=baseline)
    # Patch rows are timed together once every accuracy pass is done (throughput.time_rows);
    # frame rows keep their pass inside evaluate_frames.
    accuracy = replace(settings, fps=settings.fps and ds.mode == "frame")
    # Without ``out`` the predictions still go to a scratch folder, so intervals, comparisons and the
    # coverage fields are the same whether or not the run is written.
    scratch = tempfile.TemporaryDirectory(prefix="markerbench-run-") if folder is None else None
    work_dir = folder.path if folder is not None else Path(scratch.name)
    pred_dir = work_dir / "predictions"
    make_bar = _progress_factory(progress)
    from markerbench.running.executors import make_executor, run_sharded

    ex = make_executor(executor, address)
    isolation = Isolation(enabled=not in_process, time_limit=time_limit, memory_limit=memory_limit)
    # Instances the caller built travel pickled (their state may be more than their options);
    # the ones built here from names are rebuilt in their workers from class and options.
    handed_in = [d for d in detectors if isinstance(d, Detector)] if isinstance(detectors, (list, tuple)) else []
    pool = WorkerPool(isolation, pickled=handed_in)
    timed_here = settings.fps and ds.mode == "patch"  # frame rows are timed inside evaluate_frames
    rows: list[dict[str, Any]] = []
    errors: dict[str, np.ndarray] = {}
    try:
        try:
            if ex.name == "local":
                for det in dets:
                    if ds.mode == "frame":
                        row, err = evaluate_frames(det, _plugin_of(registry, det), ds, accuracy, make_bar, pred_dir,
                                                   workers=pool)
                    else:
                        row, err = evaluate(det, _plugin_of(registry, det), ds, accuracy, pred_dir, make_bar,
                                            workers=pool)
                    rows.append(row)
                    errors[f"{row_key(row)}|{ds.name}"] = err
                    if not timed_here:
                        pool.release(det)  # no timing phase follows: its worker is done
            elif ds.mode == "frame":
                raise UsageError(f"dataset {ds.name!r} is a frame-mode dataset; executors shard patch datasets only "
                                 "(run it locally)")
            else:
                rows, errors = run_sharded(ex, dets, [_plugin_of(registry, det) for det in dets], ds, accuracy,
                                           pred_dir, make_bar)
            if timed_here:
                time_rows(dets, rows, ds, settings, make_bar, workers=pool)
        except KeyboardInterrupt:
            # Ctrl-C: the current worker is already stopped; keep what is complete and write it.
            keep_finished(rows, errors, dets, [_plugin_of(registry, d) for d in dets], ds, settings, timed_here)
            print("markerbench: interrupted; writing the rows finished so far", file=sys.stderr)
        where = isolation.describe() if pool.enabled and ex.name == "local" else ex.describe()
    finally:
        pool.close()
        if ex is not executor:
            ex.close()
    # Every cache now on disk is this run's: stamp them with its id, so `markerbench report`
    # can tell them from caches of any other run.
    run_id = new_run_id()
    seal_caches(pred_dir, run_id)
    doc = {
        "schema": SCHEMA,
        "run_id": run_id,
        "markerbench_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "environment": environment.collect(threads, _plugin_list(registry), registry.pm),
        "config": {"command": command, "detectors": [d.name for d in dets], "dataset": ds.name, "split": split,
                   "n": int(n), "tune_n": int(tune_n), "seed": ds.seed, "threads": threads, "fps": fps,
                   "radius_px": radius, "timing_n": timing_n, "repeats": repeats, "timing": timing,
                   "baseline_detector": baseline, "chunk_size": chunk_size,
                   "executor": ex.name, "address": address, "dataset_options": dict(dataset_options or {}),
                   "dataset_detector_options": dataset_defaults, "all_figures": bool(all_figures)},
        "datasets": [ds.describe()],
        "protocol": {**protocol_notes(settings, ds.name, ds.mode),
                     "where_measured": f"accuracy: {where}; timing: {TIMING_WHERE} (after every accuracy pass)"},
        "results": rows,
    }
    if tuned_info:
        doc["config"]["options_file"] = tuned_info
    if ds.mode == "frame":
        # Intervals and paired comparisons with frames as the resampling unit (scoring/frame_uncertainty.py),
        # warnings, the low-recall rule and the common-subset RMSE; the error analysis reads patch caches only.
        fairness.finish(doc, work_dir, ds, bootstrap, bootstrap_seed, analysis_samples=0,
                        progress=fairness.stderr_progress(progress))
        doc["coverage"]["note"] = "frame mode: no Cramér–Rao bound yet"
    else:
        fairness.finish(doc, work_dir, ds, bootstrap, bootstrap_seed,  # intervals, coverage, error analysis, notes
                        progress=fairness.stderr_progress(progress))
    if scratch is not None:
        scratch.cleanup()
    results = Results(doc, errors)
    if folder is not None:
        # Stored first, then presented from what was stored, then swapped in: a failure anywhere
        # leaves the previous folder as it was.
        results.save(folder.path)
        present(folder.path)
        folder.commit()
    return results


def default_sizes(ds: Dataset, split: str, n: int | None, tune_n: int | None) -> tuple[int, int]:
    """``n`` and ``tune_n`` defaulted by the dataset's mode and capped at a fixed split's size."""
    frame = ds.mode == "frame"
    n = int(n if n is not None else (DEFAULT_FRAME_N if frame else DEFAULT_N))
    tune_n = int(tune_n if tune_n is not None else (DEFAULT_FRAME_TUNE_N if frame else DEFAULT_TUNE_N))
    size, tune_size = ds.size(split), ds.size("tune")
    if size is not None:
        if size == 0:
            raise UsageError(f"dataset {ds.name!r}: the {split} split is empty")
        n = min(n, size)
    if tune_size is not None:
        if tune_size == 0:
            raise UsageError(f"dataset {ds.name!r}: the tune split is empty, so no threshold can be chosen")
        tune_n = min(tune_n, tune_size)
    return n, tune_n


def _plugin_list(registry: Registry) -> list[dict[str, str]]:
    """Each plugin distribution once (the core registers several built-in modules)."""
    seen: dict[tuple[str, str], dict[str, str]] = {}
    for p in registry.plugins:
        seen.setdefault((p.name, p.version), {"name": p.name, "version": p.version})
    return list(seen.values())


def _plugin_of(registry: Registry, det: Detector) -> dict[str, str]:
    entry = registry.detectors.get(det.name)
    if entry is not None and entry.cls is type(det):
        return {"name": entry.plugin.name, "version": entry.plugin.version}
    module = type(det).__module__.split(".")[0]
    return {"name": module, "version": str(getattr(sys.modules.get(module), "__version__", "unknown"))}


def _rescore_frames(root: Path, row: dict[str, Any], radius: float) -> np.ndarray:
    """Rescore a frame row from its (checked) cached detections and truth, both splits; returns its error sample."""
    paths = [cache_path(root / "predictions", frame_cache_name(row_key(row), row["dataset"], split))
             for split in ("tune", row["split"])]
    scored = score_frames(read_frame_cache(paths[0]), read_frame_cache(paths[1]), radius)
    row.update(scored.row_fields())
    row["radius_px"] = radius
    return scored.errors_sample()


def _row_caches(row: Mapping[str, Any], config: Mapping[str, Any]) -> list[tuple[str, int]]:
    """(cache file name, samples it must hold) for each cache an ok row is rescored from."""
    key, dataset, split = row_key(row), str(row["dataset"]), str(row["split"])
    n, tune_n = config.get("n"), row.get("tune_n") or config.get("tune_n")
    if row.get("mode") == "frame":
        return [(frame_cache_name(key, dataset, "tune"), tune_n), (frame_cache_name(key, dataset, split), n)]
    tune = [] if row.get("constant_score") else [(cache_name(key, dataset, "tune"), tune_n)]
    return tune + [(cache_name(key, dataset, split), n)]


def check_run_caches(out: Path, doc: Mapping[str, Any]) -> None:
    """Refuse (UsageError naming the file) any cache an ok row needs that is missing, damaged, truncated,
    of another run, or of another sample count than results.json says, or whose path leaves ``out``."""
    pred_dir = out / "predictions"
    if pred_dir.is_symlink() or (pred_dir.exists() and not pred_dir.is_dir()):
        raise UsageError(f"{pred_dir}: refused: not a folder inside the run folder")
    rerun = f"rerun `markerbench run` with --out {out}"
    config = doc.get("config") or {}
    for row in doc.get("results") or []:
        if row.get("status") != "ok":
            continue
        for name, n in _row_caches(row, config):
            if not isinstance(n, int):
                raise UsageError(f"{out / 'results.json'}: config has no sample count for {name}; {rerun}")
            check_cache(cache_path(pred_dir, name), doc.get("run_id"), n, rerun)


@aborts_unfinished_folders  # a rescore that raises drops its staging folder and frees the lock
def rescore(out: str | Path, radius: float | None = None, all_figures: bool = False) -> Results:
    """Recompute every metric of a run folder from its predictions cache; no detector runs.

    Timing figures are kept from the original results.json. With ``radius`` the
    matching radius (and so the thresholds) can be changed after the fact; ``all_figures``
    draws every figure of a run that drew only its summary's. Every cache is
    checked first (:func:`check_run_caches`); the folder is rewritten as a whole, through a
    staging folder that keeps predictions/ and anything else not regenerated, so a failure
    leaves it as it was.
    """
    out = Path(out)
    Results.load(out, errors=False)  # a missing or damaged results.json: one line, before any lock or staging
    if radius is not None and not (radius > 0 and math.isfinite(radius)):
        raise UsageError(f"radius must be a positive number of pixels, got {radius}")
    with RunFolder(out, carry=kept_entries) as folder:
        old = Results.load(out, errors=False)  # read again under the lock: no run can change it now
        check_run_caches(out, old.doc)  # (the folder as the user named it, for the messages)
        root = folder.path  # the staging folder: predictions/ carried over as hard links
        config = old.doc.get("config") or {}
        radius = float(radius if radius is not None else config.get("radius_px") or DEFAULT_RADIUS_PX)
        errors: dict[str, np.ndarray] = {}
        for row in old.rows:
            if row["status"] != "ok":
                continue
            if row.get("mode") == "frame":
                errors[f"{row_key(row)}|{row['dataset']}"] = _rescore_frames(root, row, radius)
                continue
            paths = [cache_path(root / "predictions", name) for name, _ in _row_caches(row, config)]
            position_only = bool(row.get("constant_score"))
            scored = score_patch(None if position_only else read_chunks(paths[0]), read_chunks(paths[-1]), radius,
                                 position_only=position_only)
            row.update(scored.row_fields())
            row["radius_px"] = radius
            errors[f"{row_key(row)}|{row['dataset']}"] = scored.errors_sample()
        old.doc.setdefault("config", {})["radius_px"] = radius
        if all_figures:
            old.doc["config"]["all_figures"] = True
        old.doc.setdefault("protocol", {})["matching_radius_px"] = radius
        old.doc.pop("error_analysis", None)  # recomputed where the dataset can be rebuilt, never kept stale
        boot = old.doc.get("bootstrap") or {}
        fairness.finish(old.doc, root, None, int(boot.get("resamples") or 0), int(boot.get("seed") or 0))
        results = Results(old.doc, errors)
        results.save(root)
        present(root)
        folder.commit()
    return results
