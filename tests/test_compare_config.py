"""markerbench compare says what changed: configuration and option differences (once each,
--strict: exit 2), rows in one run only (gated only with --require-same-rows), and what
was and was not gated on throughput. Hand-made run folders: nothing is run."""

from __future__ import annotations

import copy
import json

import pytest

from markerbench.commands.cli import main
from markerbench.workflows.compare import Tolerances, compare, default_baseline

CS_OPTIONS = {"seed": "shi-tomasi", "win_size": 5, "max_iter": 30}


def _row(det: str, dataset: str = "synthetic-easy", *, fps: float = 10000.0, ratio: float | None = 1.0,
         baseline: str | None = "shi-tomasi", **kw) -> dict:
    row = {"detector": det, "dataset": dataset, "split": "test", "variant": "default", "status": "ok",
           "error": None, "plugin": "markerbench-opencv", "plugin_version": "0.1.0",
           "options": dict(CS_OPTIONS) if det == "corner-subpix" else {"k": 0.04},
           "default_baseline": det == "corner-subpix", "oracle": False,
           "rmse_px": 0.10, "rmse_axis_px": 0.10 / 2 ** 0.5, "f1": 0.95, "accuracy": 0.95, "n_tp": 2000,
           "rmse_trimmed_px": 0.098, "mse_share_worst_0p1pct": 0.01, "median_err_px": 0.05,
           "fps_single": fps, "fps_batch": fps}
    if baseline is not None and ratio is not None:
        row.update(fps_ratio_baseline=baseline, fps_single_ratio=ratio, fps_batch_ratio=ratio)
    row.update(kw)
    return row


def _doc(rows: list[dict], datasets: tuple[str, ...] = ("synthetic-easy",), **config) -> dict:
    return {
        "markerbench_version": "0.1.0",
        "environment": {"markerbench": "0.1.0", "python": "3.11.7", "numpy": "2.4.6", "opencv": "5.1.0",
                        "cpu": "Some CPU", "cpu_count": 2, "threads": 1,
                        "plugins": [{"name": "markerbench", "version": "0.1.0"},
                                    {"name": "markerbench-opencv", "version": "0.1.0"}]},
        "config": {"n": 4000, "tune_n": 2000, "seed": 0, "radius_px": 4.0, "split": "test", "fps": True,
                   "timing": "interleaved", "timing_n": 1024, "repeats": 11, "baseline_detector": "shi-tomasi",
                   "dataset_options": {}, **config},
        "datasets": [{"name": d, "version": "1", "seed": 0, "mode": "patch", "options": {}} for d in datasets],
        "results": rows,
    }


def _base() -> dict:
    rows = [_row(d, ds, ratio=r) for ds in ("synthetic-easy", "synthetic-medium")
            for d, r in (("shi-tomasi", 1.0), ("corner-subpix", 0.5), ("harris", 1.0), ("sift", 0.1))]
    return _doc(rows, datasets=("synthetic-easy", "synthetic-medium"))


def _write(tmp_path, name: str, doc: dict):
    d = tmp_path / name
    d.mkdir(exist_ok=True)
    (d / "results.json").write_text(json.dumps(doc))
    return d


def _cli(tmp_path, capsys, base: dict, new: dict, *flags: str) -> tuple[int, str, str]:
    b, n = _write(tmp_path, "base", base), _write(tmp_path, "new", new)
    rc = main(["compare", str(b), str(n), *flags])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _option_change(doc: dict, win_size: int = 3) -> dict:
    doc = copy.deepcopy(doc)
    for r in doc["results"]:
        if r["detector"] == "corner-subpix":
            r["options"]["win_size"] = win_size
            r["rmse_px"] *= 1.4  # what -O corner-subpix.win_size=3 did
    return doc


def test_detector_options_are_a_per_row_difference_said_once(tmp_path, capsys):
    base = _base()
    new = _option_change(base)
    res = compare(base, new)
    cs = [r for r in res.rows if r.detector == "corner-subpix"]
    assert [r.config for r in cs] == [["win_size 5 -> 3"]] * 2
    assert all(not r.config for r in res.rows if r.detector != "corner-subpix")
    assert res.config_differences == ["corner-subpix on synthetic-easy (test): options win_size 5 -> 3",
                                      "corner-subpix on synthetic-medium (test): options win_size 5 -> 3"]
    # One warning for the detector, naming both datasets, not one per row or per channel.
    assert res.warnings == [("detector options differ for corner-subpix on synthetic-easy (test), "
                             "synthetic-medium (test): win_size 5 -> 3")]
    rc, out, err = _cli(tmp_path, capsys, base, new)
    assert rc == 1 and "REGRESSION (options differ)" in out
    assert err.count("detector options differ") == 1 and "warning:" not in out


def test_strict_turns_configuration_differences_into_exit_2_with_the_list(tmp_path, capsys):
    base = _base()
    new = _option_change(base)
    new["config"]["n"] = 2000
    rc, out, err = _cli(tmp_path, capsys, base, new, "--strict")
    assert rc == 2
    assert "--strict" in err and "  - n 4000 -> 2000" in err
    assert "  - corner-subpix on synthetic-medium (test): options win_size 5 -> 3" in err
    assert "warning: configurations differ" not in err  # said once: as the error's list
    assert "FAIL" in out  # the comparison itself is still printed


def test_environment_differences_are_warnings_even_with_strict(tmp_path, capsys):
    base = _base()
    new = copy.deepcopy(base)
    new["environment"]["cpu"] = "Another CPU"
    new["environment"]["plugins"].append({"name": "markerbench-unused", "version": "0.3.0"})
    rc, out, err = _cli(tmp_path, capsys, base, new, "--strict")
    assert rc == 0 and "PASS" in out
    assert err.count("environments differ") == 1 and "Another CPU" in err and "markerbench-unused" in err


def test_every_run_level_difference_is_named_once(tmp_path, capsys):
    base = _base()
    new = copy.deepcopy(base)
    new["config"].update(n=2000, tune_n=1000, seed=1, radius_px=3.0)
    for d in new["datasets"]:
        d["seed"] = 1  # the run's seed again: said once, not per dataset as well
    new["datasets"][1]["version"] = "2"
    new["markerbench_version"] = new["environment"]["markerbench"] = "0.2.0"
    new["environment"]["plugins"][1]["version"] = "0.2.0"
    for r in new["results"]:
        r["plugin_version"] = "0.2.0"
    res = compare(base, new)
    assert res.config_differences == ["n 4000 -> 2000", "tune_n 2000 -> 1000", "seed 0 -> 1", "radius_px 4.0 -> 3.0",
                                      "dataset synthetic-medium version '1' -> '2'", "markerbench 0.1.0 -> 0.2.0",
                                      "plugin markerbench-opencv 0.1.0 -> 0.2.0"]
    assert len(res.config_warnings) == 1 and res.warnings == res.config_warnings  # not an environment one too
    rc, out, err = _cli(tmp_path, capsys, base, new)
    assert rc == 0
    lines = [line for line in err.splitlines() if "warning:" in line]
    assert len(lines) == 1 and lines[0].count("seed") == 1 and lines[0].count("markerbench 0.1.0") == 1
    assert "warning" not in out


def test_rows_in_one_run_only_are_listed_and_gated_only_when_asked(tmp_path, capsys):
    # The README's quick tour: a few detectors on one dataset against the full reference.
    base = _base()
    new = _doc([_row("shi-tomasi", baseline="corner-subpix", ratio=2.0),
                _row("corner-subpix", baseline="corner-subpix", ratio=1.0),
                _row("mixed-centroid", plugin="markerbench-hsmt4ft", baseline="corner-subpix", ratio=0.5)])
    res = compare(base, new)
    assert res.ok and len(res.rows) == 2
    assert res.datasets_only_base == ["synthetic-medium (test)"]
    assert res.added == ["mixed-centroid on synthetic-easy (test)"]
    rc, out, _ = _cli(tmp_path, capsys, base, new)
    assert rc == 0 and "PASS" in out
    assert "compared: 2 row(s) in both runs; 6 only in BASE, 1 only in NEW (listed, not gated)" in out
    assert "synthetic-medium (test): every row (4)" in out and "synthetic-easy (test): harris, sift" in out
    assert "missing from NEW" not in out
    rc, out, _ = _cli(tmp_path, capsys, base, new, "--require-same-rows")
    assert rc == 1 and "harris on synthetic-easy (test): in BASE but missing from NEW" in out
    assert "mixed-centroid on synthetic-easy (test): in NEW but not in BASE" in out


def test_throughput_uses_the_baseline_base_was_timed_against_and_its_paired_ratio():
    base = _base()
    # corner-subpix declares itself the default baseline, but BASE's ratios were timed against shi-tomasi.
    assert default_baseline(base) == "shi-tomasi"
    new = copy.deepcopy(base)
    cs = next(r for r in new["results"] if r["detector"] == "corner-subpix")
    cs["fps_batch_ratio"] = 0.3  # the paired ratio fell 40 %; the medians (fps_batch) did not move
    res = compare(base, new)
    assert res.tolerances.baseline_detector == "shi-tomasi"
    assert any("corner-subpix" in m and "fps_batch / shi-tomasi ratio 0.500 -> 0.300" in m for m in res.regressions)
    assert res.throughput == [("throughput gated on 6 of 6 row(s) (fps_batch / shi-tomasi in the same run, the "
                               "ratio `markerbench run` reports)")]


def test_throughput_never_skipped_silently(tmp_path, capsys):
    base = _base()
    # NEW ran without timing: nothing gated, and the summary on stdout says so.
    untimed = copy.deepcopy(base)
    untimed["config"]["fps"] = False
    for r in untimed["results"]:
        for k in ("fps_single", "fps_batch", "fps_batch_ratio", "fps_single_ratio", "fps_ratio_baseline"):
            r.pop(k, None)
    rc, out, err = _cli(tmp_path, capsys, base, untimed)
    assert rc == 0
    assert "throughput not gated (fps_batch / shi-tomasi" in out and "NEW was run without timing (--no-fps)" in out
    assert "throughput" not in err
    # NEW's baseline failed on one dataset: that dataset's rows are not gated, said once for the dataset.
    broken = copy.deepcopy(base)
    st = next(r for r in broken["results"] if r["detector"] == "shi-tomasi" and r["dataset"] == "synthetic-medium")
    st.update(status="failed", error="RuntimeError: boom")
    for r in broken["results"]:
        if r["dataset"] == "synthetic-medium":
            r.pop("fps_ratio_baseline", None)
    res = compare(base, broken)
    assert res.throughput[0] == ("throughput gated on 3 of 6 row(s) (fps_batch / shi-tomasi in the same run, the "
                                 "ratio `markerbench run` reports); throughput not gated on the other 3: "
                                 "synthetic-medium (test): no ok shi-tomasi row in NEW (choose another with --baseline)")
    # A row without a rate is named.
    no_rate = copy.deepcopy(base)
    no_rate["results"][2].pop("fps_batch")
    no_rate["results"][2].pop("fps_batch_ratio")
    assert "harris on synthetic-easy (test): no fps_batch in NEW" in compare(base, no_rate).throughput[0]


def test_ratios_timed_against_another_baseline_are_said(tmp_path, capsys):
    base = _base()
    new = copy.deepcopy(base)
    for r in new["results"]:  # the same speeds, timed against corner-subpix (half shi-tomasi's speed)
        r.update(fps_ratio_baseline="corner-subpix", fps_batch_ratio=2 * r["fps_batch_ratio"])
    new["config"].update(baseline_detector="corner-subpix", timing_n=512)
    res = compare(base, new)
    assert res.ok
    # Rebased on shi-tomasi through its own paired ratio to corner-subpix: the same ratios as BASE's.
    assert all(r.fps_ratios["fps_batch"][1] == pytest.approx(r.fps_ratios["fps_batch"][0]) for r in res.rows)
    assert any(n.startswith("NEW's ratios were timed against corner-subpix, not shi-tomasi") for n in res.throughput)
    assert "timing settings differ: timing_n 1024 -> 512" in res.throughput
    assert res.config_differences == []  # timing settings move throughput only, said with it


def test_an_outlier_driven_regression_is_flagged():
    base = _base()
    new = copy.deepcopy(base)
    h = next(r for r in new["results"] if r["detector"] == "harris" and r["dataset"] == "synthetic-easy")
    h.update(rmse_px=0.16, mse_share_worst_0p1pct=0.62, rmse_trimmed_px=0.099)
    s = next(r for r in new["results"] if r["detector"] == "sift" and r["dataset"] == "synthetic-easy")
    s.update(rmse_px=0.16, mse_share_worst_0p1pct=0.30, rmse_trimmed_px=0.15)
    regs = compare(base, new).regressions
    (hm,) = [m for m in regs if m.startswith("harris on synthetic-easy")]
    assert "rests on 2 outliers" in hm and "62 %" in hm and "0.0980 -> 0.0990" in hm
    assert "driven by outliers" in hm
    (sm,) = [m for m in regs if m.startswith("sift on synthetic-easy")]
    assert "past tolerance too: not only outliers" in sm
    other = [m for m in regs if m.startswith("corner-subpix")]
    assert other == []


@pytest.mark.parametrize("flag", ["--allow-missing", "--require-same-rows"])
def test_row_flags_parse(flag):
    from markerbench.commands.cli import build_parser

    args = build_parser().parse_args(["compare", "a", "b", flag])
    assert args.require_same_rows == (flag == "--require-same-rows")
    assert Tolerances().require_same_rows is False
