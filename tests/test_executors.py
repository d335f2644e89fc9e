"""Executors: sharded runs (in-process and on a Dask LocalCluster) equal the in-process run."""

from __future__ import annotations

import numpy as np
import pytest

import markerbench
from markerbench.running.executors import LocalExecutor, ShardSource, iter_range

KW = dict(detectors="shi-tomasi,corner-subpix,corner-subpix-oracle", dataset="synthetic-easy", n=400, tune_n=200,
          chunk_size=100, fps=False, progress=False)
PLACE = {"accuracy_where"}


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in PLACE} for r in rows]


class _Sharded(LocalExecutor):
    """In-process, but takes the sharded path (api.run uses run_sharded for any non-'local' name)."""

    name = "local-sharded"


def test_sharded_path_in_process_equals_local(tmp_path):
    a = markerbench.run(bootstrap=0, **KW)
    b = markerbench.run(executor=_Sharded(), out=tmp_path / "b", bootstrap=0, **KW)
    assert _strip(a.rows) == _strip(b.rows)
    assert all(r["status"] == "ok" for r in b.rows)
    cache = np.load(tmp_path / "b" / "predictions" / "corner-subpix__synthetic-easy__test.npy")
    assert np.array_equal(cache["index"], np.arange(400))


def test_iter_range_without_start_parameter(registry):
    ds = registry.build_dataset("dots")  # its iter_chunks has no ``start``
    got = list(iter_range(ds, "test", 64, 192, 64))
    want = list(ds.iter_chunks("test", 192, 64))[1:]
    assert [c.index.tolist() for c in got] == [c.index.tolist() for c in want]
    assert all(np.array_equal(a.images, b.images) for a, b in zip(got, want))


def test_failed_shard_is_a_failed_row(registry):
    res = markerbench.run(detectors="crashes,brightest-pixel", dataset="dots", n=64, tune_n=32, chunk_size=16,
                          fps=False, progress=False, executor=_Sharded())
    rows = {r["detector"]: r for r in res.rows}
    assert rows["crashes"]["status"] == "failed" and "boom from crashes" in rows["crashes"]["error"]
    assert rows["brightest-pixel"]["status"] == "ok" and rows["brightest-pixel"]["f1"] == 1.0


def test_dask_local_cluster_gives_the_same_results_as_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    from markerbench.running.executors import DaskExecutor
    from markerbench.workflows.sweep import run_sweep

    local = markerbench.run(**KW)
    sweep_kw = dict(detectors="shi-tomasi,corner-subpix", vary=[("blur", [0.0, 2.0]), ("noise", [0.0, 20.0])],
                    n=100, tune_n=50, chunk_size=50, progress=False)
    local_sweep = run_sweep(**sweep_kw)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with DaskExecutor(cluster.scheduler_address) as ex:
            dask = markerbench.run(executor=ex, **KW)
            dask_sweep = run_sweep(executor=ex, **sweep_kw)
    finally:
        cluster.close()
    assert _strip(dask.rows) == _strip(local.rows)
    assert all(r["accuracy_where"].startswith("dask") for r in dask.rows)
    assert _strip(dask_sweep.rows) == _strip(local_sweep.rows)
    assert dask.to_pandas()[["detector", "rmse_px", "f1", "accuracy"]].equals(
        local.to_pandas()[["detector", "rmse_px", "f1", "accuracy"]])


def test_shard_source_rejects_unsubmitted_split():
    ds = markerbench.get_dataset("synthetic-easy")
    det = markerbench.get_detector("shi-tomasi")
    src = ShardSource(LocalExecutor(), det, ds, {"test": 100}, 50)
    with pytest.raises(RuntimeError, match="not submitted"):
        list(src("tune", 100))


def test_rerun_on_synthetic_easy_gives_identical_accuracy():
    kw = dict(detectors="corner-subpix,harris", dataset="synthetic-easy", n=300, tune_n=150, fps=False,
              progress=False, seed=7)
    a, b = markerbench.run(**kw), markerbench.run(**kw)
    assert a.rows == b.rows
    assert a.doc["datasets"] == b.doc["datasets"] == [{"name": "synthetic-easy", "version": "1", "seed": 7,
                                                       "mode": "patch", "options": {}}]
    env = a.doc["environment"]
    for key in ("markerbench", "python", "numpy", "opencv", "onnxruntime", "torch", "cpu", "threads", "git_commit",
                "plugins"):
        assert key in env
    assert any(p["name"] == "markerbench-opencv" for p in env["plugins"])
