"""Coverage-aware accuracy: a precise detector that finds few markers is never called the best."""

from __future__ import annotations

import json
import math
import zlib

import numpy as np
import pytest

import markerbench
from markerbench import Detections, Detector
from markerbench.scoring import coverage, table
from markerbench.scoring.metrics import PatchPredictions, PatchScorer

pytest.importorskip("markerbench_opencv")


class FewButPrecise(Detector):
    """corner-subpix's answer on about a fifth of the images (chosen from the pixels), nothing elsewhere."""

    name = "few-but-precise"
    modes = frozenset({"patch"})
    description = "corner-subpix on ~20 % of images (test fake)"

    def __init__(self, **options):
        super().__init__(**options)
        self.inner = markerbench.get_detector("corner-subpix")

    def detect(self, image):
        if zlib.crc32(np.ascontiguousarray(image).tobytes()) % 5:
            return Detections.empty()
        return self.inner.detect(image)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("coverage")
    res = markerbench.run(detectors=[FewButPrecise(), "shi-tomasi"], dataset="synthetic-easy", n=600, tune_n=400,
                          fps=False, out=out, progress=False, bootstrap=200)
    return res, out


def _row(res, name):
    return next(r for r in res.rows if r["detector"] == name)


def test_low_recall_precise_row_is_not_bolded_best_or_called_better(run):
    res, out = run
    few, st = _row(res, "few-but-precise"), _row(res, "shi-tomasi")
    # The premise: the fake is far more precise on what it finds, and finds far less.
    assert few["rmse_axis_px"] < 0.5 * st["rmse_axis_px"]
    assert few["recall"] < 0.5 * st["recall"]
    assert few["low_recall"] and not st["low_recall"]
    # Not called better on RMSE in the paired comparison, which is on the samples both matched.
    rmse = [c for c in res.doc["comparisons"] if c["metric"] == "rmse_px"]
    assert len(rmse) == 1
    c = rmse[0]
    assert c["winner"] is None and c["verdict"] == "not called: low recall"
    assert 0 < c["n_both"] <= few["n_tp"]
    assert "few-but-precise is more precise" in c["note"]
    # Not bolded in the RMSE columns; the report says why.
    md = (out / "report.md").read_text()
    table_i = md.split("## Table I layout")[1].split("###")[0]
    few_line = next(line for line in table_i.splitlines() if line.startswith("| few-but-precise"))
    assert f"{few['rmse_axis_px']:.4f}"[:5] in few_line.split("|")[2]  # its (lowest) RMSE is shown ...
    assert "**" not in few_line.split("|")[2]  # ... but not bolded
    assert "Not marked best on an error metric: few-but-precise" in md


def test_common_subset_rmse_is_over_the_same_samples(run):
    res, _ = run
    few, st = _row(res, "few-but-precise"), _row(res, "shi-tomasi")
    doc = json.loads((run[1] / "results.json").read_text())
    cov = doc["coverage"]["datasets"][0]
    # The low-recall row does not define the common set (it would shrink it to what it found) ...
    assert cov["rows_in_common"] == ["shi-tomasi"] and cov["rows_left_out"] == ["few-but-precise"]
    assert st["n_common"] == cov["n_common"] == st["n_tp"]
    # ... and is scored on the common positives it matched.
    assert 0 < few["n_common"] <= min(few["n_tp"], st["n_common"])
    assert few["rmse_axis_common_px"] < st["rmse_axis_common_px"]


def _pred(dx: np.ndarray, dy: np.ndarray) -> PatchPredictions:
    n = len(dx)
    gt = np.full((n, 2), 10.0)
    return PatchPredictions(np.ones(n, bool), gt, np.ones(n, bool), gt + np.c_[dx, dy], np.ones(n))


def test_bias_and_localisation_recall_area():
    s = PatchScorer(0.5)
    s.update(_pred(np.full(100, 0.2), np.full(100, -0.05)))
    r = s.result()
    assert r["bias_x_px"] == pytest.approx(0.2, abs=1e-9) and r["bias_y_px"] == pytest.approx(-0.05, abs=1e-9)
    # Every error is sqrt(0.2^2 + 0.05^2) = 0.2062 px: the curve is 0 below it and 1 above it, so the
    # normalised area is the log-share of the grid above that error (to one grid step).
    e = math.hypot(0.2, 0.05)
    expect = math.log(4.0 / e) / math.log(4.0 / 1e-3)
    step = math.log(4.0 / 1e-3) / (len(table.LOC_GRID_PX) - 1) / math.log(4.0 / 1e-3)
    assert abs(r["loc_auc"] - expect) <= step
    # A perfect detector's area is 1; missing half the markers halves it.
    p = PatchScorer(0.5)
    p.update(_pred(np.zeros(10), np.zeros(10)))
    assert p.result()["loc_auc"] == pytest.approx(1.0)
    half = _pred(np.zeros(10), np.zeros(10))
    half.has_pred[:5] = False
    h = PatchScorer(0.5)
    h.update(half)
    assert h.result()["loc_auc"] == pytest.approx(0.5)


def test_bias_warning_names_the_pixel_convention():
    row = {"status": "ok", "bias_x_px": 0.5, "bias_y_px": 0.49, "n_tp": 10, "n_fp": 0, "f1": 1.0}
    (w,) = coverage.row_warnings(row)
    assert "pixel convention" in w
    assert coverage.row_warnings({**row, "bias_x_px": 0.01, "bias_y_px": 0.0}) == []
    silent = {"status": "ok", "n_tp": 0, "n_fp": 0, "f1": 0.0, "bias_x_px": None, "bias_y_px": None}
    assert "no detections" in coverage.row_warnings(silent)[0]
    wrong = {**silent, "n_fp": 30}
    assert "corner order" in coverage.row_warnings(wrong)[0]
