"""The only place that calls detectors: streams a dataset through each one.

Per detector: (1) a pass over the ``tune`` split picks the F1-maximising threshold,
(2) a pass over the requested split scores it at that threshold, chunk by chunk, with
the top candidate per sample cached to disk, (3) a separate timing pass. A detector
that raises or returns garbage becomes a failed row and the run goes on.

By default the passes run in the detector's own worker process (isolation.py): the
worker writes the predictions cache and the scoring stays here, reading it back in the
same chunks, so the metrics are those of an in-process run, bit for bit. A detector
that hangs, leaks, panics, exits or crashes there fails only its row.
"""

from __future__ import annotations

import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detections, Detector, InvalidDetections, chunks_for, validate_detections
from markerbench.errors import DatasetError, DetectorError
from markerbench.scoring import table
from markerbench.scoring.metrics import DEFAULT_RADIUS_PX, PatchPredictions
from markerbench.scoring.score import score_patch
from markerbench.scoring.uncertainty import CacheReader
from markerbench.running.isolation import (TIMING_POLL_S, Isolation, Worker, WorkerFailure, WorkerPool,
                                           describe_exception, in_worker, remove_temporaries, report_progress,
                                           worker_detector)
from markerbench.running.peak import peak_gflops, peak_how
from markerbench.running.predictions import PredictionWriter, cache_name, from_records, to_records
from markerbench.running.sample_files import read_samples
from markerbench.running.timing import Throughput
from markerbench.running.variants import row_key, variant_fields


@dataclass
class RunSettings:
    """How a run is carried out (what ``markerbench run`` options set)."""

    split: str = "test"
    n: int = 4000
    tune_n: int = 2000
    radius: float = DEFAULT_RADIUS_PX
    fps: bool = True
    timing_n: int = 512
    repeats: int = 5
    batch_size: int = 256
    chunk_size: int = 1000
    threads: int | None = None
    timing: str = "interleaved"  # patch runs: "interleaved" rounds or "sequential" (throughput.py)
    baseline: str | None = None  # the detector interleaved fps ratios are taken against
    #: Where detector code runs when a caller passes no WorkerPool (isolation.py).
    isolation: Isolation = Isolation()


ProgressFactory = Callable[[int, str], Any]


def _no_progress(total: int, desc: str) -> Any:
    class _Null:
        def update(self, k: int) -> None: ...
        def close(self) -> None: ...
    return _Null()


def oracle_hints(chunk: Chunk) -> np.ndarray:
    """Seeds for oracle detectors: the rounded true centre, or the image centre for negatives."""
    hints = np.empty((len(chunk), 2))
    for i, pts in enumerate(chunk.points):
        if len(pts):
            hints[i] = np.rint(pts[0])
        else:
            h, w = chunk.images[i].shape[:2]
            hints[i] = np.rint([(w - 1) / 2.0, (h - 1) / 2.0])
    return hints


def call_detector(det: Detector, images: Any, hints: np.ndarray | None = None) -> list[Detections]:
    """Run a batch through ``det`` and check what comes back."""
    try:
        if det.oracle:
            out = det.detect_batch_with_hints(images, hints)  # type: ignore[attr-defined]
        else:
            out = det.detect_batch(images)
    except InvalidDetections as exc:  # built inside the detector: say whose
        raise DetectorError(f"{det.name} built invalid Detections: {exc}") from exc
    if not isinstance(out, (list, tuple)) or len(out) != len(images):
        got = len(out) if isinstance(out, (list, tuple)) else type(out).__name__
        raise DetectorError(f"{det.name}.detect_batch returned {got} results for {len(images)} images")
    return [validate_detections(det.name, d) for d in out]


def own_copy(images: Any) -> Any:
    """The detector's own copy of ``images`` (an array, or a list of arrays): one that writes into
    its input must change nothing another detector, or a later call, sees."""
    if isinstance(images, np.ndarray):
        return images.copy()
    return [np.array(im, copy=True) for im in images]


def patch_predictions(det: Detector, chunk: Chunk) -> PatchPredictions:
    """Top-scoring candidate per sample of a patch chunk, beside the truth."""
    hints = oracle_hints(chunk) if det.oracle else None
    dets = call_detector(det, own_copy(chunk.images), hints)
    n = len(chunk)
    has_gt = chunk.has_marker
    gt = np.full((n, 2), np.nan)
    for i, pts in enumerate(chunk.points):
        if len(pts):
            gt[i] = pts[0]
    has_pred = np.zeros(n, dtype=bool)
    xy = np.full((n, 2), np.nan)
    score = np.full(n, -np.inf)
    for i, d in enumerate(dets):
        if len(d):
            k = int(np.argmax(d.score))
            has_pred[i], xy[i], score[i] = True, d.xy[k], d.score[k]
    return PatchPredictions(has_gt, gt, has_pred, xy, score)


#: Where predictions come from instead of calling the detector in-process:
#: ``source(split, n)`` yields ``(index, PatchPredictions)`` per chunk, in order
#: (``markerbench.executors.ShardSource`` computes them as shards on an executor).
PredictionSource = Callable[[str, int], Iterator[tuple[np.ndarray, PatchPredictions]]]


def stream_predictions(det: Detector, dataset: Dataset, split: str, n: int, settings: RunSettings,
                       cache: Path | None, progress: ProgressFactory,
                       source: PredictionSource | None = None) -> Iterator[PatchPredictions]:
    """Yield per-chunk predictions, writing them to ``cache`` as they go."""
    writer = PredictionWriter(cache, n) if cache is not None else None
    bar = progress(n, f"{det.name} {split}")

    def in_process() -> Iterator[tuple[np.ndarray, PatchPredictions]]:
        for chunk in chunks_for(det, dataset, split, n, settings.chunk_size):
            yield chunk.index, patch_predictions(det, chunk)

    try:
        for index, pred in (in_process() if source is None else source(split, n)):
            if writer is not None:
                writer.write(to_records(index, pred))
            bar.update(len(index))
            yield pred
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        bar.close()
    if writer is not None:
        writer.close()


def _patch_pass_task(dataset: Dataset, split: str, n: int, chunk_size: int, cache: Path,
                     samples: Path | None = None) -> list[int]:
    """In the worker: one split through its detector into the cache ``cache``; the chunk lengths.

    ``samples``: the split as the supervisor generated it once for every worker (else generated here)."""
    det = worker_detector()
    writer = PredictionWriter(cache, n)
    lengths = []
    source = read_samples(samples) if samples is not None else chunks_for(det, dataset, split, n, chunk_size)
    try:
        for chunk in source:
            writer.write(to_records(chunk.index, patch_predictions(det, chunk)))
            lengths.append(len(chunk))
            report_progress(len(chunk))
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return lengths


def read_in_chunks(path: Path, lengths: list[int]) -> Iterator[PatchPredictions]:
    """A cache read back in the chunks it was written in (so scoring sums in the same order).

    Plain reads, not a memory map: every mapped page would stay resident, and memory must
    not grow with the split's length."""
    reader = CacheReader(path)
    start = 0
    for k in lengths:
        yield from_records(reader.read(start, start + k))
        start += k


def worker_predictions(worker: Worker, pool: WorkerPool, det: Detector, dataset: Dataset, split: str, n: int,
                       settings: RunSettings, cache: Path | None, progress: ProgressFactory) -> Iterator[PatchPredictions]:
    """``stream_predictions`` with the detector in ``worker``: it writes the cache, this process reads it."""
    path = cache if cache is not None else pool.scratch_file(det, cache_name(det.name, dataset.name, split))
    # A detector that takes other pixels (16-bit input) reads the dataset itself.
    as_is = not (getattr(det, "input_bit_depth", 8) == 16 and 16 in getattr(dataset, "input_bit_depths", (8,)))
    samples = pool.samples_file(dataset, split, n, settings.chunk_size) if as_is else None
    bar = progress(n, f"{det.name} {split}")
    try:
        lengths = worker.call(_patch_pass_task, dataset, split, n, settings.chunk_size, path, samples,
                              budget=pool.isolation.budget(samples=n), what=f"{split} pass ({n} samples)",
                              progress=bar.update)
    except BaseException:
        remove_temporaries(path)  # a killed worker cannot clean up after itself
        raise
    finally:
        bar.close()
    return _read_then_remove(path, lengths, remove=cache is None)


def _read_then_remove(path: Path, lengths: list[int], remove: bool) -> Iterator[PatchPredictions]:
    """Stream the worker's cache chunk by chunk (never the whole split in memory); a scratch file goes after."""
    try:
        yield from read_in_chunks(path, lengths)
    finally:
        if remove:
            path.unlink(missing_ok=True)


def timed_calls(det: Detector, images: Any, hints: np.ndarray | None,
                batch_size: int) -> tuple[Callable[[], None], Callable[[], None]]:
    """The two timed workloads on ``images``: one ``detect`` per image, and batches."""
    if det.oracle:
        def single() -> None:
            for im, h in zip(images, hints):
                det.detect_with_hint(im, h)  # type: ignore[attr-defined]
    else:
        def single() -> None:
            for im in images:
                det.detect(im)

    def batched() -> None:
        for start in range(0, len(images), batch_size):
            call_detector(det, images[start : start + batch_size],
                          None if hints is None else hints[start : start + batch_size])

    return single, batched


def measure_fresh(det: Detector, images: Any, hints: np.ndarray | None, bs: int, which: int,
                  repeats: int) -> Throughput:
    """``timing.measure`` of workload ``which`` (0: single calls, 1: batches), each call on a fresh
    copy of ``images`` made outside the timed region: one warm-up, then the median of ``repeats``."""
    rates = []
    for k in range(1 + max(1, repeats)):
        fn = timed_calls(det, own_copy(images), hints, bs)[which]
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        if k:  # the first call is the warm-up
            rates.append(len(images) / dt if dt > 0 else float("inf"))
    q1, med, q3 = np.percentile(rates, [25, 50, 75])
    return Throughput(float(med), float(q3 - q1), len(rates), len(images))


def timing_pass(det: Detector, dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """fps_single through detect(), fps_batch through detect_batch(), on test images."""
    chunk = next(dataset.iter_chunks(settings.split, settings.timing_n, settings.timing_n))
    images = chunk.images
    hints = oracle_hints(chunk) if det.oracle else None
    bs = int(getattr(det, "batch_size", None) or settings.batch_size)
    one = measure_fresh(det, images, hints, bs, 0, settings.repeats)
    many = measure_fresh(det, images, hints, bs, 1, settings.repeats)
    return {"fps_single": one.median, "fps_single_iqr": one.iqr, "fps_batch": many.median,
            "fps_batch_iqr": many.iqr, "batch_size": bs, "timing_images": len(images), "timing_repeats": one.repeats,
            "timing_where": timing_where()}


def _timing_pass_task(dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """In the worker: :func:`timing_pass` of its detector."""
    return timing_pass(worker_detector(), dataset, settings)


def worker_timing(worker: Worker, pool: WorkerPool, task: Callable[..., dict[str, Any]], dataset: Dataset,
                  settings: RunSettings, frames: int = 0) -> dict[str, Any]:
    """A sequential timing pass (``task``: runner's or frame_runner's) in ``worker``, under its budget."""
    images = 2 * (1 + max(1, settings.repeats)) * (frames or settings.timing_n)
    budget = pool.isolation.budget(frames=images) if frames else pool.isolation.budget(samples=images)
    return worker.call(task, dataset, settings, budget=budget, what="timing pass", poll_s=TIMING_POLL_S)


_HOST = socket.gethostname()
#: Where a run's timing passes run: on the host of the ``markerbench`` command, by the command
#: itself (never on an executor's workers), so every FPS figure of a run comes from one place;
#: each row's ``timing_where`` says which process (see :func:`timing_where`).
TIMING_WHERE = f"on {_HOST}, by the markerbench command (each detector in its worker process, or in-process)"


#: ``timing_where`` of a row timed in its detector's worker process, or in the command's own.
WORKER_WHERE = f"in a worker process on {_HOST}"
IN_PROCESS_WHERE = f"in-process on {_HOST}"


def timing_where() -> str:
    """The ``timing_where`` of a row timed in this process: a detector's worker, or the command itself."""
    return WORKER_WHERE if in_worker() else IN_PROCESS_WHERE


def add_timing(row: dict[str, Any], det: Detector, dataset: Dataset, settings: RunSettings,
               workers: WorkerPool | None = None) -> None:
    """Run the timing pass for an ok row (a separate phase); a failure makes it a failed row.

    With ``workers`` the pass runs in the detector's worker process."""
    if row["status"] != "ok":
        return
    try:
        worker = workers.worker(det, settings.threads, dataset) if workers is not None else None
        if worker is None:
            row.update(timing_pass(det, dataset, settings))
        else:
            row.update(worker_timing(worker, workers, _timing_pass_task, dataset, settings))
    except (KeyboardInterrupt, DatasetError):
        raise
    except BaseException as exc:  # SystemExit and panics too: a failed row, never a dead run
        fail_row(row, exc)
        if workers is not None:
            workers.release(det)


def fail_row(row: dict[str, Any], exc: BaseException) -> None:
    """Turn ``row`` into a failed row carrying ``exc``'s message and traceback (the worker's, if it
    failed in a worker process)."""
    for k in (*METRIC_KEYS, *table.names()):
        if k in METRIC_KEYS or k in row:
            row[k] = None
    row["status"] = "failed"
    row["error"] = describe_exception(exc)
    remote = exc.traceback_text if isinstance(exc, WorkerFailure) else None
    row["traceback"] = remote if remote is not None else traceback.format_exc(limit=8)


#: ``status`` of a row whose work a Ctrl-C cut short (``markerbench run`` then exits 130).
INTERRUPTED = "interrupted"


def interrupt_row(row: dict[str, Any], what: str, keep_metrics: bool = False) -> None:
    """Mark ``row`` interrupted: ``what`` was not done. ``keep_metrics``: its accuracy pass had finished
    (only its timing is missing), so the accuracy figures stay; otherwise every metric is None."""
    if not keep_metrics:
        for k in (*METRIC_KEYS, *table.names()):
            if k in METRIC_KEYS or k in row:
                row[k] = None
    else:
        for k in ("fps_single", "fps_batch"):
            row[k] = None
    row["status"] = INTERRUPTED
    row["error"] = f"interrupted (Ctrl-C) {what}"


METRIC_KEYS = (*table.names(design=True), "threshold", "fps_single", "fps_batch")


def keep_finished(rows: list[dict[str, Any]], errors: dict[str, np.ndarray], dets: list[Detector],
                  plugins: list[dict[str, str]], dataset: Dataset, settings: RunSettings, timed: bool) -> None:
    """After Ctrl-C: a row for every detector, the finished ones as they are, the rest "interrupted".

    ``rows`` holds the rows of the detectors whose passes finished (in ``dets`` order); the
    next detector was stopped during its accuracy passes and the later ones never started.
    ``timed``: a timing phase was to follow, so finished rows without timing are interrupted
    too, with their accuracy figures kept.
    """
    if timed:
        for row in rows:
            if row["status"] == "ok" and "timing_protocol" not in row:
                interrupt_row(row, "before its timing pass", keep_metrics=True)
    for i, (det, plugin) in enumerate(zip(dets[len(rows):], plugins[len(rows):])):
        row = base_row(det, plugin, dataset, settings)
        if getattr(dataset, "mode", "patch") == "frame":
            row["mode"] = "frame"
        interrupt_row(row, "during its accuracy pass" if i == 0 else "before it started")
        rows.append(row)
        errors[f"{row_key(row)}|{dataset.name}"] = np.zeros(0)


def effective_gflops(det: Detector, row: dict[str, Any]) -> dict[str, Any]:
    """2 x multiply-adds x images/s for networks that declare their MACs (``macs_per_image``),
    and its share of the machine's measured fp32 peak for the row's threads (see peak.py)."""
    macs = getattr(det, "macs_per_image", None)
    rates = [r for r in (row.get("fps_single"), row.get("fps_batch")) if r]
    if not macs or not rates:
        return {}
    g = 2.0 * macs * max(rates) / 1e9
    out: dict[str, Any] = {"macs_per_image": int(macs), "gflops_effective": g}
    peak = peak_gflops(row.get("threads"))
    if peak:
        out.update({"peak_fraction": g / peak, "peak_gflops": peak, "peak_how": peak_how()})
    return out


def base_row(det: Detector, plugin: dict[str, str], dataset: Dataset, settings: RunSettings,
             where: str = "in-process") -> dict[str, Any]:
    """A results row before any metric: who, on what, how (metrics None, status ok)."""
    row: dict[str, Any] = {"detector": det.name, "dataset": dataset.name, "split": settings.split}
    row.update(variant_fields(det))  # "variant", "display_name": tuned rows sit beside their defaults
    row.update({k: None for k in METRIC_KEYS})
    row.update({"status": "ok", "error": None, "plugin": plugin["name"], "plugin_version": plugin["version"],
                "description": det.description, "options": dict(det.config), "oracle": bool(det.oracle),
                "constant_score": bool(det.constant_score), "raw_input": bool(det.raw_input),
                "paper_row": det.paper_row, "paper_difference": det.paper_difference,
                "default_baseline": bool(det.default_baseline),
                "threads": settings.threads, "radius_px": settings.radius, "tune_n": settings.tune_n,
                "accuracy_where": where})
    return row


def evaluate(det: Detector, plugin: dict[str, str], dataset: Dataset, settings: RunSettings,
             pred_dir: Path | None, progress: ProgressFactory = _no_progress,
             source: PredictionSource | None = None,
             workers: WorkerPool | None = None) -> tuple[dict[str, Any], np.ndarray]:
    """One results row (DESIGN schema plus extras) and a sample of true-positive errors.

    With ``source`` the predictions come from it (an executor's shards) instead of calling
    ``det`` here; thresholds and metrics are computed here in the same way either way.
    Otherwise the passes run in ``det``'s worker process of ``workers`` (kept there for a
    later timing phase; without ``workers``, one made from ``settings.isolation`` for this
    call), or in this process when isolation is off. Ctrl-C propagates (the caller keeps the
    rows finished so far).
    """
    pool = workers if workers is not None else WorkerPool(settings.isolation)
    row = base_row(det, plugin, dataset, settings, getattr(source, "where", "in-process"))
    errors = np.zeros(0)
    try:
        det.set_threads(settings.threads)
        worker = pool.worker(det, settings.threads, dataset) if source is None else None
        if source is None:
            row["accuracy_where"] = pool.where(det)

        def predictions(split: str, n: int, cache: Path | None) -> Any:
            if worker is None:
                return stream_predictions(det, dataset, split, n, settings, cache, progress, source)
            return worker_predictions(worker, pool, det, dataset, split, n, settings, cache, progress)

        if det.constant_score:
            row["note"] = "position-only: scored on positives only; no marker/no-marker decision"
            tune = None
        else:
            tune_cache = pred_dir / cache_name(row_key(row), dataset.name, "tune") if pred_dir else None
            tune = list(predictions("tune", settings.tune_n, tune_cache))
        cache = pred_dir / cache_name(row_key(row), dataset.name, settings.split) if pred_dir else None
        test = predictions(settings.split, settings.n, cache)
        scored = score_patch(tune, test, settings.radius, position_only=det.constant_score)
        row.update(scored.row_fields())
        errors = scored.errors_sample()
        if settings.fps:
            if worker is None:
                row.update(timing_pass(det, dataset, settings))
            else:
                row.update(worker_timing(worker, pool, _timing_pass_task, dataset, settings))
            row.update(effective_gflops(det, row))
    except DatasetError:
        raise  # unreadable data is no detector's fault: every row would fail alike, so the run stops
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a misbehaving detector (SystemExit and panics too) is a failed row
        fail_row(row, exc)
        errors = np.zeros(0)
        pool.release(det)  # a worker that failed is never reused
    finally:
        if workers is None:
            pool.close()
    return row, errors
