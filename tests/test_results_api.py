"""The notebook-facing API: Results' one-line repr and HTML table, numeric interval columns,
intervals without ``out``, the real signature of ``markerbench.run``, and the shipped type
marker and schemas."""

from __future__ import annotations

import inspect
import json
import pydoc
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest

import markerbench
from markerbench import schemas
from markerbench.results import Results, results_frame, write_results_csv

ROOT = Path(__file__).resolve().parents[1]


def _row(detector: str, **kw) -> dict:
    row = {"detector": detector, "dataset": "dots", "split": "test", "n_samples": 100, "n_positive": 50,
           "rmse_px": None, "rmse_axis_px": None, "median_err_px": None, "p95_err_px": None, "precision": None,
           "recall": None, "f1": None, "accuracy": None, "threshold": None, "fps_single": None, "fps_batch": None,
           "status": "ok", "error": None}
    row.update(kw)
    return row


@pytest.fixture()
def doc() -> dict:
    return {
        "markerbench_version": "0.1.0", "config": {"dataset": "dots", "n": 2000},
        "datasets": [{"name": "dots"}],
        "results": [
            _row("harris", rmse_px=0.2, rmse_axis_px=0.1414, f1=0.9, accuracy=0.91, fps_single=1200.0,
                 rmse_px_ci=[0.18, 0.23], f1_ci=[0.88, 0.92]),
            _row("a<b>", rmse_px=0.1, rmse_axis_px=0.0707, f1=0.95, accuracy=0.96, rmse_px_ci=[0.09, 0.11],
                 f1_ci=None),
            _row("oracle-seeded", rmse_px=0.01, rmse_axis_px=0.007, oracle=True),
            _row("sift", status="failed", error="DetectorError: boom"),
        ],
    }


def test_repr_is_one_line_with_dataset_n_counts_and_best_row(doc):
    text = repr(Results(doc))
    assert "\n" not in text
    # The oracle row is more precise, but the best row is the best fair one.
    assert text == "<Results dots n=2,000: 3 ok, 1 failed; best rmse_axis a<b> 0.0707 px>"
    assert repr(Results({**doc, "results": [doc["results"][-1]]})).endswith("0 ok, 1 failed; no rmse_axis>")


def test_repr_html_is_a_compact_escaped_table(doc):
    page = Results(doc)._repr_html_()
    assert page.startswith("<table>") and page.endswith("</table>")
    assert page.count("<tr") == 1 + len(doc["results"])  # header + one per row
    assert "a&lt;b&gt;" in page and "a<b>" not in page  # names are escaped
    assert "0.0707" in page and "1,200" in page and "failed: DetectorError: boom" in page and "†oracle" in page
    assert '<tr style="font-weight:bold"><td>a&lt;b&gt;</td>' in page  # the best fair row stands out


def test_intervals_are_numeric_lo_hi_columns_in_pandas_and_csv(doc, tmp_path):
    df = Results(doc).to_pandas()
    assert not [c for c in df.columns if c.endswith("_ci")]
    assert df["rmse_px_lo"].tolist()[:2] == [0.18, 0.09] and df["rmse_px_hi"].tolist()[:2] == [0.23, 0.11]
    assert df["rmse_px_lo"].dtype == float and df["f1_hi"].isna().tolist() == [False, True, True, True]
    cols = list(df.columns)
    assert cols.index("rmse_px_hi") == cols.index("rmse_px_lo") + 1  # side by side, where *_ci was
    write_results_csv(tmp_path / "results.csv", doc)
    csv = pd.read_csv(tmp_path / "results.csv")
    assert list(csv.columns) == list(results_frame(doc).columns) == cols
    assert csv["f1_lo"].dtype == float and csv["f1_lo"].tolist()[0] == 0.88
    # results.json keeps the pairs for compatibility.
    assert Results(doc).doc["results"][0]["rmse_px_ci"] == [0.18, 0.23]


def test_run_without_out_still_has_intervals_and_comparisons(registry, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = markerbench.run(detectors="brightest-pixel,position-only", dataset="dots", n=100, tune_n=50, fps=False,
                          bootstrap=50, progress=False, options={"brightest-pixel": {"offset": 0.3}})
    for row in res.rows:
        lo, hi = row["rmse_px_ci"]
        assert lo <= row["rmse_px"] <= hi and row["recall_ci"] is not None
    pair = next(c for c in res.doc["comparisons"] if c["metric"] == "rmse_px")
    assert {pair["a"], pair["b"]} == {"brightest-pixel", "position-only"} and pair["winner"] == "position-only"
    assert res.doc["bootstrap"]["resamples"] == 50
    assert {"rmse_px_lo", "rmse_px_hi", "f1_lo", "f1_hi"} <= set(res.to_pandas().columns)
    assert list(tmp_path.iterdir()) == []  # nothing written anywhere visible


def test_help_shows_the_real_signature():
    params = list(inspect.signature(markerbench.run).parameters)
    assert params[:3] == ["detectors", "dataset", "split"] and "out" in params and "baseline" in params
    text = pydoc.render_doc(markerbench.run, renderer=pydoc.plaintext)
    assert "run(detectors" in text and "out: 'str | Path | None' = None" in text
    assert "Run detectors on a dataset split" in text


def test_py_typed_and_schemas_ship_as_package_data():
    jsonschema = pytest.importorskip("jsonschema")
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    assert resources.files("markerbench").joinpath("py.typed").is_file()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    shipped = data["tool"]["setuptools"]["package-data"]["markerbench"]
    assert "py.typed" in shipped and "schemas/*.json" in shipped
    assert any(d.startswith("jsonschema") for d in data["project"]["optional-dependencies"]["test"])
    for name in ("results", "sweep"):
        schema = schemas.load(name)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schemas.load()["properties"]["schema"] == {"const": markerbench.results.SCHEMA}


def test_results_roundtrip_through_a_folder(doc, tmp_path, monkeypatch):
    import markerbench.results as results_module

    monkeypatch.setattr(results_module, "PRESENTERS", [])  # stored only: the report writer is tested elsewhere
    out = Results(doc).write(tmp_path / "run")
    again = Results.load(out)
    assert again.doc["schema"] == results_module.SCHEMA and again.run_id and again.rows == Results(doc).rows
    assert json.loads((out / "results.json").read_text())["run_id"] == again.run_id
    assert repr(again) == repr(Results(doc))
