"""Frame mode: whole images with many markers streamed through a detector.

Per detector, as in patch mode: (1) the ``tune`` split picks the F1-maximising score
threshold over every detection, (2) the requested split is scored at that threshold
(precision, recall, F1, RMSE of matched points) and, threshold-free, by average
precision and a precision-recall curve, (3) a separate timing pass gives frames/s at
the frames' own resolution. A detector that raises or returns garbage becomes a failed
row and the run goes on.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detector, chunks_for
from markerbench.running.predictions import FrameCacheWriter, FrameRecord, frame_cache_name
from markerbench.running.variants import row_key
from markerbench.scoring.score import score_frames
from markerbench.running.runner import (TIMING_WHERE, ProgressFactory, RunSettings, _no_progress, base_row, call_detector, fail_row,
                     timed_calls)
from markerbench.running.timing import measure

#: Frames timed per repeat (frames are large; the patch default of 512 would take minutes).
FRAME_TIMING_N = 24
FRAME_BATCH = 8
#: Frames per chunk: whole frames are large, so stream them a few at a time.
FRAME_CHUNK = 16


def chunk_frames(det: Detector, chunk: Chunk) -> list[FrameRecord]:
    """Run one chunk of frames through ``det``: each frame's detections beside its truth."""
    dets = call_detector(det, chunk.images)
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


def frame_timing_pass(det: Detector, dataset: Dataset, settings: RunSettings) -> dict[str, Any]:
    """frames/s through detect() one at a time and through detect_batch(), after warm-up."""
    n = max(1, min(settings.timing_n, FRAME_TIMING_N))
    chunk = next(chunks_for(det, dataset, settings.split, n, n))
    images = list(chunk.images)
    bs = int(getattr(det, "batch_size", None) or FRAME_BATCH)
    single, batched = timed_calls(det, images, None, bs)
    one = measure(single, len(images), settings.repeats)
    many = measure(batched, len(images), settings.repeats)
    sizes = Counter(f"{im.shape[1]}x{im.shape[0]}" for im in images)

    return {"fps_single": one.median, "fps_single_iqr": one.iqr, "fps_batch": many.median,
            "fps_batch_iqr": many.iqr, "batch_size": bs, "timing_images": len(images),
            "timing_repeats": one.repeats, "timing_where": TIMING_WHERE, "fps_unit": "frames/s",
            "frame_size": sizes.most_common(1)[0][0]}


def evaluate_frames(det: Detector, plugin: dict[str, str], dataset: Dataset, settings: RunSettings,
                    progress: ProgressFactory = _no_progress,
                    pred_dir: Path | None = None) -> tuple[dict[str, Any], np.ndarray]:
    """One frame-mode results row (DESIGN schema plus ap, pr_curve, counts) and TP errors."""
    dataset = dataset.for_target(det.target)  # e.g. ArUco corners for marker-corner detectors
    row = base_row(det, plugin, dataset, settings)
    row["mode"] = "frame"
    row["target"] = det.target
    if "targets" in dataset.config:
        row["targets"] = dataset.config["targets"]
    errors = np.zeros(0)
    try:
        det.set_threads(settings.threads)
        cache = (lambda split: pred_dir / frame_cache_name(row_key(row), dataset.name, split)) if pred_dir else None
        tune = stream_frames(det, dataset, "tune", settings.tune_n, settings, cache and cache("tune"), progress)
        test = stream_frames(det, dataset, settings.split, settings.n, settings, cache and cache(settings.split),
                             progress)
        scored = score_frames(tune, test, settings.radius)
        row.update(scored.row_fields())
        errors = scored.errors_sample()
        if settings.fps:
            row.update(frame_timing_pass(det, dataset, settings))
    except Exception as exc:  # a misbehaving detector is a failed row, never a crashed run
        fail_row(row, exc)
        errors = np.zeros(0)
    return row, errors
