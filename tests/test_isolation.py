"""Isolation: a detector that hangs, leaks, panics, exits or crashes fails its own row; the run finishes.

The misbehaving detectors are in misbehaving_plugins.py. Every run here has a good detector
beside the bad one, whose row must come out intact.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fake_plugins
import markerbench
import misbehaving_plugins
from markerbench.commands.cli import main
from markerbench.plugins import build_registry, set_registry
from markerbench.running.isolation import Isolation, IsolationWarning

TESTS = Path(__file__).resolve().parent
#: Small runs on the dots toy dataset: the work is trivial, so every second here is overhead.
SMALL = ["--dataset", "dots", "--n", "64", "--tune-n", "32", "--timing-n", "16", "--repeats", "2", "--bootstrap", "0",
         "--quiet"]
#: Keys that say where or how fast a row was measured: the only ones isolation may change.
PLACE_AND_SPEED = ("accuracy_where", "timing_where")


@pytest.fixture
def bad_registry():
    """Built-ins, the fake test plugins and the misbehaving detectors; no installed plugin."""
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin(), misbehaving_plugins.MisbehavingPlugin()],
                         load_entrypoints=False)
    set_registry(reg)
    yield reg
    set_registry(None)


def _rows(out: Path) -> dict[str, dict]:
    return {r["detector"]: r for r in json.loads((out / "results.json").read_text())["results"]}


def test_every_misbehaving_detector_fails_only_its_row(bad_registry, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "--detectors", "steady,panics,exits,hard-exit,segfaults,bad-shape,hangs", *SMALL,
               "--time-limit", "3", "--out", str(out)])
    assert rc == 1  # a detector failed; the run itself finished
    rows = _rows(out)
    assert rows["panics"]["error"] == "raised PanicException: called `Option::unwrap()` on a `None` value"
    assert "misbehaving_plugins.py" in rows["panics"]["traceback"]  # the worker's traceback, not ours
    assert rows["exits"]["error"] == "called sys.exit(3)"
    assert rows["hard-exit"]["error"].startswith("worker exited with code 1")
    assert rows["segfaults"]["error"].startswith("worker died with signal 11 (SIGSEGV)")
    assert "(2, 3)" in rows["bad-shape"]["error"] and "transposed" in rows["bad-shape"]["error"]
    assert rows["hangs"]["error"].startswith("timed out after 3 s during the tune pass")
    for name in ("panics", "exits", "hard-exit", "segfaults", "bad-shape", "hangs"):
        assert rows[name]["status"] == "failed" and rows[name]["f1"] is None and rows[name]["fps_batch"] is None
    good = rows["steady"]
    assert good["status"] == "ok" and good["f1"] == 1.0 and good["rmse_px"] == 0.0 and good["fps_batch"] > 0
    assert good["accuracy_where"] == "in a worker process" and good["timing_where"].startswith("in a worker process")
    assert (out / "report.md").stat().st_size > 0
    err = capsys.readouterr().err
    assert "markerbench: detector panics failed: raised PanicException" in err


def test_a_leak_is_stopped_at_the_memory_limit(bad_registry):
    res = markerbench.run(detectors="leaks,steady", dataset="dots", n=64, tune_n=32, fps=False, bootstrap=0,
                          progress=False, memory_limit=400, time_limit=120)
    rows = {r["detector"]: r for r in res.rows}
    assert rows["leaks"]["status"] == "failed"
    assert rows["leaks"]["error"].startswith("exceeded the memory limit of 400 MiB during the tune pass")
    assert rows["steady"]["status"] == "ok" and rows["steady"]["f1"] == 1.0


@pytest.mark.parametrize("in_process", [False, True])
def test_a_detector_writing_into_its_input_changes_nothing_for_the_next(bad_registry, in_process):
    # probe raises on any image mutates wrote into: in the accuracy passes, the warm-ups and every round.
    kw = dict(dataset="dots", n=64, tune_n=32, timing_n=16, repeats=2, bootstrap=0, progress=False,
              in_process=in_process)
    both = {r["detector"]: r for r in markerbench.run(detectors="mutates,probe", **kw).rows}
    alone = markerbench.run(detectors="probe", **kw).rows[0]
    assert both["mutates"]["status"] == "ok"
    assert both["probe"]["status"] == "ok" and both["probe"]["fps_batch"] > 0
    for key in ("f1", "rmse_px", "threshold", "n_tp", "n_fp", "accuracy"):
        assert both["probe"][key] == alone[key], key


def _metrics(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in PLACE_AND_SPEED} for r in rows]


def test_in_process_and_isolated_runs_give_identical_numbers(registry):
    # No ``out``: the caches still go to a scratch folder, so intervals and comparisons are computed.
    patch = dict(detectors="corner-subpix,shi-tomasi,corner-subpix-oracle,position-only", dataset="synthetic-easy",
                 n=300, tune_n=200, chunk_size=128, fps=False, bootstrap=50, progress=False)
    a = markerbench.run(**patch)
    b = markerbench.run(in_process=True, **patch)
    assert all(r["status"] == "ok" and r["accuracy_where"] == "in a worker process" for r in a.rows)
    assert all(r["accuracy_where"] == "in-process" for r in b.rows)
    assert _metrics(a.rows) == _metrics(b.rows)
    assert a.doc["comparisons"] == b.doc["comparisons"]
    frame = dict(detectors="shi-tomasi-subpix", dataset="secchi-frames", n=4, tune_n=3, fps=False, bootstrap=0,
                 progress=False)
    fa, fb = markerbench.run(**frame), markerbench.run(in_process=True, **frame)
    assert fa.rows[0]["status"] == "ok" and fa.rows[0]["ap"] is not None
    assert _metrics(fa.rows) == _metrics(fb.rows)


def test_the_split_is_generated_once_for_every_worker(bad_registry, tmp_path, monkeypatch):
    log = tmp_path / "chunks.log"
    monkeypatch.setenv("MARKERBENCH_TEST_CHUNK_LOG", str(log))
    args = dict(dataset="counted-dots", n=96, tune_n=64, fps=False, bootstrap=0, progress=False)

    def reads(detectors: str, **kw) -> list[str]:
        log.write_text("")
        res = markerbench.run(detectors=detectors, **args, **kw)
        assert all(r["status"] == "ok" for r in res.rows)
        return log.read_text().split()

    one = reads("brightest-pixel")
    three = reads("brightest-pixel,position-only,shifted")
    # Every read is this process's (the supervisor's), and three detectors read no more than one.
    assert set(three[0::2]) == {str(os.getpid())} and sorted(three) == sorted(one)
    # In-process, each detector reads the splits itself: the file is what saves the work.
    assert len(reads("brightest-pixel,position-only,shifted", in_process=True)) > len(three)


def test_a_handed_in_instance_travels_with_its_state(bad_registry):
    det = misbehaving_plugins.Shifted()
    det.shift = 1.0  # state that is not an option: only a pickled instance carries it
    row = markerbench.run(detectors=[det], dataset="dots", n=64, tune_n=32, fps=False, bootstrap=0,
                          progress=False).rows[0]
    assert row["accuracy_where"] == "in a worker process"
    assert row["status"] == "ok" and row["rmse_px"] == pytest.approx(np.sqrt(2.0))


def test_an_instance_that_cannot_travel_runs_in_process_with_a_warning(bad_registry):
    det = misbehaving_plugins.Steady()
    det.hook = lambda image: None  # a lambda does not pickle
    with pytest.warns(IsolationWarning, match="cannot be sent to a worker process"):
        row = markerbench.run(detectors=[det], dataset="dots", n=64, tune_n=32, fps=False, bootstrap=0,
                              progress=False).rows[0]
    assert row["status"] == "ok" and row["accuracy_where"].startswith("in-process")


def test_in_process_a_base_exception_is_still_a_failed_row(bad_registry):
    res = markerbench.run(detectors="panics,exits,steady", dataset="dots", n=64, tune_n=32, fps=False, bootstrap=0,
                          progress=False, in_process=True)
    rows = {r["detector"]: r for r in res.rows}
    assert rows["panics"]["error"].startswith("raised PanicException")
    assert rows["exits"]["error"] == "called sys.exit(3)"
    assert rows["steady"]["status"] == "ok"


def _interrupted_run(tmp_path: Path, detectors: str, *flags: str) -> tuple[int, str, dict[str, dict]]:
    """``markerbench run`` in a subprocess, sent SIGINT once a hanging detector has started."""
    out, started = tmp_path / "run", tmp_path / "hang-started"
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import fake_plugins, misbehaving_plugins; "
              "from markerbench.plugins import build_registry, set_registry; "
              "set_registry(build_registry(extra_plugins=[fake_plugins.GoodPlugin(), "
              "misbehaving_plugins.MisbehavingPlugin()], load_entrypoints=False)); "
              "from markerbench.commands.cli import main; sys.exit(main(sys.argv[2:]))")
    env = {**os.environ, misbehaving_plugins.STARTED_ENV: str(started)}
    # A child of a shell's background job inherits SIGINT ignored (and Python then never raises
    # KeyboardInterrupt): give it the default disposition, as a terminal's Ctrl-C would find it.
    proc = subprocess.Popen([sys.executable, "-c", script, str(TESTS), "run", "--detectors", detectors,
                             *SMALL, *flags, "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while not started.exists():  # hangs is in its tune pass, steady done
            assert proc.poll() is None and time.monotonic() < deadline, "the hanging detector never started"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    return proc.returncode, err, _rows(out) if (out / "results.json").exists() else {}


def test_ctrl_c_keeps_the_finished_rows_and_exits_130(tmp_path):
    rc, err, rows = _interrupted_run(tmp_path, "steady,hangs,probe", "--no-fps")
    assert rc == 130, err
    assert rows["steady"]["status"] == "ok" and rows["steady"]["f1"] == 1.0
    assert rows["hangs"]["status"] == "interrupted" and rows["hangs"]["error"].endswith("during its accuracy pass")
    assert rows["probe"]["status"] == "interrupted" and rows["probe"]["error"].endswith("before it started")
    assert "Traceback" not in err


def test_ctrl_c_while_timing_keeps_the_accuracy_figures(tmp_path):
    rc, err, rows = _interrupted_run(tmp_path, "steady,hangs-when-timed")
    assert rc == 130, err
    for row in rows.values():  # accuracy finished, timing did not: interrupted, accuracy kept
        assert row["status"] == "interrupted" and row["error"] == "interrupted (Ctrl-C) during the timing pass"
        assert row["f1"] == 1.0 and row["fps_batch"] is None


def test_check_plugin_reports_a_panic_as_failed_checks(bad_registry, capsys):
    assert main(["check-plugin", "panics"]) == 1
    out = capsys.readouterr().out
    fails = [ln for ln in out.splitlines() if ln.startswith("FAIL")]
    assert len(fails) == 8 and all("raised PanicException" in ln for ln in fails)
    assert out.rstrip().endswith("8 failed")
    assert main(["check-plugin", "exits", "--time-limit", "30"]) == 1
    assert "called sys.exit(3)" in capsys.readouterr().out


def test_tuning_skips_a_configuration_that_panics(bad_registry):
    from markerbench.workflows.tuning import tune

    doc = tune(detectors="panics-when-tuned", dataset="dots", budget=4, tune_n=64)
    s = doc["search"]["scores"]["panics-when-tuned"]
    assert s["evaluated"] == 2 and s["failed"] == 1
    assert doc["detectors"]["panics-when-tuned"] == {}  # the defaults win over the panicking value


def test_sweep_points_fail_alone(bad_registry):
    from markerbench.workflows.sweep import run_sweep

    res = run_sweep(detectors="steady,exits", vary=[("blur", [0.0, 1.0])], n=40, tune_n=40, chunk_size=40,
                    progress=False, isolation=Isolation(time_limit=60))
    assert [r["status"] for r in res.rows if r["detector"] == "exits"] == ["failed", "failed"]
    assert [r["status"] for r in res.rows if r["detector"] == "steady"] == ["ok", "ok"]


def test_tracking_fails_only_the_panicking_detector(bad_registry):
    from markerbench.workflows.tracking.run import track

    doc = track("steady,panics", "secchi-frames", n=3, tune_n=2, compare_frames=0, gif_frames=0, progress=False)
    rows = {r["detector"]: r for r in doc["results"]}
    assert rows["panics"]["status"] == "failed" and rows["panics"]["error"].startswith("raised PanicException")
    assert rows["steady"]["status"] == "ok" and rows["steady"]["frames"] == 3
