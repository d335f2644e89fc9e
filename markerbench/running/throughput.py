"""Interleaved timing: throughput as a ratio to a baseline detector timed alongside it.

The timing phase of ``markerbench run`` (patch datasets, by default), ``reference``,
``sweep --fps`` (per point) and ``compare --retime``.

The standard timing pass times one detector after another, so a burst of load from
another process lands on one detector's figure and not on the baseline's: on a shared
two-core machine ratios of such figures moved by ±50 % between reruns. Here every round
times every detector once, back to back (single calls, then batches, on the same images),
and the ratio to the baseline is taken *within each round*; the reported ratio is the
median over rounds. Load that lasts longer than a round cancels, and shorter bursts are
outliers the median drops. Before its timed calls in a round each detector waits until the
process's other threads are idle (ONNX Runtime's intra-op pool spins after each run) and
works untimed for ``SETTLE_S``: without that the detector timed after a CNN lost 2-3x on
this machine. ``fps_single``/``fps_batch`` are the medians over rounds of
the absolute figures (same definitions as the standard pass: after one warm-up, median of
repeats, thread count recorded), measured in this process (``runner.TIMING_WHERE``).
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from markerbench.dataset import Dataset
from markerbench.detector import Detector
from markerbench.errors import UsageError
from markerbench.running.runner import (TIMING_WHERE, ProgressFactory, RunSettings, _no_progress, add_timing, call_detector,
                     effective_gflops, fail_row, oracle_hints, timed_calls)

DEFAULT_ROUNDS = 11
#: How ``markerbench run`` times patch detectors: in interleaved rounds (the default, this
#: module) or one detector after another (``sequential``, the DESIGN's plain pass).
TIMING_MODES = ("interleaved", "sequential")
#: Before each detector's timed calls in a round: wait until the process's other threads
#: are idle (ONNX Runtime's intra-op threads spin for 30-100 ms after a run; a detector
#: timed inside that window lost 2-3x here), then this much of its own untimed work.
SETTLE_S = 0.05


def _calls(det: Detector, images: np.ndarray, hints: np.ndarray | None, bs: int) -> tuple[Callable[[], None], ...]:
    single, batched = timed_calls(det, images, hints, bs)

    def settle() -> None:  # untimed: wait for other threads to go idle, then own work for SETTLE_S
        _quiet()
        k = max(1, len(images) // 8)
        t0 = time.perf_counter()
        while True:
            call_detector(det, images[:k], None if hints is None else hints[:k])
            if time.perf_counter() - t0 >= SETTLE_S:
                break

    return single, batched, settle


def _quiet(window: float = 0.02, max_wait: float = 1.0) -> bool:
    """Wait until no other thread of this process is busy (ONNX Runtime pools spin after a run).

    Sleeps in ``window`` steps; quiet when the process used < 10 % of a window of CPU while
    this thread slept. Gives up after ``max_wait`` (then returns False).
    """
    end = time.perf_counter() + max_wait
    while time.perf_counter() < end:
        p0, t0 = time.process_time(), time.thread_time()
        time.sleep(window)
        if (time.process_time() - p0) - (time.thread_time() - t0) < 0.1 * window:
            return True
    return False


def _rate(fn: Callable[[], None], n: int) -> float:
    t0 = time.perf_counter()
    fn()
    dt = time.perf_counter() - t0
    return n / dt if dt > 0 else float("inf")


def interleaved_timing(dets: Sequence[Detector], rows: Sequence[dict[str, Any]], dataset: Dataset,
                       settings: RunSettings, baseline: str, rounds: int = DEFAULT_ROUNDS,
                       progress: ProgressFactory | None = None) -> None:
    """Time every ok row's detector in interleaved rounds; add fps and fps-ratio keys to the rows.

    ``progress(total, desc)``: a bar advanced once per detector per round (``api.run``'s)."""
    chunk = next(dataset.iter_chunks(settings.split, settings.timing_n, settings.timing_n))
    images = chunk.images
    live: list[tuple[Detector, dict[str, Any], tuple[Callable[[], None], ...], int]] = []
    for det, row in zip(dets, rows):
        if row["status"] != "ok":
            continue
        try:
            det.set_threads(settings.threads)
            bs = int(getattr(det, "batch_size", None) or settings.batch_size)
            calls = _calls(det, images, oracle_hints(chunk) if det.oracle else None, bs)
            for fn in calls[:2]:  # warm-up
                fn()
            live.append((det, row, calls, bs))
        except Exception as exc:
            fail_row(row, exc)
    rates: dict[int, list[list[float]]] = {i: [[], []] for i in range(len(live))}
    bar = (progress or _no_progress)(max(1, rounds) * len(live), f"timing {len(live)} detectors, interleaved")
    try:
        for _ in range(max(1, rounds)):
            for i, (det, row, calls, _) in enumerate(live):
                bar.update(1)
                if row["status"] != "ok":
                    continue
                try:
                    calls[2]()  # settle: lets the previous detector's worker threads (e.g. ONNX Runtime's spin) go idle
                    for k, fn in enumerate(calls[:2]):
                        rates[i][k].append(_rate(fn, len(images)))
                except Exception as exc:
                    fail_row(row, exc)
    finally:
        bar.close()
    base = next((i for i, (det, row, _, _) in enumerate(live) if det.name == baseline and row["status"] == "ok"
                 and row.get("variant", "default") == "default"), None)
    for i, (det, row, _, bs) in enumerate(live):
        if row["status"] != "ok":
            continue
        single, batch = (np.asarray(r) for r in rates[i])
        q = {name: np.percentile(a, [25, 50, 75]) for name, a in (("single", single), ("batch", batch))}
        row.update({"fps_single": float(q["single"][1]), "fps_single_iqr": float(q["single"][2] - q["single"][0]),
                    "fps_batch": float(q["batch"][1]), "fps_batch_iqr": float(q["batch"][2] - q["batch"][0]),
                    "batch_size": bs, "timing_images": len(images), "timing_repeats": len(single),
                    "timing_where": TIMING_WHERE, "timing_protocol": f"interleaved, {len(single)} rounds"})
        row.update(effective_gflops(det, row))
        if base is not None:
            bs_single, bs_batch = (np.asarray(r) for r in rates[base])
            row.update({"fps_ratio_baseline": baseline,
                        "fps_single_ratio": float(np.median(single / bs_single)),
                        "fps_batch_ratio": float(np.median(batch / bs_batch))})


def choose_baseline(dets: Sequence[Detector], requested: str | None = None) -> str | None:
    """The baseline of a run's throughput ratios: ``requested`` (which must be in the run),
    else the first detector whose class declares ``default_baseline`` (corner-subpix), else
    the run's first detector (None for no detectors)."""
    names = [d.name for d in dets]
    if requested is not None:
        if requested not in names:
            raise UsageError(f"timing baseline {requested!r} is not one of the run's detectors "
                             f"({', '.join(names)}); add it to --detectors")
        return requested
    declared = [d.name for d in dets if getattr(d, "default_baseline", False)]
    if declared:
        return declared[0]
    return names[0] if names else None


def time_rows(dets: Sequence[Detector], rows: Sequence[dict[str, Any]], dataset: Dataset,
              settings: RunSettings, progress: ProgressFactory | None = None) -> None:
    """The timing phase of a patch run, after every accuracy pass: ``settings.timing`` picks
    interleaved rounds (ratios to ``settings.baseline`` within each round) or one detector
    after another (medians of ``settings.repeats`` repeats, no paired ratios)."""
    if settings.timing == "sequential":
        for det, row in zip(dets, rows):
            det.set_threads(settings.threads)
            add_timing(row, det, dataset, settings)
            if row["status"] == "ok":
                row.update({"timing_protocol": f"sequential, {settings.repeats} repeats", **effective_gflops(det, row)})
        return
    if settings.timing != "interleaved":
        raise UsageError(f"timing must be one of {', '.join(TIMING_MODES)}, got {settings.timing!r}")
    interleaved_timing(dets, rows, dataset, settings, settings.baseline or "", rounds=settings.repeats,
                       progress=progress)
