"""`markerbench run`'s timing phase: interleaved rounds with paired ratios by default, sequential on request."""

from __future__ import annotations

import json

import pytest

import markerbench
from markerbench.running import runner
from markerbench.commands.cli import main
from markerbench.errors import UsageError

KW = dict(dataset="synthetic-easy", n=100, tune_n=60, timing_n=32, progress=False, bootstrap=0)


def _by_name(res):
    return {r["detector"]: r for r in res.rows}


def test_default_run_times_interleaved_against_corner_subpix(tmp_path):
    res = markerbench.run(detectors="shi-tomasi,corner-subpix,corner-subpix-oracle", repeats=3,
                          out=tmp_path / "run", **KW)
    rows = _by_name(res)
    for r in rows.values():
        assert r["status"] == "ok"
        assert r["timing_protocol"] == "interleaved, 3 rounds" and r["timing_repeats"] == 3
        assert r["fps_ratio_baseline"] == "corner-subpix"
        assert r["fps_single"] > 0 and r["fps_batch"] > 0
        assert r["fps_single_ratio"] > 0 and r["fps_batch_ratio"] > 0
    # The baseline's rates divided by themselves, round by round.
    assert rows["corner-subpix"]["fps_batch_ratio"] == 1.0 and rows["corner-subpix"]["fps_single_ratio"] == 1.0
    doc = json.loads((tmp_path / "run" / "results.json").read_text())
    assert doc["config"]["timing"] == "interleaved" and doc["config"]["baseline_detector"] == "corner-subpix"
    assert doc["config"]["repeats"] == 3
    assert "interleaved: 3 rounds" in doc["protocol"]["timing"] and "corner-subpix" in doc["protocol"]["timing"]
    report = (tmp_path / "run" / "report.md").read_text()
    assert "× baseline (batch)" in report and "1.00× corner-subpix" in report


def test_default_rounds_and_first_detector_as_baseline():
    res = markerbench.run(detectors="harris,shi-tomasi", **KW)
    assert res.doc["config"]["repeats"] == 11 and res.doc["config"]["baseline_detector"] == "harris"
    assert all(r["fps_ratio_baseline"] == "harris" and r["timing_repeats"] == 11 for r in res.rows)


def test_baseline_must_be_in_the_run(tmp_path):
    with pytest.raises(UsageError, match="corner-subpix.*not one of the run's detectors"):
        markerbench.run(detectors="harris,shi-tomasi", baseline="corner-subpix", out=tmp_path / "run", **KW)
    assert not (tmp_path / "run").exists()


def test_unknown_timing_mode_is_a_usage_error():
    with pytest.raises(UsageError, match="timing must be one of interleaved, sequential"):
        markerbench.run(detectors="harris", timing="parallel", **KW)


def test_sequential_timing_has_no_paired_ratios():
    res = markerbench.run(detectors="harris,shi-tomasi", timing="sequential", **KW)
    assert res.doc["config"]["timing"] == "sequential" and res.doc["config"]["baseline_detector"] is None
    assert res.doc["config"]["repeats"] == 5
    assert "one detector after another" in res.doc["protocol"]["timing"]
    for r in res.rows:
        assert r["timing_protocol"] == "sequential, 5 repeats" and r["fps_batch"] > 0
        assert "fps_batch_ratio" not in r and "fps_ratio_baseline" not in r


def test_sharded_runs_are_timed_the_same_way():
    from markerbench.running.executors import LocalExecutor

    class Sharded(LocalExecutor):  # in-process, but api.run takes the sharded path for any non-local name
        name = "local-sharded"

    res = markerbench.run(detectors="shi-tomasi,corner-subpix", repeats=2, executor=Sharded(), **KW)
    assert res.doc["config"]["executor"] == "local-sharded"
    for r in res.rows:
        assert r["timing_protocol"] == "interleaved, 2 rounds" and r["fps_ratio_baseline"] == "corner-subpix"
        assert r["fps_batch"] > 0 and r["timing_where"] in (runner.WORKER_WHERE, runner.IN_PROCESS_WHERE)


def test_cli_prints_the_paired_ratio_column(tmp_path, capsys):
    rc = main(["run", "--detectors", "shi-tomasi,corner-subpix", "--n", "100", "--tune-n", "60", "--timing-n", "32",
               "--repeats", "2", "--bootstrap", "0", "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "x base" in out and "fps_batch / corner-subpix's" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("corner-subpix "))
    assert " 1.00 " in line


def test_no_fps_records_no_baseline():
    res = markerbench.run(detectors="harris,corner-subpix", fps=False, **KW)
    assert res.doc["config"]["baseline_detector"] is None
    assert res.doc["protocol"]["timing"] == "no timing pass (--no-fps)"
    assert all(r["fps_batch"] is None and "fps_batch_ratio" not in r for r in res.rows)


def test_a_slow_detector_times_a_prefix_long_enough_and_a_fast_one_every_image():
    from markerbench.running.throughput import MIN_TIMING_IMAGES, MIN_WORKLOAD_S, workload_images

    assert workload_images(50_000.0, 512) == 512  # 0.1 s at 50k/s is more than there is
    assert workload_images(2_000.0, 512) == max(MIN_TIMING_IMAGES, int(MIN_WORKLOAD_S * 2_000))
    assert workload_images(10.0, 512) == MIN_TIMING_IMAGES  # never fewer
    assert workload_images(10.0, 40) == 40  # never more than the run's images
    assert workload_images(float("inf"), 300) == 300


def test_the_interleaved_pass_records_how_many_images_each_detector_timed(tmp_path):
    import time

    from markerbench import Detections, Detector
    from markerbench.running.throughput import MIN_TIMING_IMAGES

    class Sleepy(Detector):  # about 500 images/s: 0.1 s of work is 50 images, so the floor applies
        name = "sleepy"
        description = "sleeps 2 ms per image"

        def detect(self, image):
            time.sleep(0.002)
            return Detections.single(1.0, 1.0, 1.0)

    res = markerbench.run(detectors=[Sleepy(), "corner-subpix"], repeats=2, in_process=True,
                          **{**KW, "timing_n": 256})
    rows = _by_name(res)
    assert rows["sleepy"]["timing_images"] == MIN_TIMING_IMAGES
    assert rows["corner-subpix"]["timing_images"] == 256
    assert 100 < rows["sleepy"]["fps_single"] < 520  # the rate is over the images it timed
    assert "slow detector times the first of them" in res.doc["protocol"]["timing"]
