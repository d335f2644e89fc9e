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
repeats, thread count recorded).

A slow detector times a prefix of the images: enough for each workload to last about
``MIN_WORKLOAD_S`` (at least ``MIN_TIMING_IMAGES``), estimated from a short probe before
its warm-up. A 24x24 CNN costs the same on every patch, so 150 images say what 512 do,
and the pass no longer spends most of its time on the three slowest rows; fast detectors,
whose workloads are short and noisy, keep every image. ``timing_images`` records the count.

With isolation (the default) each detector is timed in its own long-lived worker process:
the timing images are sent to every worker once, and each round the supervisor asks one
worker after another for "settle, time single calls, time batches, wait until quiet"
(the wait at the end replaces the next detector's view of this one's spinning threads,
which a separate process cannot see). Every timed call, in a worker or in-process, gets
a fresh copy of the images, made outside the timed region, so a detector that writes into
its input changes nothing for the next call or the next detector.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Sequence

import numpy as np

from markerbench.dataset import Dataset
from markerbench.detector import Detector
from markerbench.errors import UsageError
from markerbench.errors import DatasetError
from markerbench.running.isolation import TIMING_POLL_S, Worker, WorkerPool, worker_detector, worker_state
from markerbench.running.runner import (WORKER_WHERE, ProgressFactory, RunSettings, _no_progress, add_timing,
                                        call_detector, effective_gflops, fail_row, interrupt_row, oracle_hints,
                                        own_copy, timed_calls, timing_where)

DEFAULT_ROUNDS = 11
#: How ``markerbench run`` times patch detectors: in interleaved rounds (the default, this
#: module) or one detector after another (``sequential``, the DESIGN's plain pass).
TIMING_MODES = ("interleaved", "sequential")
#: Before each detector's timed calls in a round: wait until the process's other threads
#: are idle (ONNX Runtime's intra-op threads spin for 30-100 ms after a run; a detector
#: timed inside that window lost 2-3x here), then this much of its own untimed work.
SETTLE_S = 0.05
#: A detector's timed workloads use the first k timing images, k the smallest count that keeps
#: each workload (single calls, batches) at least this long, but never fewer than
#: MIN_TIMING_IMAGES (nor more than the run's timing images).
MIN_WORKLOAD_S = 0.1
MIN_TIMING_IMAGES = 128
#: Images of the probe that estimates a detector's rates before its warm-up.
PROBE_IMAGES = 32
#: The rule above in words, for the protocol notes of runs and references.
WORKLOAD_NOTE = (f"a slow detector times the first of them, enough for {MIN_WORKLOAD_S:g} s a workload and at "
                 f"least {MIN_TIMING_IMAGES}; timing_images per row")


class DetectorTimer:
    """One detector's part of every round, in the process it runs in (its worker, or this one).

    Built with a probe of each workload on the first ``PROBE_IMAGES`` images, which picks how
    many images it times (:func:`workload_images`), and one warm-up of each workload on
    those; :meth:`round` settles (waits for idle threads, then works untimed for
    ``SETTLE_S``), times the single calls and the batches, each on a fresh copy of the
    images, and waits until this process's threads are quiet again.
    """

    def __init__(self, det: Detector, images: np.ndarray, hints: np.ndarray | None, bs: int) -> None:
        self.det, self.bs = det, bs
        self.images, self.hints = images[:PROBE_IMAGES], None if hints is None else hints[:PROBE_IMAGES]
        probe = min(self._time(0), self._time(1))  # images/s of the slower workload, first calls included
        k = workload_images(probe, len(images))
        self.images, self.hints = images[:k], None if hints is None else hints[:k]
        for which in (0, 1):  # warm-up on exactly what is timed
            self._time(which)

    @property
    def images_timed(self) -> int:
        """How many images each of its workloads times."""
        return len(self.images)

    def _time(self, which: int) -> float:
        fn = timed_calls(self.det, own_copy(self.images), self.hints, self.bs)[which]  # copy made before timing
        return _rate(fn, len(self.images))

    def _settle(self) -> None:  # untimed: wait for other threads to go idle, then own work for SETTLE_S
        _quiet()
        k = max(1, len(self.images) // 8)
        hints = None if self.hints is None else self.hints[:k]
        t0 = time.perf_counter()
        while True:
            call_detector(self.det, own_copy(self.images[:k]), hints)
            if time.perf_counter() - t0 >= SETTLE_S:
                break

    def round(self) -> tuple[float, float]:
        """(single-call rate, batch rate) of one round, images/s."""
        self._settle()
        rates = (self._time(0), self._time(1))
        _quiet()  # the next detector may run in another process, which cannot see these threads spin
        return rates


def workload_images(rate: float, available: int) -> int:
    """How many of ``available`` timing images a detector running at ``rate`` images/s times:
    enough for ``MIN_WORKLOAD_S`` of work, at least ``MIN_TIMING_IMAGES``, at most all."""
    if not math.isfinite(rate):
        return available
    return int(min(available, max(MIN_TIMING_IMAGES, math.ceil(MIN_WORKLOAD_S * max(rate, 0.0)))))


def _timer_setup_task(images: np.ndarray, hints: np.ndarray | None, bs: int) -> int:
    """In the worker: keep the timing images (sent once), warm its detector up; how many it times."""
    timer = DetectorTimer(worker_detector(), images, hints, bs)
    worker_state()["timer"] = timer
    return timer.images_timed


def _timer_round_task() -> tuple[float, float]:
    """In the worker: its detector's part of one round."""
    return worker_state()["timer"].round()


class _WorkerTimer:
    """A DetectorTimer living in the detector's worker process; each call under the time budget."""

    def __init__(self, worker: Worker, pool: WorkerPool, images: np.ndarray, hints: np.ndarray | None,
                 bs: int) -> None:
        self.worker = worker
        # A round times every image twice, after the settle: budget it as twice the images.
        self.budget = pool.isolation.budget(samples=2 * len(images))
        self.images_timed = int(worker.call(_timer_setup_task, images, hints, bs, budget=self.budget,
                                            what="timing warm-up"))

    def round(self) -> tuple[float, float]:
        return self.worker.call(_timer_round_task, budget=self.budget, what="timing round", poll_s=TIMING_POLL_S)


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
                       progress: ProgressFactory | None = None, workers: WorkerPool | None = None) -> None:
    """Time every ok row's detector in interleaved rounds; add fps and fps-ratio keys to the rows.

    ``progress(total, desc)``: a bar advanced once per detector per round (``api.run``'s).
    ``workers``: the run's worker processes (each detector timed in its own; without it, a
    pool made from ``settings.isolation`` for this call). A detector that fails while timed
    fails its row; Ctrl-C marks the rows not yet timed interrupted (their accuracy kept)
    and propagates."""
    pool = workers if workers is not None else WorkerPool(settings.isolation)
    chunk = next(dataset.iter_chunks(settings.split, settings.timing_n, settings.timing_n))
    images = chunk.images
    hints = oracle_hints(chunk)
    live: list[tuple[Detector, dict[str, Any], Any, int, str]] = []
    bar = None
    try:
        for det, row in zip(dets, rows):
            if row["status"] != "ok":
                continue
            try:
                det.set_threads(settings.threads)
                bs = int(getattr(det, "batch_size", None) or settings.batch_size)
                h = hints if det.oracle else None
                worker = pool.worker(det, settings.threads)
                timer = (DetectorTimer(det, images, h, bs) if worker is None
                         else _WorkerTimer(worker, pool, images, h, bs))
                live.append((det, row, timer, bs, timing_where() if worker is None else WORKER_WHERE))
            except (KeyboardInterrupt, DatasetError):
                raise
            except BaseException as exc:  # a failed row, never a dead run
                fail_row(row, exc)
                pool.release(det)
        rates: dict[int, list[list[float]]] = {i: [[], []] for i in range(len(live))}
        bar = (progress or _no_progress)(max(1, rounds) * len(live),
                                         f"timing {len(live)} detectors x {max(1, rounds)} interleaved rounds")
        if hasattr(bar, "unit"):
            bar.unit = "timed"  # one tick per detector per round, not images (the run's bars count images)
        for _ in range(max(1, rounds)):
            for i, (det, row, timer, _, _) in enumerate(live):
                bar.update(1)
                if row["status"] != "ok":
                    continue
                try:
                    for k, rate in enumerate(timer.round()):
                        rates[i][k].append(rate)
                except KeyboardInterrupt:
                    raise
                except BaseException as exc:
                    fail_row(row, exc)
                    pool.release(det)
    except KeyboardInterrupt:
        for row in rows:
            if row["status"] == "ok":
                interrupt_row(row, "during the timing pass", keep_metrics=True)
        raise
    finally:
        if bar is not None:
            bar.close()
        if workers is None:
            pool.close()
    base = next((i for i, (det, row, *_) in enumerate(live) if det.name == baseline and row["status"] == "ok"
                 and row.get("variant", "default") == "default"), None)
    for i, (det, row, timer, bs, where) in enumerate(live):
        if row["status"] != "ok":
            continue
        single, batch = (np.asarray(r) for r in rates[i])
        q = {name: np.percentile(a, [25, 50, 75]) for name, a in (("single", single), ("batch", batch))}
        row.update({"fps_single": float(q["single"][1]), "fps_single_iqr": float(q["single"][2] - q["single"][0]),
                    "fps_batch": float(q["batch"][1]), "fps_batch_iqr": float(q["batch"][2] - q["batch"][0]),
                    "batch_size": bs, "timing_images": timer.images_timed, "timing_repeats": len(single),
                    "timing_where": where, "timing_protocol": f"interleaved, {len(single)} rounds"})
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
              settings: RunSettings, progress: ProgressFactory | None = None,
              workers: WorkerPool | None = None) -> None:
    """The timing phase of a patch run, after every accuracy pass: ``settings.timing`` picks
    interleaved rounds (ratios to ``settings.baseline`` within each round) or one detector
    after another (medians of ``settings.repeats`` repeats, no paired ratios). ``workers``:
    the run's worker processes (see :func:`interleaved_timing`)."""
    if settings.timing == "sequential":
        pool = workers if workers is not None else WorkerPool(settings.isolation)
        try:
            for det, row in zip(dets, rows):
                det.set_threads(settings.threads)
                add_timing(row, det, dataset, settings, pool)
                if row["status"] == "ok":
                    row.update({"timing_protocol": f"sequential, {settings.repeats} repeats",
                                **effective_gflops(det, row)})
        except KeyboardInterrupt:
            for row in rows:
                if row["status"] == "ok" and "timing_protocol" not in row:
                    interrupt_row(row, "before or during its timing pass", keep_metrics=True)
            raise
        finally:
            if workers is None:
                pool.close()
        return
    if settings.timing != "interleaved":
        raise UsageError(f"timing must be one of {', '.join(TIMING_MODES)}, got {settings.timing!r}")
    interleaved_timing(dets, rows, dataset, settings, settings.baseline or "", rounds=settings.repeats,
                       progress=progress, workers=workers)
