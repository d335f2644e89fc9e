"""Frame mode: whole images with many markers streamed through a detector.

Per detector, as in patch mode: (1) the ``tune`` split picks the F1-maximising score
threshold over every detection, (2) the requested split is scored at that threshold
(precision, recall, F1, RMSE of matched points) and, threshold-free, by average
precision and a precision-recall curve, (3) a separate timing pass gives frames/s at
the frames' own resolution. A detector that raises or returns garbage becomes a failed
row and the run goes on. As in patch mode the passes run in the detector's worker process
by default (it writes the frame caches, scoring reads them here: runner.py, isolation.py).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detector, chunks_for
from markerbench.errors import DatasetError
from markerbench.running.isolation import (Worker, WorkerPool, remove_temporaries, report_progress,
                                           worker_detector)
from markerbench.running.predictions import FrameCacheWriter, FrameRecord, frame_cache_name, read_frame_cache
from markerbench.running.variants import row_key
from markerbench.scoring.score import score_frames
from markerbench.running.runner import (ProgressFactory, RunSettings, _no_progress, base_row, call_detector, fail_row,
                                        measure_fresh, own_copy, timing_where, worker_timing)

#: Frames timed per repeat (frames are large; the patch default of 512 would take minutes).
FRAME_TIMING_N = 24
FRAME_BATCH = 8
#: Frames per chunk: whole frames are large, so stream them a few at a time.
FRAME_CHUNK = 16


def chunk_frames(det: Detector, chunk: Chunk) -> list[FrameRecord]:
    """Run one chunk of frames through ``det``: each frame's detections beside its truth."""
    dets = call_detector(det, own_copy(chunk.images))
    return [FrameRecord(int(chunk.index[i]), d.xy, d.score, d.ids, np.asarray(chunk.points[i]).reshape(-1, 2),
                        None if chunk.ids is None else chunk.ids[i])
            for i, d in enumerate(dets)]


def stream_frames(det: Detector, dataset: Dataset, split: str, n: int, settings: RunSettings,
                  cache: Path | None, progress: ProgressFactory) -> list[FrameRecord]:
    """Every frame of ``split`` through ``det``, cached to ``cache`` (if given) once complete."""
    bar = progress(n, f"{det.name} {split}")
    writer = FrameCacheWriter(cache, n) if cache is not None else None
    frames: list[FrameRecord] = []
    try:
        for chunk in chunks_for(det, dataset, split, n, min(settings.chunk_size, FRAME_CHUNK)):
            frames += chunk_frames(det, chunk)
            bar.update(len(chunk))
    finally:
        bar.close()
    if writer is not None:
        for f in frames:
            writer.write(f)
        writer.close()
    return frames


def _frame_pass_task(dataset: Dataset, split: str, n: int, chunk_size: int, cache: Path) -> int:
    """In the worker: one split's frames through its detector into the frame cache ``cache``."""
    det = worker_detector()
    writer = FrameCacheWriter(cache, n)
    for chunk in chunks_for(det, dataset, split, n, chunk_size):
        for rec in chunk_frames(det, chunk):
            writer.write(rec)
        report_progress(len(chunk))
    writer.close()
    return len(writer.frames)


def worker_frames(worker: Worker, pool: WorkerPool, det: Detector, dataset: Dataset, split: str, n: int,
                  settings: RunSettings, cache: Path | None, progress: ProgressFactory) -> list[FrameRecord]:
    """``stream_frames`` with the detector in ``worker``: it writes the cache, this process reads it back."""
    path = cache if cache is not None else pool.scratch_file(det, frame_cache_name(det.name, dataset.name, split))
    bar = progress(n, f"{det.name} {split}")
    try:
        worker.call(_frame_pass_task, dataset, split, n, min(settings.chunk_size, FRAME_CHUNK), path,
                    budget=pool.isolation.budget(frames=n), what=f"{split} pass ({n} frames)", progress=bar.update)
    except BaseException:
        remove_temporaries(path)  # a killed worker cannot clean up after itself
        raise
    finally:
        bar.close()
    frames = read_frame_cache(path)
    if cache is None:
        path.unlink(missing_ok=True)
    return frames


def frame_timing_pass(det: Detector, dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """frames/s through detect() one at a time and through detect_batch(), after warm-up."""
    n = max(1, min(settings.timing_n, FRAME_TIMING_N))
    chunk = next(chunks_for(det, dataset, settings.split, n, n))
    images = list(chunk.images)
    bs = int(getattr(det, "batch_size", None) or FRAME_BATCH)
    one = measure_fresh(det, images, None, bs, 0, settings.repeats)
    many = measure_fresh(det, images, None, bs, 1, settings.repeats)
    sizes = Counter(f"{im.shape[1]}x{im.shape[0]}" for im in images)

    return {"fps_single": one.median, "fps_single_iqr": one.iqr, "fps_batch": many.median,
            "fps_batch_iqr": many.iqr, "batch_size": bs, "timing_images": len(images),
            "timing_repeats": one.repeats, "timing_where": timing_where(), "fps_unit": "frames/s",
            "frame_size": sizes.most_common(1)[0][0]}


def _frame_timing_task(dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """In the worker: :func:`frame_timing_pass` of its detector."""
    return frame_timing_pass(worker_detector(), dataset, settings)


def evaluate_frames(det: Detector, plugin: dict[str, str], dataset: Dataset, settings: RunSettings,
                    progress: ProgressFactory = _no_progress, pred_dir: Path | None = None,
                    workers: WorkerPool | None = None) -> tuple[dict[str, Any], np.ndarray]:
    """One frame-mode results row (DESIGN schema plus ap, pr_curve, counts) and TP errors.

    The passes run in ``det``'s worker of ``workers`` (without it, one made from
    ``settings.isolation`` for this call), or here when isolation is off; Ctrl-C propagates.
    """
    pool = workers if workers is not None else WorkerPool(settings.isolation)
    dataset = dataset.for_target(det.target)  # e.g. ArUco corners for marker-corner detectors
    row = base_row(det, plugin, dataset, settings)
    row["mode"] = "frame"
    row["target"] = det.target
    if "targets" in dataset.config:
        row["targets"] = dataset.config["targets"]
    errors = np.zeros(0)
    try:
        det.set_threads(settings.threads)
        worker = pool.worker(det, settings.threads, dataset)
        row["accuracy_where"] = pool.where(det)
        cache = (lambda split: pred_dir / frame_cache_name(row_key(row), dataset.name, split)) if pred_dir else None

        def frames(split: str, n: int) -> list[FrameRecord]:
            path = cache and cache(split)
            if worker is None:
                return stream_frames(det, dataset, split, n, settings, path, progress)
            return worker_frames(worker, pool, det, dataset, split, n, settings, path, progress)

        tune = frames("tune", settings.tune_n)
        test = frames(settings.split, settings.n)
        scored = score_frames(tune, test, settings.radius)
        row.update(scored.row_fields())
        errors = scored.errors_sample()
        if settings.fps:
            if worker is None:
                row.update(frame_timing_pass(det, dataset, settings))
            else:
                row.update(worker_timing(worker, pool, _frame_timing_task, dataset, settings,
                                         frames=max(1, min(settings.timing_n, FRAME_TIMING_N))))
    except DatasetError:
        raise  # unreadable data is no detector's fault: every row would fail alike, so the run stops
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a misbehaving detector (SystemExit and panics too) is a failed row
        fail_row(row, exc)
        errors = np.zeros(0)
        pool.release(det)
    finally:
        if workers is None:
            pool.close()
        else:
            pool.release(det)  # frame rows are timed here: the worker has nothing left to do
    return row, errors
