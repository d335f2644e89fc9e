"""The main job's robustness table: real runs at a few conditions, one sentence each."""

from __future__ import annotations

import json

import pytest

from markerbench.workflows import robustness as rb

pytest.importorskip("markerbench_opencv")


def test_robustness_runs_each_condition_and_names_the_best(tmp_path):
    conds = (rb.Condition("blur σ 2 px", "synthetic-controlled", {"blur": 2.0}),
             rb.Condition("noise σ 20", "synthetic-controlled", {"noise": 20.0}))
    easy = {"results": [
        {"detector": "shi-tomasi", "status": "ok", "f1": 0.9, "rmse_axis_px": 0.7, "rmse_axis_common_px": 0.7},
        {"detector": "corner-subpix", "status": "ok", "f1": 0.98, "rmse_axis_px": 0.07, "rmse_axis_common_px": 0.07},
    ]}
    summary = rb.run_robustness(["shi-tomasi", "corner-subpix"], tmp_path, easy=easy, n=300, tune_n=200,
                                bootstrap=100, progress=False, conditions=conds)
    assert summary["easy_best"] == "corner-subpix"
    assert [c["label"] for c in summary["conditions"]] == ["blur σ 2 px", "noise σ 20"]
    for c in summary["conditions"]:
        rows = {r["detector"]: r for r in c["rows"]}
        assert set(rows) == {"shi-tomasi", "corner-subpix"}
        # Both rows' common RMSE is over the same positives.
        assert rows["shi-tomasi"]["n_common"] == rows["corner-subpix"]["n_common"] == c["n_common"] > 0
        best = min(rows.values(), key=lambda r: r["rmse_axis_common_px"])
        assert c["sentence"].startswith(f"At {c['label']}, {best['detector']} is the most accurate")
        assert "samples both matched it is" in c["sentence"] and "95 % CI" in c["sentence"]
        assert ("same winner as on the easy set" in c["sentence"]) == (best["detector"] == "corner-subpix")
        point = tmp_path / "robustness" / rb.Condition(c["label"], c["dataset"], c["options"]).slug
        assert (point / "results.json").exists()
        # A point's folder keeps its tables and summary plots; the full figure set is left out.
        plots = {p.name for p in (point / "plots").iterdir()}
        assert "error_distribution.png" in plots
        assert not any(name.startswith(("bias_map_", "failures_", "error_vs_", "localisation_recall")) for name in plots)
        assert "--all-figures" in (point / "report.md").read_text()
    md = (tmp_path / "robustness.md").read_text()
    assert "| shi-tomasi |" in md and "blur σ 2 px" in md
    # The efficiency table: one number per detector and condition, from the rows' own efficiency.
    eff = md.split("Efficiency:")[1].split("| condition |")[0]
    want = next(r for r in summary["conditions"][0]["rows"] if r["detector"] == "corner-subpix")["efficiency"]
    assert want is not None and f"| corner-subpix | {want:.3f} |" in eff
    assert json.loads((tmp_path / "robustness.json").read_text())["n"] == 300


def test_best_row_skips_low_recall_oracle_and_position_only_rows():
    doc = {"results": [
        {"detector": "a", "status": "ok", "f1": 0.5, "low_recall": True, "rmse_axis_common_px": 0.01},
        {"detector": "b", "status": "ok", "f1": 0.9, "oracle": True, "rmse_axis_common_px": 0.02},
        {"detector": "c", "status": "ok", "f1": 0.9, "rmse_axis_common_px": 0.30},
        {"detector": "d", "status": "ok", "f1": 0.95, "rmse_axis_common_px": 0.20},
        {"detector": "e", "status": "failed", "f1": None, "rmse_axis_common_px": None},
    ]}
    assert rb.best_row(doc) == "d"


def test_a_tiny_gap_is_written_with_its_digits_not_as_zero():
    from markerbench.workflows.robustness import _px

    assert _px(0.0209) == "0.0209"
    assert _px(1.23e-5) == "1.2e-05"
    assert _px(-4e-6) == "-4.0e-06"
    assert _px(0.0) == "0.0000"


def test_report_all_figures_draws_what_a_robustness_point_left_out(tmp_path):
    from markerbench.api import rescore, run

    out = tmp_path / "point"
    run(detectors="shi-tomasi,corner-subpix", dataset="synthetic-controlled", dataset_options={"blur": 1.0},
        n=200, tune_n=100, fps=False, bootstrap=0, progress=False, out=out, all_figures=False)
    before = {p.name for p in (out / "plots").iterdir()}
    assert not any(name.startswith(("localisation_recall", "error_vs_", "bias_map_")) for name in before)
    rescore(out, all_figures=True)
    after = {p.name for p in (out / "plots").iterdir()}
    assert "localisation_recall.png" in after
    assert any(name.startswith("error_vs_") for name in after)
    assert any(name.startswith("bias_map_") for name in after) and any(n.startswith("failures_") for n in after)
    assert "--all-figures" not in (out / "report.md").read_text()


def test_the_sentence_says_higher_when_the_pair_flips_the_common_subset_order():
    # best on the common positives, but 0.02 px per axis worse on the samples both matched
    doc = {"results": [
        {"detector": "best", "status": "ok", "f1": 0.99, "rmse_axis_common_px": 0.10, "n_common": 200},
        {"detector": "second", "status": "ok", "f1": 0.99, "rmse_axis_common_px": 0.12, "n_common": 200},
    ], "comparisons": [{"metric": "rmse_px", "a": "best", "b": "second", "delta": 0.02 * 2 ** 0.5,
                        "ci": [-0.05 * 2 ** 0.5, 0.09 * 2 ** 0.5], "winner": None, "n_both": 240}]}
    text = rb.sentence("noise σ 20", doc, None)
    assert "best is the most accurate" in text
    assert "0.0200 px per axis higher" in text and "-" not in text.split("higher")[0].split("is ")[-1]
    assert "inside the noise" in text
