"""Adding a metric is one table entry and one function: the scorer, results, compare and the report pick it up."""

from __future__ import annotations

import json

import pytest

import markerbench
from markerbench.scoring import table
from markerbench.workflows.compare import compare

pytest.importorskip("markerbench_opencv")


def _max_abs_bias(t: table.Tally) -> float | None:
    return max(abs(t.sum_dx), abs(t.sum_dy)) / t.tp if t.tp else None


@pytest.fixture
def extra_metric():
    m = table.Metric("max_abs_bias_px", "px", "lower", table.BOTH,
                     "the larger of |bias_x_px| and |bias_y_px| (a test metric)", _max_abs_bias)
    table.register(m)
    try:
        yield m
    finally:
        table.unregister(m.name)


def test_one_entry_and_one_function_reach_every_reader(tmp_path, extra_metric):
    res = markerbench.run(detectors="corner-subpix", n=200, tune_n=100, fps=False, out=tmp_path, progress=False,
                          bootstrap=0)
    (row,) = res.rows
    # The scorer computed it (from the same tally as the bias metrics) ...
    assert row["max_abs_bias_px"] == pytest.approx(max(abs(row["bias_x_px"]), abs(row["bias_y_px"])))
    # ... results.json and results.csv carry it ...
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["results"][0]["max_abs_bias_px"] == row["max_abs_bias_px"]
    assert "max_abs_bias_px" in (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    # ... the report's metric definitions list it ...
    md = (tmp_path / "report.md").read_text()
    assert "(a test metric)" in md and "`max_abs_bias_px`" in md
    # ... and compare shows its delta (compare reads the table when it is imported: check the live table).
    assert "max_abs_bias_px" in table.compared()
    worse = json.loads(json.dumps(doc))
    worse["results"][0]["max_abs_bias_px"] = row["max_abs_bias_px"] + 0.5
    c = compare(doc, worse)
    base, new, delta = c.rows[0].deltas["max_abs_bias_px"]
    assert delta == pytest.approx(0.5)


def test_names_must_be_new():
    with pytest.raises(ValueError, match="already in the table"):
        table.register(table.Metric("rmse_px", "px", "lower", table.BOTH, "again"))
