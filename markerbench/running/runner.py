"""The only place that calls detectors: streams a dataset through each one.

Per detector: (1) a pass over the ``tune`` split picks the F1-maximising threshold,
(2) a pass over the requested split scores it at that threshold, chunk by chunk, with
the top candidate per sample cached to disk, (3) a separate timing pass. A detector
that raises or returns garbage becomes a failed row and the run goes on.
"""

from __future__ import annotations

import socket
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detections, Detector, InvalidDetections, chunks_for, validate_detections
from markerbench.errors import DetectorError
from markerbench.scoring import table
from markerbench.scoring.metrics import DEFAULT_RADIUS_PX, PatchPredictions
from markerbench.scoring.score import score_patch
from markerbench.running.peak import peak_gflops, peak_how
from markerbench.running.predictions import PredictionWriter, cache_name, to_records
from markerbench.running.timing import measure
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


def patch_predictions(det: Detector, chunk: Chunk) -> PatchPredictions:
    """Top-scoring candidate per sample of a patch chunk, beside the truth."""
    hints = oracle_hints(chunk) if det.oracle else None
    dets = call_detector(det, chunk.images, hints)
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


def timing_pass(det: Detector, dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """fps_single through detect(), fps_batch through detect_batch(), on test images."""
    chunk = next(dataset.iter_chunks(settings.split, settings.timing_n, settings.timing_n))
    images = chunk.images
    hints = oracle_hints(chunk) if det.oracle else None
    bs = int(getattr(det, "batch_size", None) or settings.batch_size)
    single, batched = timed_calls(det, images, hints, bs)
    one = measure(single, len(images), settings.repeats)
    many = measure(batched, len(images), settings.repeats)
    return {"fps_single": one.median, "fps_single_iqr": one.iqr, "fps_batch": many.median,
            "fps_batch_iqr": many.iqr, "batch_size": bs, "timing_images": len(images), "timing_repeats": one.repeats,
            "timing_where": TIMING_WHERE}


#: Where every timing pass runs: in the process of the ``markerbench`` command, on its host
#: (never on an executor's workers), so every FPS figure of a run comes from one place.
TIMING_WHERE = f"in-process on {socket.gethostname()}"


def add_timing(row: dict[str, Any], det: Detector, dataset: Dataset, settings: RunSettings) -> None:
    """Run the timing pass for an ok row (a separate phase); a failure makes it a failed row."""
    if row["status"] != "ok":
        return
    try:
        row.update(timing_pass(det, dataset, settings))
    except Exception as exc:
        fail_row(row, exc)


def fail_row(row: dict[str, Any], exc: BaseException) -> None:
    """Turn ``row`` into a failed row carrying ``exc``'s message and traceback."""
    for k in (*METRIC_KEYS, *table.names()):
        if k in METRIC_KEYS or k in row:
            row[k] = None
    row["status"] = "failed"
    row["error"] = f"{type(exc).__name__}: {exc}"
    row["traceback"] = traceback.format_exc(limit=8)


METRIC_KEYS = (*table.names(design=True), "threshold", "fps_single", "fps_batch")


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
             source: PredictionSource | None = None) -> tuple[dict[str, Any], np.ndarray]:
    """One results row (DESIGN schema plus extras) and a sample of true-positive errors.

    With ``source`` the predictions come from it (an executor's shards) instead of calling
    ``det`` here; thresholds and metrics are computed here in the same way either way.
    """
    row = base_row(det, plugin, dataset, settings, getattr(source, "where", "in-process"))
    errors = np.zeros(0)
    try:
        det.set_threads(settings.threads)
        if det.constant_score:
            row["note"] = "position-only: scored on positives only; no marker/no-marker decision"
            tune = None
        else:
            tune_cache = pred_dir / cache_name(row_key(row), dataset.name, "tune") if pred_dir else None
            tune = list(stream_predictions(det, dataset, "tune", settings.tune_n, settings, tune_cache, progress,
                                           source))
        cache = pred_dir / cache_name(row_key(row), dataset.name, settings.split) if pred_dir else None
        test = stream_predictions(det, dataset, settings.split, settings.n, settings, cache, progress, source)
        scored = score_patch(tune, test, settings.radius, position_only=det.constant_score)
        row.update(scored.row_fields())
        errors = scored.errors_sample()
        if settings.fps:
            row.update(timing_pass(det, dataset, settings))
            row.update(effective_gflops(det, row))
    except Exception as exc:  # a misbehaving detector is a failed row, never a crashed run
        fail_row(row, exc)
        errors = np.zeros(0)
    return row, errors
