"""Reports from a results dict: every file written, self-contained HTML, flags and paper values."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest

from markerbench.reporting import write_reports
from markerbench.reporting.tables import DESIGN_COLUMNS

ERROR_TEXT = "DetectorError: sift returned non-finite coordinates | on sample 17"


def _row(detector: str, **kw):
    row = {
        "detector": detector, "dataset": "synthetic-easy", "split": "test", "n_samples": 200,
        "n_positive": 100, "rmse_px": None, "rmse_axis_px": None, "median_err_px": None,
        "p95_err_px": None, "precision": None, "recall": None, "f1": None, "accuracy": None,
        "threshold": None, "fps_single": None, "fps_batch": None, "status": "ok", "error": None,
        "plugin": "markerbench-opencv", "plugin_version": "0.1.0", "description": f"{detector} corners",
        "options": {}, "oracle": False, "constant_score": False, "n_tp": None, "n_fp": None,
        "n_fn": None, "n_tn": None, "threads": 2, "fps_single_iqr": None, "fps_batch_iqr": None,
        "batch_size": None,
    }
    row.update(kw)
    return row


@pytest.fixture()
def results():
    return {
        "markerbench_version": "0.1.0",
        "created": "2024-05-01T12:00:00+00:00",
        "environment": {
            "python": "3.11.2", "numpy": "2.4.6", "opencv": "4.10.0", "onnxruntime": None, "torch": None,
            "cpu": "AMD EPYC (2 cores)", "threads": 2, "git_commit": "507d2e6", "platform": "Linux-x86_64",
            "plugins": [{"name": "markerbench-opencv", "version": "0.1.0"}],
        },
        "config": {"command": "markerbench run --n 200", "detectors": ["shi-tomasi", "corner-subpix-oracle", "sift"],
                   "dataset": "synthetic-easy", "split": "test", "n": 200, "tune_n": 200, "seed": None,
                   "threads": 2, "fps": True},
        "datasets": [{"name": "synthetic-easy", "version": "1", "seed": 0, "mode": "patch", "options": {}}],
        "protocol": {"matching_radius_px": 4.0, "threshold_rule": "max F1 on tune, applied on test",
                     "rmse_definition": "rmse_axis_px = sqrt(mean(d²)) over both axes",
                     "coordinate_convention": "origin at the centre of the top-left pixel",
                     "negatives": "as many as positives", "timing": "median of 5 repeats after warm-up",
                     "accuracy_definition": "marker/no-marker decision right"},
        "results": [
            _row("shi-tomasi", rmse_px=1.0607, rmse_axis_px=0.75, median_err_px=0.8, p95_err_px=2.1,
                 precision=0.9, recall=0.85, f1=0.874, accuracy=0.88, threshold=0.0213, fps_single=51234.7,
                 fps_batch=50999.1, fps_single_iqr=812.0, fps_batch_iqr=700.0, batch_size=256,
                 options={"quality": 0.01, "block": 3}, n_tp=85, n_fp=9, n_fn=15, n_tn=91, paper_row="Shi-Tomasi"),
            _row("corner-subpix-oracle", rmse_px=0.535, rmse_axis_px=0.378, median_err_px=0.4, p95_err_px=1.0,
                 precision=0.86, recall=0.9, f1=0.88, accuracy=0.85, threshold=96.8, fps_single=39000.0,
                 fps_batch=38000.0, oracle=True, paper_row="cornerSubPix"),
            _row("sift", status="failed", error=ERROR_TEXT, n_samples=None, n_positive=None, threads=None,
                 paper_row="SIFT"),
        ],
    }


@pytest.fixture()
def errors():
    rng = np.random.default_rng(0)
    return {
        "shi-tomasi|synthetic-easy": np.abs(rng.normal(0, 1.0, 85)),
        "corner-subpix-oracle|synthetic-easy": np.abs(rng.normal(0, 0.5, 90)),
    }


FILES = ("results.csv", "report.md", "report.html", "plots/error_distribution.png",
         "plots/accuracy_vs_throughput.png")


def test_write_reports_writes_every_file(tmp_path, results, errors):
    written = write_reports(tmp_path, results, errors)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in written) == sorted(FILES)
    for name in FILES:
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "plots/error_distribution.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_markdown_content(tmp_path, results, errors):
    write_reports(tmp_path, results, errors)
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "| Detector | RMSE px (per-axis) | RMSE (paper) | F1 | F1 (paper) | Acc | Acc (paper) | FPS | FPS (paper) |" in md
    # shi-tomasi declares the paper's Shi-Tomasi row (recorded on its row); the oracle cornerSubPix.
    shi = next(line for line in md.splitlines() if line.startswith("| shi-tomasi |"))
    assert "0.75" in shi and "0.87" in shi and "0.88" in shi and "39,525" in shi and "51,235" in shi
    oracle_rows = [line for line in md.splitlines() if line.startswith("| corner-subpix-oracle †oracle |")]
    assert len(oracle_rows) >= 3  # Table I, all metrics, detectors: flagged in every table
    assert "24,630" in oracle_rows[0] and "0.378" in oracle_rows[0]
    assert "seeded with the rounded true position" in md
    # Oracle rows never get the best mark: shi-tomasi is the only fair competitor here.
    assert "**" not in oracle_rows[0]
    # The failed row: "failed" in the table, its message (pipe escaped) in the table and in full.
    sift = [line for line in md.splitlines() if line.startswith("| sift |")]
    assert "failed" in sift[0] and "2.72" in sift[0]  # Table I keeps the paper's values
    assert "on sample 17" in sift[1] and "coordinates \\| on sample" in sift[1]  # all metrics: status
    assert ERROR_TEXT in md
    assert "![Error distribution](plots/error_distribution.png)" in md
    assert "Matching radius" in md and "4 px" in md
    assert "507d2e6" in md and "markerbench-opencv" in md


def test_best_values_bold_among_fair_rows(tmp_path, results, errors):
    rows = results["results"]
    rows.insert(1, _row("harris", rmse_px=1.5, rmse_axis_px=1.06, f1=0.95, accuracy=0.9, fps_single=60000.0,
                        median_err_px=1.0, p95_err_px=3.0, precision=0.9, recall=0.99, threshold=0.001))
    write_reports(tmp_path, results, errors)
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    shi = next(line for line in md.splitlines() if line.startswith("| shi-tomasi |"))
    harris = next(line for line in md.splitlines() if line.startswith("| harris |"))
    assert "**0.750**" in shi and "**0.950**" in harris and "**60,000**" in harris
    assert "**0.874**" not in shi


def test_html_is_self_contained(tmp_path, results, errors):
    write_reports(tmp_path, results, errors)
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 2
    assert 'src="plots/' not in page and "<link" not in page
    # Only inline script (sorting, contents): nothing loaded or fetched.
    assert "<script src" not in page and "fetch(" not in page and "XMLHttpRequest" not in page
    assert "Table I layout" in page and "†oracle" in page
    assert "DetectorError: sift returned non-finite coordinates | on sample 17" in page


def test_csv_has_design_columns(tmp_path, results, errors):
    write_reports(tmp_path, results, errors)
    df = pd.read_csv(tmp_path / "results.csv")
    assert list(df.columns[: len(DESIGN_COLUMNS)]) == list(DESIGN_COLUMNS)
    assert len(df) == 3
    assert df.loc[df.detector == "sift", "status"].item() == "failed"
    assert df.loc[df.detector == "sift", "error"].item() == ERROR_TEXT
    assert np.isnan(df.loc[df.detector == "sift", "rmse_px"].item())
    assert df.loc[df.detector == "shi-tomasi", "options"].item() == '{"block":3,"quality":0.01}'
    assert "oracle" in df.columns and "fps_batch_iqr" in df.columns


def test_rewrite_replaces_atomically(tmp_path, results, errors):
    write_reports(tmp_path, results, errors)
    before = (tmp_path / "report.md").read_text(encoding="utf-8")
    changed = copy.deepcopy(results)
    changed["results"][0]["detector"] = "harris"
    write_reports(tmp_path, changed, {})
    after = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert after != before and "| harris |" in after
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


def test_no_fps_and_no_errors(tmp_path, results):
    for row in results["results"]:
        row["fps_single"] = row["fps_batch"] = None
    results["config"]["fps"] = False
    write_reports(tmp_path, results, {"shi-tomasi|synthetic-easy": np.array([])})
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "Not plotted" in md and "No true-positive errors" in md
    assert (tmp_path / "plots/accuracy_vs_throughput.png").stat().st_size > 0


def test_plots_are_deterministic(tmp_path, results, errors):
    write_reports(tmp_path / "a", results, errors)
    write_reports(tmp_path / "b", results, errors)
    for name in FILES:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_number_formatting():
    from markerbench.reporting import fmt
    from markerbench.reporting.markdown import escape

    assert fmt.rmse(0.0861) == "0.0861" and fmt.rmse(0.75) == "0.750" and fmt.rmse(None) == "—"
    assert fmt.ratio(0.99) == "0.990" and fmt.fps(47944.4) == "47,944" and fmt.threshold(96.8123) == "96.81"
    assert fmt.rmse(float("nan")) == "—" and fmt.fps_iqr(1000, 12, 32) == "1,000 (IQR 12, B=32)"
    assert escape("a|b\nc") == "a\\|b c"
