"""Issue 7: option search on the tune split, options files, bootstrap intervals, paired
comparisons, protocol notes and the error-analysis figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fake_plugins
import markerbench
from markerbench import Option, hookimpl
from markerbench.commands.cli import main
from markerbench.plugins import build_registry, set_registry
from markerbench.running.predictions import PATCH_DTYPE
from markerbench.workflows.tuning import RecordingDataset, candidates, load_options, tune
from markerbench.scoring.uncertainty import _Row, bootstrap, compare


class TunableBrightest(fake_plugins.BrightestPixel):
    """Brightest pixel, off by ``offset`` px: the search should find offset 0."""

    name = "tunable-brightest"
    description = "brightest pixel with a tunable offset"
    options = {"offset": Option(0.7, "added to x and y", float, search=[0.0, 0.7, 1.5]),
               "batch_size": Option(64, "speed only", int, search=[32, 64])}


class _Plugin:
    @hookimpl
    def register_detectors(self):
        return [TunableBrightest]


@pytest.fixture
def reg():
    r = build_registry(extra_plugins=[fake_plugins.GoodPlugin(), _Plugin()])
    set_registry(r)
    yield r
    set_registry(None)


class _NoTest(RecordingDataset):
    def iter_chunks(self, split, *args, **kwargs):
        assert split != "test", "tuning read the test split"
        return super().iter_chunks(split, *args, **kwargs)


def test_tune_reads_only_the_tune_split_and_finds_the_best_option(reg, tmp_path):
    ds = _NoTest(reg.build_dataset("dots"))
    doc = tune("tunable-brightest", dataset="dots", budget=10, tune_n=200, dataset_obj=ds, registry=reg,
               out=tmp_path / "opts.json")
    assert ds.requested and set(ds.requested) == {"tune"}
    assert doc["detectors"]["tunable-brightest"] == {"offset": 0.0}
    s = doc["search"]
    assert s["split"] == "tune" and s["half_a"] == [0, 100] and s["half_b"] == [100, 200]
    sc = s["scores"]["tunable-brightest"]
    assert sc["method"] == "grid" and sc["evaluated"] == 3  # batch_size is speed-only: not searched
    assert sc["best"]["rmse_px"] == 0.0 and sc["default"]["rmse_px"] == pytest.approx(0.7 * 2 ** 0.5)
    assert load_options(tmp_path / "opts.json")["detectors"] == doc["detectors"]


def test_random_search_is_seeded_and_starts_with_the_defaults(reg):
    cls = reg.detector_entry("harris").cls
    a, method, size = candidates(cls, 12, seed=3)
    b, _, _ = candidates(cls, 12, seed=3)
    c, _, _ = candidates(cls, 12, seed=4)
    assert method == "random" and size > 12 and a[0] == {} and len(a) == 12
    assert a == b and a != c
    assert len({json.dumps(x, sort_keys=True) for x in a}) == 12


def test_run_with_options_file_gives_default_and_tuned_rows(reg, tmp_path):
    opts = tmp_path / "opts.json"
    assert main(["tune", "--detectors", "tunable-brightest", "--dataset", "dots", "--tune-n", "200",
                 "--out", str(opts), "--quiet"]) == 0
    out = tmp_path / "run"
    assert main(["run", "--detectors", "tunable-brightest,brightest-pixel", "--dataset", "dots", "--n", "200",
                 "--tune-n", "100", "--no-fps", "--options", str(opts), "--out", str(out), "--quiet",
                 "--bootstrap", "200"]) == 0
    doc = json.loads((out / "results.json").read_text())
    rows = {(r["detector"], r["variant"]): r for r in doc["results"]}
    assert set(rows) == {("tunable-brightest", "default"), ("tunable-brightest", "tuned"),
                         ("brightest-pixel", "default")}
    tuned, default = rows[("tunable-brightest", "tuned")], rows[("tunable-brightest", "default")]
    assert tuned["options"]["offset"] == 0.0 and default["options"]["offset"] == 0.7
    assert tuned["display_name"] == "tunable-brightest (tuned)" and tuned["tuned_options"] == {"offset": 0.0}
    assert tuned["rmse_px"] == 0.0 and default["rmse_px"] > 0.9
    assert (out / "predictions" / "tunable-brightest@tuned__dots__test.npy").exists()
    assert doc["config"]["options_file"]["tuned"] == ["tunable-brightest"]
    md = (out / "report.md").read_text()
    assert "tunable-brightest (tuned)" in md and "Default vs tuned" in md and "Confidence intervals" in md
    assert "Option tuning" in md and "Pairwise comparisons" in md
    # The tuned detector is exactly right, the default always 0.99 px off: a win, not noise.
    c = [c for c in doc["comparisons"] if c["metric"] == "rmse_px" and {c["a_key"], c["b_key"]}
         == {"tunable-brightest", "tunable-brightest@tuned"}][0]
    assert c["winner"] == "tunable-brightest (tuned)"
    # --tuned-only drops the default variant; `markerbench report` rescoring keeps the variants apart.
    out2 = tmp_path / "run2"
    assert main(["run", "--detectors", "tunable-brightest", "--dataset", "dots", "--n", "100", "--tune-n", "100",
                 "--no-fps", "--options", str(opts), "--tuned-only", "--out", str(out2), "--quiet",
                 "--bootstrap", "0"]) == 0
    doc2 = json.loads((out2 / "results.json").read_text())
    assert [r["variant"] for r in doc2["results"]] == ["tuned"] and "comparisons" not in doc2
    assert main(["report", str(out)]) == 0
    again = json.loads((out / "results.json").read_text())
    assert [r["rmse_px"] for r in again["results"]] == [r["rmse_px"] for r in doc["results"]]


def test_bootstrap_intervals_contain_the_estimate_and_are_seeded(reg, tmp_path):
    import copy

    from markerbench.scoring.uncertainty import add_uncertainty

    out = tmp_path / "easy"
    res = markerbench.run(detectors="brightest-pixel,harris", dataset="synthetic-easy", n=400, tune_n=100,
                          fps=False, progress=False, out=out, bootstrap=200, bootstrap_seed=1)
    again = add_uncertainty(copy.deepcopy(res.doc), out / "predictions", 200, seed=1)
    other = add_uncertainty(copy.deepcopy(res.doc), out / "predictions", 200, seed=2)
    for r, r2, r3 in zip(res.rows, again["results"], other["results"]):
        for m in ("rmse_px", "rmse_axis_px", "median_err_px", "f1", "precision", "recall"):
            lo, hi = r[f"{m}_ci"]
            assert lo <= r[m] + 1e-9 and r[m] <= hi + 1e-9 and lo < hi, (r["detector"], m)
            assert r2[f"{m}_ci"] == r[f"{m}_ci"]
        assert r3["rmse_px_ci"] != r["rmse_px_ci"]
    assert again["comparisons"] == res.doc["comparisons"] and len(res.doc["comparisons"]) == 2
    assert res.doc["bootstrap"]["resamples"] == 200 and res.doc["bootstrap"]["seed"] == 1
    # error analysis from the same run
    for name in ("error_vs_scale", "error_vs_rotation", "error_vs_contrast", "bias_map_brightest-pixel",
                 "failures_brightest-pixel", "bias_map_harris", "failures_harris"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000, name
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "## Error analysis" in md and "plots/bias_map_brightest-pixel.png" in md
    assert "<h2>Error analysis</h2>" in html and html.count("data:image/png;base64,") >= 9
    assert "## Confidence intervals" in md and "## Pairwise comparisons" in md
    ea = res.doc["error_analysis"]
    assert ea["n_analysed"] == 400 and [r["key"] for r in ea["rows"]] == ["brightest-pixel", "harris"]
    p = res.doc["protocol"]
    for key in ("matching_radius_px", "threshold_rule", "rmse_definition", "coordinate_convention", "negatives",
                "oracle_rows", "threads", "tuning", "uncertainty"):
        assert key in p, key
    diffs = " ".join(p["paper_differences"])
    for phrase in ("per axis", "ground-truth gate", "0.5 px", "training data"):
        assert phrase in diffs, phrase


def _fake_row(name, err, called, has_gt, rng):
    n = has_gt.size
    rec = np.zeros(n, dtype=PATCH_DTYPE)
    rec["index"] = np.arange(n)
    rec["has_gt"] = has_gt
    rec["gt_x"] = np.where(has_gt, 10.0, np.nan)
    rec["gt_y"] = np.where(has_gt, 10.0, np.nan)
    ang = rng.uniform(0, 2 * np.pi, n)
    rec["has_pred"] = True
    rec["x"] = np.where(has_gt, 10.0, 5.0) + err * np.cos(ang)
    rec["y"] = np.where(has_gt, 10.0, 5.0) + err * np.sin(ang)
    rec["score"] = np.where(called, 1.0, 0.0)
    return _Row({"detector": name, "dataset": "toy", "split": "test", "threshold": 0.5, "status": "ok"}, rec, 4.0)


def test_paired_comparison_separates_noise_from_a_real_difference():
    rng = np.random.default_rng(0)
    n = 2000
    has_gt = np.arange(n) % 2 == 0
    err = np.abs(rng.normal(0, 0.3, n))
    called = np.where(has_gt, rng.random(n) < 0.95, rng.random(n) < 0.05)
    a = _fake_row("a", err, called, has_gt, np.random.default_rng(1))
    a2 = _fake_row("a-jitter", err * (1 + 1e-4 * rng.standard_normal(n)), called, has_gt, np.random.default_rng(1))
    worse_called = np.where(has_gt, rng.random(n) < 0.75, rng.random(n) < 0.2)
    bad = _fake_row("bad", err * 3, worse_called, has_gt, np.random.default_rng(2))
    rows = [a, a2, bad]
    boot = bootstrap(rows, 400, seed=0)
    verdicts = {(c["metric"], c["a"], c["b"]): c for c in compare(rows, boot)}
    for metric in ("rmse_px", "f1"):
        assert verdicts[(metric, "a", "a-jitter")]["verdict"] == "inside the noise"
        assert verdicts[(metric, "a", "bad")]["verdict"] == "A better"
        assert verdicts[(metric, "a", "bad")]["winner"] == "a"
        assert verdicts[(metric, "a-jitter", "bad")]["verdict"] == "A better"
    assert verdicts[("rmse_px", "a", "bad")]["ci"][1] < 0 < verdicts[("f1", "a", "bad")]["ci"][0]


def test_paper_differences_listed_for_mapped_rows(reg, tmp_path):
    out = tmp_path / "h"
    res = markerbench.run(detectors="corner-subpix,corner-subpix-oracle", dataset="synthetic-easy", n=200,
                          tune_n=100, fps=False, progress=False, out=out, bootstrap=50)
    assert "rounded TRUE position" in " ".join(res.doc["protocol"]["paper_differences"])
    assert "corner-subpix-oracle" in res.doc["protocol"]["oracle_rows"]
    assert not any("corner-subpix-oracle" in (c["a"], c["b"]) for c in res.doc["comparisons"])
    assert "Differences from the paper's protocol" in (out / "report.md").read_text()
