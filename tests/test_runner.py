"""The runner: tune-then-test thresholds, failed rows, the cache, rescoring, atomic output."""

import json

import numpy as np
import pytest

import markerbench
from markerbench.api import rescore
from markerbench.errors import UsageError
from markerbench.results import DESIGN_COLUMNS


def small_run(tmp_path, detectors, **kw):
    kw.setdefault("n", 200)
    kw.setdefault("tune_n", 100)
    kw.setdefault("timing_n", 32)
    kw.setdefault("repeats", 2)
    return markerbench.run(detectors=detectors, dataset="dots", out=tmp_path / "out", progress=False, **kw)


def test_run_writes_every_file_with_every_column(registry, tmp_path):
    res = small_run(tmp_path, "brightest-pixel")
    out = tmp_path / "out"
    for name in ("results.json", "results.csv", "report.md", "report.html", "plots/error_distribution.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "results.json").read_text())
    for key in ("markerbench_version", "created", "environment", "results"):
        assert key in doc
    for key in ("python", "numpy", "opencv", "onnxruntime", "cpu", "threads", "git_commit"):
        assert key in doc["environment"]
    row = doc["results"][0]
    assert set(DESIGN_COLUMNS) <= set(row)
    # The toy detector is exact on dots and the bright pixel separates classes perfectly.
    assert row["status"] == "ok" and row["f1"] == 1.0 and row["rmse_px"] == 0.0 and row["accuracy"] == 1.0
    assert 40 < row["threshold"] < 250
    assert row["n_samples"] == 200 and row["n_positive"] == 100
    assert row["fps_single"] > 0 and row["fps_batch"] > 0
    df = res.to_pandas()
    assert list(df.columns[: len(DESIGN_COLUMNS)]) == list(DESIGN_COLUMNS) and len(df) == 1


def test_misbehaving_detectors_become_failed_rows_and_the_run_goes_on(registry, tmp_path):
    res = small_run(tmp_path, "crashes,nan-out,wrong-count,brightest-pixel", fps=False)
    rows = {r["detector"]: r for r in res.rows}
    assert "boom from crashes" in rows["crashes"]["error"]
    assert "non-finite" in rows["nan-out"]["error"]
    assert "returned 99 results for 100 images" in rows["wrong-count"]["error"]
    for name in ("crashes", "nan-out", "wrong-count"):
        assert rows[name]["status"] == "failed" and rows[name]["rmse_px"] is None and rows[name]["f1"] is None
    assert rows["brightest-pixel"]["status"] == "ok"
    assert not list((tmp_path / "out" / "predictions").glob(".*.tmp"))  # aborted caches cleaned up


def test_thresholds_come_from_tune_and_rescore_matches(registry, tmp_path):
    res = small_run(tmp_path, "brightest-pixel", fps=False)
    again = rescore(tmp_path / "out")
    keys = ["rmse_px", "f1", "accuracy", "threshold", "n_tp", "n_fp"]
    assert [again.rows[0][k] for k in keys] == [res.rows[0][k] for k in keys]
    # A smaller radius after the fact turns the offset detector's hits into misses.
    off = markerbench.run(detectors=["brightest-pixel"], dataset="dots", n=100, tune_n=50, fps=False,
                          options={"brightest-pixel": {"offset": 0.6}}, out=tmp_path / "off", progress=False)
    assert off.rows[0]["f1"] == 1.0
    tight = rescore(tmp_path / "off", radius=0.5)
    assert tight.rows[0]["f1"] == 0.0 and tight.rows[0]["threshold"] is None


def test_same_command_gives_identical_accuracy(registry, tmp_path):
    a = small_run(tmp_path / "a", "brightest-pixel", fps=False, seed=3).rows[0]
    b = small_run(tmp_path / "b", "brightest-pixel", fps=False, seed=3).rows[0]
    drop = {"created"}
    assert {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}


@pytest.mark.parametrize("kwargs, text", [
    ({"detectors": "nope"}, "unknown detector 'nope'"),
    ({"dataset": "nope"}, "unknown dataset 'nope'"),
    ({"n": 0}, "n must be a positive integer"),
    ({"split": "tune"}, "tune split"),
    ({"split": "validation"}, "unknown split"),
    ({"options": {"brightest-pixel": {"offset": "x"}}}, "not a valid float"),
    ({"options": {"harris": {"k": 1}}}, "not in the run"),
])
def test_bad_input_is_a_usage_error_and_writes_nothing(registry, tmp_path, kwargs, text):
    kwargs = {"detectors": "brightest-pixel", "dataset": "dots", **kwargs}
    with pytest.raises(UsageError, match=text):
        markerbench.run(out=tmp_path / "out", progress=False, **kwargs)
    assert not (tmp_path / "out" / "results.json").exists()


def test_unwritable_output_folder(registry, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(UsageError, match="not writable"):
        markerbench.run(detectors="brightest-pixel", dataset="dots", out=blocker / "sub", progress=False)


def test_rerun_replaces_results_atomically(registry, tmp_path):
    small_run(tmp_path, "brightest-pixel", fps=False)
    small_run(tmp_path, "brightest-pixel", fps=False, n=100)
    out = tmp_path / "out"
    assert json.loads((out / "results.json").read_text())["results"][0]["n_samples"] == 100
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    cache = np.load(out / "predictions" / "brightest-pixel__dots__test.npy")
    assert len(cache) == 100 and cache["has_gt"].sum() == 50


def test_position_only_detectors_are_scored_on_positives_only(registry, tmp_path):
    row = small_run(tmp_path, "position-only", fps=False).rows[0]
    assert row["status"] == "ok" and row["n_samples"] == 100 and row["n_positive"] == 100
    assert row["rmse_px"] == 0.0 and row["recall"] == 1.0
    assert row["f1"] is None and row["accuracy"] is None and row["precision"] is None and "position-only" in row["note"]
    again = rescore(tmp_path / "out").rows[0]
    assert again["rmse_px"] == 0.0 and again["f1"] is None


def test_fixed_size_detectors_are_matched_to_the_dataset_image_size(tmp_path):
    import fake_plugins
    from markerbench.api import resolve_detectors
    from markerbench.plugins import build_registry

    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin(), fake_plugins.Only24Plugin()])
    dots = reg.build_dataset("dots")  # 16x16 images, but no declared size: anything goes
    assert "needs-24" in [d.name for d in resolve_detectors("all", reg, "patch", image_shape=dots.image_shape)]
    easy = reg.build_dataset("synthetic-easy")
    assert easy.image_shape == (24, 24)
    assert "needs-24" in [d.name for d in resolve_detectors("all", reg, "patch", image_shape=(24, 24))]
    assert "needs-24" not in [d.name for d in resolve_detectors("all", reg, "patch", image_shape=(64, 64))]
    with pytest.raises(UsageError, match="takes 24x24 images; the dataset's are 64x64"):
        resolve_detectors("needs-24", reg, "patch", image_shape=(64, 64))
