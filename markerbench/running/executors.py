"""Where the accuracy passes run: in-process (the default) or as shards on a Dask cluster.

An executor has one method that matters, ``map(fn, tasks) -> iterator of results in
order``. A *shard* is one (detector + options, dataset + seed + options, split, sample
range) task; it returns that range's top candidates per sample as prediction records,
one array per chunk, exactly the chunks an in-process run sees. The client then chooses
thresholds and scores chunk by chunk with the same code as the in-process runner
(:func:`markerbench.running.runner.evaluate`), so the numbers are identical, bit for bit.

Timing passes never run on the executor: they run in the process of the ``markerbench``
command after every accuracy shard has finished (``runner.TIMING_WHERE`` is recorded in
each row as ``timing_where``), so every FPS figure of a run, the baseline detector's
included, is measured in one place, with no shard competing for the cores.

Dask distributed (not Ray) because it is a plain ``pip install`` of pure-Python wheels
(no daemon or object store to run), takes an existing scheduler by ``HOST:PORT``, starts a
``LocalCluster`` of processes on one machine for tests, and its futures re-raise a
worker's exception in the client, which is what turns a broken detector into a failed
row here as it does in-process.
"""

from __future__ import annotations

import inspect
import os
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from markerbench.dataset import Chunk, Dataset
from markerbench.detector import Detector
from markerbench.errors import UsageError
from markerbench.running.predictions import from_records, to_records

EXECUTORS = ("local", "dask")


class Executor:
    """Runs tasks; ``map`` yields their results in task order."""

    name = "executor"

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        raise NotImplementedError

    def describe(self) -> str:
        return self.name

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class LocalExecutor(Executor):
    """In-process and lazy: a task runs when its result is asked for (memory stays flat)."""

    name = "local"

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        return (fn(t) for t in list(tasks))

    def describe(self) -> str:
        return "in-process"


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster: an existing scheduler, or a LocalCluster of processes.

    ``map`` submits every task at once (so shards of several detectors or sweep points run
    side by side) and yields results in order; unconsumed futures are cancelled when the
    iterator is dropped (e.g. after a shard raised).
    """

    name = "dask"

    def __init__(self, address: str | None = None, n_workers: int | None = None, threads_per_worker: int = 1,
                 processes: bool = True, timeout: float = 30.0) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - depends on the install
            raise UsageError("--executor dask needs Dask distributed: pip install 'dask[distributed]'") from None
        self.address = address
        self.cluster = None
        if address:
            target = address if "://" in address else f"tcp://{address}"
            try:
                self.client = Client(target, timeout=timeout)
            except OSError as exc:
                raise UsageError(f"cannot reach a Dask scheduler at {address}: {exc}") from None
        else:
            self.cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1,
                                        threads_per_worker=threads_per_worker, processes=processes,
                                        dashboard_address=None)
            self.client = Client(self.cluster)

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        futures = self.client.map(fn, list(tasks), pure=False)
        return self._in_order(futures)

    @staticmethod
    def _in_order(futures: list[Any]) -> Iterator[Any]:
        done = 0
        try:
            for f in futures:
                yield f.result()
                f.release()
                done += 1
        finally:
            for f in futures[done:]:
                f.cancel()

    def describe(self) -> str:
        workers = self.client.scheduler_info().get("workers", {})
        where = f"scheduler {self.address}" if self.address else "LocalCluster on this machine"
        return f"dask ({where}, {len(workers)} workers)"

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(kind: str | Executor | None = None, address: str | None = None) -> Executor:
    """``local`` (default), ``dask`` (with ``address`` HOST:PORT, or a LocalCluster), or an Executor."""
    if isinstance(kind, Executor):
        return kind
    kind = kind or ("dask" if address else "local")
    if kind == "local":
        if address:
            raise UsageError("--address needs --executor dask")
        return LocalExecutor()
    if kind == "dask":
        return DaskExecutor(address)
    raise UsageError(f"unknown executor {kind!r}; executors are {', '.join(EXECUTORS)}")


# --- shards ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Shard:
    """One task: samples ``start .. stop-1`` of a split through one detector.

    Detector and dataset travel as (class, options): classes pickle by reference, so the
    workers need the same packages installed (markerbench and the plugins), nothing else.
    """

    detector_cls: type
    detector_options: dict[str, Any]
    threads: int | None
    dataset_cls: type
    dataset_seed: int
    dataset_options: dict[str, Any]
    split: str
    start: int
    stop: int
    chunk_size: int


_DETECTORS: "OrderedDict[tuple, Detector]" = OrderedDict()  # per worker process, small LRU


def _detector(shard: Shard) -> Detector:
    key = (shard.detector_cls.__module__, shard.detector_cls.__qualname__,
           repr(sorted(shard.detector_options.items())), shard.threads)
    det = _DETECTORS.pop(key, None)
    if det is None:
        det = shard.detector_cls(**shard.detector_options)
        det.set_threads(shard.threads)
    _DETECTORS[key] = det
    while len(_DETECTORS) > 8:
        _DETECTORS.popitem(last=False)
    return det


def iter_range(dataset: Dataset, split: str, start: int, stop: int, chunk_size: int) -> Iterator[Chunk]:
    """Chunks of samples ``start .. stop-1``; ``start`` must be a multiple of ``chunk_size``.

    Uses the dataset's ``iter_chunks(..., start=)`` when it has one, else streams from 0 and
    skips the leading chunks (the same bytes either way, only slower).
    """
    if "start" in inspect.signature(dataset.iter_chunks).parameters:
        yield from dataset.iter_chunks(split, stop - start, chunk_size, start=start)
        return
    pos = 0
    for chunk in dataset.iter_chunks(split, stop, chunk_size):
        if pos >= start:
            yield chunk
        pos += len(chunk)


def run_shard(shard: Shard) -> list[np.ndarray]:
    """Prediction records of one shard, one array per chunk (runs on a worker)."""
    from markerbench.running.runner import patch_predictions

    det = _detector(shard)
    ds = shard.dataset_cls(seed=shard.dataset_seed, **shard.dataset_options)
    return [to_records(chunk.index, patch_predictions(det, chunk))
            for chunk in iter_range(ds, shard.split, shard.start, shard.stop, shard.chunk_size)]


@dataclass
class ShardSource:
    """Predictions of one detector on one dataset computed as shards on ``executor``.

    Built before it is consumed: with a Dask executor the shards of every split needed are
    submitted at construction, so several ShardSources made up front run side by side.
    Passed to ``runner.evaluate`` as its ``source``.
    """

    executor: Executor
    detector: Detector
    dataset: Dataset
    splits: dict[str, int]  # split -> n
    chunk_size: int
    threads: int | None = None
    chunks_per_shard: int = 1
    where: str = ""
    _pending: dict[str, Iterator[list[np.ndarray]]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.where:
            self.where = self.executor.describe()
        for split, n in self.splits.items():
            self._pending[split] = self.executor.map(run_shard, self.shards(split, n))

    def shards(self, split: str, n: int) -> list[Shard]:
        step = self.chunk_size * max(1, self.chunks_per_shard)
        return [Shard(type(self.detector), dict(self.detector.config), self.threads, type(self.dataset),
                      self.dataset.seed, dict(self.dataset.config), split, a, min(a + step, n), self.chunk_size)
                for a in range(0, n, step)]

    def __call__(self, split: str, n: int) -> Iterator[tuple[np.ndarray, Any]]:
        if split not in self._pending or self.splits[split] != n:
            raise RuntimeError(f"ShardSource: {split}[:{n}] was not submitted")
        for records in self._pending.pop(split):
            for rec in records:
                yield np.asarray(rec["index"]), from_records(rec)


def splits_needed(det: Detector, split: str, n: int, tune_n: int) -> dict[str, int]:
    """The splits ``runner.evaluate`` reads for ``det``: tune (unless position-only) and ``split``."""
    out = {} if det.constant_score else {"tune": tune_n}
    out[split] = n
    return out


def run_sharded(executor: Executor, dets: list[Detector], plugins: list[dict[str, str]], dataset: Dataset,
                settings: Any, pred_dir: Any, progress: Any) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """``api.run``'s accuracy loop on an executor: every detector's shards submitted up front,
    then each detector scored on the client as in-process. Timing is not done here: ``api.run``
    times every row in this process once the shards are done (throughput.time_rows)."""
    from dataclasses import replace

    from markerbench.running.runner import evaluate
    from markerbench.running.variants import row_key

    accuracy = replace(settings, fps=False)
    sources = [ShardSource(executor, det, dataset, splits_needed(det, settings.split, settings.n, settings.tune_n),
                           settings.chunk_size, settings.threads) for det in dets]
    rows, errors = [], {}
    for det, info, src in zip(dets, plugins, sources):
        row, err = evaluate(det, info, dataset, accuracy, pred_dir, progress, source=src)
        rows.append(row)
        errors[f"{row_key(row)}|{dataset.name}"] = err
    return rows, errors
