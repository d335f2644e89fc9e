"""markerbench compare: deltas, the regression gate (exit 0/1/2) and environment warnings."""

from __future__ import annotations

import copy
import json
import shutil

import pytest

import markerbench
from markerbench.commands.cli import main
from markerbench.workflows.compare import FPS_KEYS, Tolerances, compare, environment_diff


def _run(out, fps=True):
    return markerbench.run(detectors="shi-tomasi,harris,corner-subpix-oracle", dataset="synthetic-easy", n=200,
                           tune_n=100, timing_n=64, repeats=3, fps=fps, out=out, progress=False,
                           bootstrap=0)


@pytest.fixture(scope="module")
def base_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "base"
    _run(out)
    return out


def _edit(src, dst, fn):
    shutil.copytree(src, dst)
    doc = json.loads((dst / "results.json").read_text())
    fn(doc)
    (dst / "results.json").write_text(json.dumps(doc))
    return dst


def test_rerun_passes(tmp_path, base_dir, capsys):
    _run(tmp_path / "again", fps=False)  # the same command again (no timing: FPS is not gated without it)
    assert main(["compare", str(base_dir), str(tmp_path / "again")]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "harris" in out


@pytest.mark.parametrize("what, text", [
    ("rmse", "rmse_px"),
    ("f1", "f1 "),
    ("fps", "/ shi-tomasi ratio"),
    ("failed", "failed in NEW"),
    ("missing", "missing from NEW"),
])
def test_degraded_results_fail_the_gate(tmp_path, base_dir, capsys, what, text):
    def degrade(doc):
        row = next(r for r in doc["results"] if r["detector"] == "harris")
        if what == "rmse":
            row["rmse_px"] *= 1.5
        elif what == "f1":
            row["f1"] -= 0.05
        elif what == "fps":
            _halve_ratios(row)  # the absolute rates and the paired ratios the run timed them with
        elif what == "failed":
            row.update(status="failed", error="RuntimeError: boom", rmse_px=None, f1=None)
        elif what == "missing":
            doc["results"].remove(row)

    new = _edit(base_dir, tmp_path / "new", degrade)
    md = tmp_path / "cmp.md"
    # A row in one run only is gated only when asked (by default it is listed).
    same = ["--require-same-rows"] if what == "missing" else []
    assert main(["compare", str(base_dir), str(new), "--markdown", str(md), *same]) == 1
    out = capsys.readouterr().out
    assert "REGRESSION" in out and text in out and "FAIL" in out
    assert "FAIL" in md.read_text() and "harris" in md.read_text()


def test_tolerances_are_configurable_and_oracle_rows_flagged(tmp_path, base_dir):
    def degrade(doc):
        for r in doc["results"]:
            r["rmse_px"] *= 1.05  # inside the default 10 %
            r["f1"] -= 0.005
    new = _edit(base_dir, tmp_path / "new", degrade)
    assert main(["compare", str(base_dir), str(new)]) == 0
    assert main(["compare", str(base_dir), str(new), "--rmse-rel", "0.01"]) == 1
    assert main(["compare", str(base_dir), str(new), "--f1-abs", "0.001"]) == 1
    doc = json.loads((base_dir / "results.json").read_text())
    res = compare(doc, json.loads((new / "results.json").read_text()))
    oracle = [r for r in res.rows if r.detector == "corner-subpix-oracle"]
    assert oracle and oracle[0].oracle and any("oracle" in n for n in oracle[0].notes)


def test_new_rows_are_not_regressions_and_baseline_cancels_machine_speed(base_dir):
    doc = json.loads((base_dir / "results.json").read_text())
    new = copy.deepcopy(doc)
    extra = copy.deepcopy(new["results"][0])
    extra.update(detector="hsmt4ft")
    new["results"].append(extra)
    for r in new["results"]:  # a machine twice as slow: every FPS halves, ratios unchanged
        r["fps_single"] /= 2
        r["fps_batch"] /= 2
    res = compare(doc, new)
    assert res.ok, res.regressions
    assert res.added == ["hsmt4ft on synthetic-easy (test)"]


def test_environment_difference_is_a_warning_naming_it(tmp_path, base_dir, capsys):
    def other_machine(doc):
        doc["environment"]["opencv"] = "4.0.0"
        doc["environment"]["cpu"] = "Some Other CPU"
        doc["environment"]["plugins"] = [p | {"version": "9.9"} if p["name"] == "markerbench-opencv" else p
                                         for p in doc["environment"]["plugins"]]
    new = _edit(base_dir, tmp_path / "new", other_machine)
    assert main(["compare", str(base_dir), str(new)]) == 0
    err = capsys.readouterr().err
    assert "environments differ" in err and "opencv" in err and "cpu" in err and "markerbench-opencv" in err
    assert environment_diff({"numpy": "1"}, {"numpy": "1"}) == []


def test_missing_folder_is_usage_error(tmp_path, base_dir, capsys):
    assert main(["compare", str(base_dir), str(tmp_path / "nope")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["compare", str(tmp_path / "empty"), str(base_dir)]) == 2


def test_allow_missing(tmp_path, base_dir):
    new = _edit(base_dir, tmp_path / "new", lambda d: d["results"].pop())
    assert main(["compare", str(base_dir), str(new), "--allow-missing"]) == 0  # the former flag, now the default
    res = compare(json.loads((base_dir / "results.json").read_text()),
                  json.loads((new / "results.json").read_text()), Tolerances())
    assert res.missing and res.ok
    assert not compare(json.loads((base_dir / "results.json").read_text()),
                       json.loads((new / "results.json").read_text()), Tolerances(require_same_rows=True)).ok


def _halve_ratio(row):
    row["fps_single"] /= 2
    if row.get("fps_single_ratio") is not None:
        row["fps_single_ratio"] /= 2


def test_confirm_fps_keeps_only_reproduced_throughput_regressions(base_dir):
    from markerbench.workflows.compare import confirm_fps

    doc = json.loads((base_dir / "results.json").read_text())
    new = copy.deepcopy(doc)
    harris = next(r for r in new["results"] if r["detector"] == "harris")
    _halve_ratio(harris)
    harris["rmse_px"] *= 1.5  # an accuracy regression is never re-timed away
    oracle = next(r for r in new["results"] if r["detector"] == "corner-subpix-oracle")
    _halve_ratio(oracle)
    res = compare(doc, new, Tolerances(fps_keys=FPS_KEYS))  # fps_single gated too, as it halved
    assert len(res.regressions) == 3
    base_ratio = {r.detector: r.fps_ratios["fps_single"][0] for r in res.rows}
    confirm_fps(res, {("harris", "synthetic-easy", "test"): {"fps_single": base_ratio["harris"] * 0.95},
                      ("corner-subpix-oracle", "synthetic-easy", "test"):
                          {"fps_single": base_ratio["corner-subpix-oracle"] * 0.5}})
    msgs = res.regressions
    assert len(msgs) == 2, msgs
    assert any("harris" in m and "rmse_px" in m for m in msgs)
    assert any("corner-subpix-oracle" in m and "confirmed on re-timing" in m for m in msgs)
    assert any("harris" in n and "not reproduced" in n for n in res.retimed)


def _halve_ratios(row):
    for key in ("fps_single", "fps_batch"):
        row[key] /= 2
        if row.get(f"{key}_ratio") is not None:
            row[f"{key}_ratio"] /= 2


def _set_harris_ratio(doc, ratio):
    """harris's fps := ratio x shi-tomasi's (the pair runs the same OpenCV call: real ratio ~1)."""
    rows = {r["detector"]: r for r in doc["results"]}
    for key in ("fps_single", "fps_batch"):
        rows["harris"][key] = rows["shi-tomasi"][key] * ratio
        rows["harris"].pop(f"{key}_ratio", None)


def test_compare_retime_reruns_the_timing(tmp_path, base_dir, capsys):
    base = _edit(base_dir, tmp_path / "base", lambda doc: _set_harris_ratio(doc, 1.0))
    # NEW's harris row looks 3x slower than it is (a load burst): re-timing it clears it.
    noisy = _edit(base, tmp_path / "noisy", lambda doc: _set_harris_ratio(doc, 0.33))
    assert main(["compare", str(base), str(noisy)]) == 1
    capsys.readouterr()
    assert main(["compare", str(base), str(noisy), "--retime"]) == 0
    out = capsys.readouterr().out
    assert "not reproduced" in out and "PASS" in out

    # BASE claims harris ran 4x faster than shi-tomasi: NEW (about 1x) regresses, and so does the re-timing.
    fast = _edit(base, tmp_path / "fast-base", lambda doc: _set_harris_ratio(doc, 4.0))
    assert main(["compare", str(fast), str(base), "--retime"]) == 1
    out = capsys.readouterr().out
    assert "confirmed on re-timing" in out and "FAIL" in out


def test_compare_default_baseline_is_runs(tmp_path, base_dir, capsys):
    """No --baseline: the rule of `markerbench run` over BASE's detectors, so its own paired ratios are compared."""
    from markerbench.commands.cli import build_parser
    from markerbench.commands.compare import default_baseline

    doc = json.loads((base_dir / "results.json").read_text())
    assert doc["config"]["baseline_detector"] == "shi-tomasi"  # run's rule: no corner-subpix, the first detector
    assert default_baseline(doc) == doc["config"]["baseline_detector"]
    # The baseline is what the detector class declares (recorded on its rows), never a name in core code.
    with_cs = {"results": [{"detector": "harris"}, {"detector": "corner-subpix", "default_baseline": True}]}
    assert default_baseline(with_cs) == "corner-subpix" and default_baseline({"results": []}) is None
    assert default_baseline({"results": [{"detector": "harris"}, {"detector": "corner-subpix"}]}) == "harris"
    parser = build_parser()
    run_default = parser.parse_args(["run"]).baseline
    assert run_default is None and parser.parse_args(["compare", "a", "b"]).baseline == run_default
    out = tmp_path / "cmp.json"
    assert main(["compare", str(base_dir), str(base_dir), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["tolerances"]["baseline_detector"] == "shi-tomasi"
    assert main(["compare", str(base_dir), str(base_dir), "--baseline", "harris", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["tolerances"]["baseline_detector"] == "harris"
