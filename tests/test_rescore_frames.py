"""Frame runs keep a predictions cache, so `markerbench report` rescores them like patch runs."""

from __future__ import annotations

import pytest

import markerbench
from markerbench.api import rescore
from markerbench.running.predictions import frame_cache_name, read_frame_cache

pytest.importorskip("markerbench_opencv")

KEYS = ("n_samples", "n_positive", "rmse_px", "rmse_axis_px", "median_err_px", "precision", "recall", "f1", "ap",
        "threshold", "loc_auc", "bias_x_px", "bias_y_px")


def test_frame_run_rescored_from_its_cache_is_identical(tmp_path):
    res = markerbench.run(detectors="shi-tomasi-subpix", dataset="secchi-frames", n=4, tune_n=3, fps=False,
                          out=tmp_path, progress=False)
    (row,) = res.rows
    assert row["status"] == "ok" and row["n_positive"] > 0
    cache = tmp_path / "predictions" / frame_cache_name("shi-tomasi-subpix", "secchi-frames", "test")
    frames = read_frame_cache(cache)
    assert len(frames) == 4 and sum(len(f.true_xy) for f in frames) == row["n_positive"]
    again = rescore(tmp_path)
    (row2,) = again.rows
    for k in KEYS:
        assert row2[k] == row[k], k
    # A tighter radius can only lose matches.
    tight = rescore(tmp_path, radius=0.5)
    assert tight.rows[0]["recall"] <= row["recall"] and tight.rows[0]["radius_px"] == 0.5


def test_frame_rescore_without_cache_names_the_file(tmp_path):
    markerbench.run(detectors="shi-tomasi-subpix", dataset="secchi-frames", n=2, tune_n=2, fps=False, out=tmp_path,
                    progress=False)
    cache = tmp_path / "predictions" / frame_cache_name("shi-tomasi-subpix", "secchi-frames", "tune")
    cache.unlink()
    with pytest.raises(markerbench.errors.UsageError, match="predictions cache missing"):
        rescore(tmp_path)


def test_frame_rows_get_a_common_subset_rmse_over_the_same_true_points(tmp_path):
    res = markerbench.run(detectors="shi-tomasi-subpix,harris-subpix", dataset="secchi-frames", n=4, tune_n=3,
                          fps=False, out=tmp_path, progress=False)
    a, b = res.rows
    cov = res.doc["coverage"]["datasets"]
    (entry,) = [d for d in cov if d["dataset"] == "secchi-frames"]
    in_common = set(entry["rows_in_common"])
    for r in (a, b):
        assert r["rmse_axis_common_px"] is not None
        # A row in the common set is scored on exactly the common true points; one left out, on part of them.
        assert (r["n_common"] == entry["n_common"]) if r["detector"] in in_common else (r["n_common"] <= entry["n_common"])
        assert r["n_common"] <= r["n_tp"]
    assert 0 < entry["n_common"] <= min(a["n_tp"], b["n_tp"])
