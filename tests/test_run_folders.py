"""Run folders never lie: written as a whole, locked, stamped with the run's identity, and every
damaged or foreign input refused in one line naming the file."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import markerbench
from markerbench import results as results_module
from markerbench import schemas
from markerbench.api import rescore
from markerbench.commands.cli import main
from markerbench.errors import UsageError
from markerbench.io import RunFolder, atomic_write_bytes, temp_beside
from markerbench.plugins import build_registry, set_registry
from markerbench.running.predictions import (PredictionWriter, cache_identity, cache_name, frame_cache_name,
                                             to_records)
from markerbench.scoring.metrics import PatchPredictions

jsonschema = pytest.importorskip("jsonschema")

TESTS = Path(__file__).resolve().parent
N, TUNE_N = 100, 50


def fake_presenter(out: Path) -> None:
    """Stands in for the report writer (matplotlib is most of a small run's time): report.md holds the
    run id it presented and plots/ one file per row, so stale or mixed files are visible."""
    doc = json.loads((out / "results.json").read_text())
    (out / "plots").mkdir(exist_ok=True)
    for row in doc["results"]:
        (out / "plots" / f"{row['detector']}.png").write_bytes(b"png")
    (out / "report.md").write_text(doc["run_id"])


@pytest.fixture(scope="module")
def reg():
    import fake_plugins

    registry = build_registry(extra_plugins=[fake_plugins.GoodPlugin()])
    set_registry(registry)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(results_module, "PRESENTERS", [fake_presenter])
        yield registry
    set_registry(None)


def small(out: Path, detectors: str = "brightest-pixel", **kw) -> markerbench.api.Results:
    kw = {"dataset": "dots", "n": N, "tune_n": TUNE_N, "fps": False, "bootstrap": 20, "progress": False, **kw}
    return markerbench.run(detectors=detectors, out=out, **kw)


def validate(doc: dict, name: str = "results") -> None:
    validator = jsonschema.Draft202012Validator(schemas.load(name))
    problems = [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(doc)]
    assert not problems, problems


def beside(out: Path) -> list[str]:
    """What a run left next to its folder (staging folders, lock files)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name != out.name)


@pytest.fixture(scope="module")
def base(reg, tmp_path_factory) -> Path:
    """A complete two-detector run folder that the damage tests copy."""
    out = tmp_path_factory.mktemp("base") / "run"
    small(out, "brightest-pixel,position-only")
    return out


@pytest.fixture
def run_copy(base, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(base, out)
    return out


# ----------------------------------------------------------------------------- what a run writes


def test_results_json_has_schema_and_run_id_and_every_cache_carries_it(base):
    doc = json.loads((base / "results.json").read_text())
    assert list(doc)[:2] == ["schema", "run_id"]
    assert doc["schema"] == "markerbench-results/1" and re.fullmatch(r"[0-9a-f]{32}", doc["run_id"])
    validate(doc)
    caches = sorted(p.name for p in (base / "predictions").iterdir())
    assert caches == sorted([cache_name("brightest-pixel", "dots", "tune"), cache_name("brightest-pixel", "dots", "test"),
                             cache_name("position-only", "dots", "test")])
    for name in caches:
        ident = cache_identity(base / "predictions" / name)
        assert ident == {"run_id": doc["run_id"], "file": name, "n": N if name.endswith("test.npy") else TUNE_N}
        # The identity trails the array data: numpy still reads the file as before.
        assert len(np.load(base / "predictions" / name)) == ident["n"]
    assert (base / "report.md").read_text() == doc["run_id"]  # presented from what was stored
    assert beside(base) == []  # no staging folder, no lock file left


def test_rescored_folder_still_validates_and_keeps_its_identity(run_copy, reg):
    before = json.loads((run_copy / "results.json").read_text())
    (run_copy / "robustness").mkdir()
    (run_copy / "robustness.json").write_text("{}")
    again = rescore(run_copy, radius=2.0)
    doc = json.loads((run_copy / "results.json").read_text())
    validate(doc)
    assert doc["run_id"] == before["run_id"] == again.run_id and doc["config"]["radius_px"] == 2.0
    assert (run_copy / "robustness").is_dir() and (run_copy / "robustness.json").exists()  # carried over
    assert cache_identity(run_copy / "predictions" / cache_name("brightest-pixel", "dots", "test"))["run_id"] == \
        before["run_id"]
    assert beside(run_copy) == []


def test_frame_runs_are_sealed_and_validate(reg, tmp_path):
    pytest.importorskip("markerbench_opencv")
    out = tmp_path / "frames"
    res = markerbench.run(detectors="shi-tomasi-subpix", dataset="secchi-frames", n=2, tune_n=2, fps=False,
                          out=out, progress=False)
    validate(res.doc)
    for split in ("tune", "test"):
        path = out / "predictions" / frame_cache_name("shi-tomasi-subpix", "secchi-frames", split)
        assert cache_identity(path)["run_id"] == res.run_id
    rescore(out)  # the frame cache's identity member does not disturb rescoring
    path = out / "predictions" / frame_cache_name("shi-tomasi-subpix", "secchi-frames", "test")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "identity"}
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)  # an unsealed frame cache
    with pytest.raises(UsageError, match=r"test\.frames\.npz: predictions cache without a run identity"):
        rescore(out)


def test_sweep_json_has_its_schema(reg, tmp_path):
    from markerbench.workflows.sweep import run_sweep

    out = tmp_path / "sweep"
    run_sweep(detectors="brightest-pixel", vary=[("blur", [0.0, 1.0])], n=20, tune_n=20, out=out, progress=False)
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["schema"] == "markerbench-sweep/1"
    validate(doc, "sweep")


def test_robustness_subfolders_are_run_folders(reg, tmp_path):
    from markerbench.workflows import robustness as rb

    out = tmp_path / "main"
    main_run = small(out)
    cond = rb.Condition("blur σ 1 px", "synthetic-controlled", {"blur": 1.0})
    rb.run_robustness(["brightest-pixel"], out, easy=main_run.doc, n=20, tune_n=20, bootstrap=0, progress=False,
                      conditions=[cond])
    sub = out / "robustness" / cond.slug
    validate(json.loads((sub / "results.json").read_text()))
    assert json.loads((out / "robustness.json").read_text())["conditions"][0]["label"] == cond.label
    assert beside(sub) == [] and beside(out) == []
    rescore(out)  # the main folder's report keeps its robustness results
    assert (sub / "results.json").exists() and (out / "robustness.md").exists()


# ----------------------------------------------------------------------------- whole-folder writes


def test_a_failed_presentation_leaves_the_previous_folder(run_copy, reg, monkeypatch):
    before = {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()}

    def broken(out: Path) -> None:
        (out / "report.md").write_text("half")
        raise RuntimeError("the report writer broke")

    monkeypatch.setattr(results_module, "PRESENTERS", [broken])
    with pytest.raises(RuntimeError, match="report writer broke"):
        small(run_copy)
    with pytest.raises(RuntimeError, match="report writer broke"):
        rescore(run_copy)
    assert {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()} == before
    assert beside(run_copy) == []  # staging dropped, lock released


def test_an_interrupted_run_leaves_the_previous_folder(run_copy, reg, monkeypatch):
    """Ctrl-C once the new caches are written (in the staging folder), before anything is swapped in."""
    before = (run_copy / "results.json").read_bytes()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(markerbench.api, "seal_caches", interrupted)
    with pytest.raises(KeyboardInterrupt):
        small(run_copy, n=60)
    assert (run_copy / "results.json").read_bytes() == before and beside(run_copy) == []


def test_rerun_with_fewer_detectors_leaves_nothing_stale(run_copy, reg):
    small(run_copy, "brightest-pixel", n=60)
    doc = json.loads((run_copy / "results.json").read_text())
    assert sorted(p.name for p in (run_copy / "predictions").iterdir()) == [
        cache_name("brightest-pixel", "dots", "test"), cache_name("brightest-pixel", "dots", "tune")]
    assert sorted(p.name for p in (run_copy / "plots").iterdir()) == ["brightest-pixel.png"]
    assert (run_copy / "report.md").read_text() == doc["run_id"] and doc["config"]["n"] == 60


def test_a_killed_run_leaves_the_previous_folder_and_a_second_run_is_locked_out(run_copy, reg):
    """A second process holds the folder (staging half-written), then is killed with SIGKILL."""
    before = (run_copy / "results.json").read_bytes()
    script = textwrap.dedent(f"""
        import sys
        from markerbench.io import RunFolder
        folder = RunFolder({str(run_copy)!r})
        (folder.path / "results.json").write_text("half of run B")
        print(folder.path, flush=True)
        sys.stdin.read()
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        staging = Path(child.stdout.readline().strip())
        assert staging.is_dir() and staging.parent == run_copy.parent
        with pytest.raises(UsageError, match=rf"another markerbench run is writing to .*run \(pid {child.pid}\)"):
            small(run_copy)
        child.kill()
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert (run_copy / "results.json").read_bytes() == before  # untouched by the killed run
    assert staging.exists()  # a SIGKILL cleans nothing up ...
    small(run_copy)  # ... so the next run into the folder removes the leftovers
    assert not staging.exists() and beside(run_copy) == []


def test_report_while_a_run_writes_is_refused(run_copy, reg, capsys):
    with RunFolder(run_copy):
        assert main(["report", str(run_copy)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("markerbench: error: another markerbench run is writing to") and f"pid {os.getpid()}" in err
    assert "\n" not in err


def test_swap_without_atomic_exchange(run_copy, reg, monkeypatch):
    """Where the system cannot exchange two paths, two renames do it, and a kill between them is repaired."""
    import markerbench.io as mio

    monkeypatch.setattr(mio, "_exchange", lambda a, b: False)
    res = small(run_copy, n=60)
    assert json.loads((run_copy / "results.json").read_text())["run_id"] == res.run_id and beside(run_copy) == []
    # Killed between the two renames: the target is gone, the previous folder sits at its .old name,
    # and the next writer puts it back before anything else.
    before = (run_copy / "results.json").read_bytes()
    old = run_copy.parent / f"{run_copy.name}.old-99999-0123abcd"
    run_copy.rename(old)
    with RunFolder(run_copy):
        assert (run_copy / "results.json").read_bytes() == before and not old.exists()
    assert beside(run_copy) == []


def test_stale_staging_of_this_folder_only_is_removed(run_copy, reg):
    stale = run_copy.parent / f"{run_copy.name}.staging-99999-0123abcd"
    other = run_copy.parent / f"{run_copy.name}.staging-notes"
    for p in (stale, other):
        p.mkdir()
        (p / "results.json").write_text("{}")
    small(run_copy)
    assert not stale.exists() and other.exists()


def test_temporary_names_are_unique_and_concurrent_cache_writers_do_not_collide(tmp_path):
    target = tmp_path / "x.npy"
    (fa, a), (fb, b) = temp_beside(target), temp_beside(target)
    fa.close(), fb.close()
    assert a != b and a.parent == b.parent == tmp_path and a.name.startswith(".x.npy.")
    a.unlink(), b.unlink()
    pred = PatchPredictions(np.ones(4, bool), np.zeros((4, 2)), np.ones(4, bool), np.zeros((4, 2)), np.ones(4))
    one, two = PredictionWriter(target, 4), PredictionWriter(target, 4)
    one.write(to_records(np.arange(4), pred))
    two.write(to_records(np.arange(4), pred))
    one.close()
    two.close()
    assert len(np.load(target)) == 4 and not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_files_and_folders_honour_the_umask(tmp_path, monkeypatch):
    """Every way markerbench creates a file or folder of a run folder gives 0o666 / 0o777 less the umask."""
    from markerbench.running.predictions import FrameCacheWriter, FrameRecord

    monkeypatch.setattr(results_module, "PRESENTERS", [fake_presenter])
    old = os.umask(0o027)
    try:
        with RunFolder(tmp_path / "run") as folder:
            pred = PatchPredictions(np.ones(2, bool), np.zeros((2, 2)), np.ones(2, bool), np.zeros((2, 2)),
                                    np.ones(2))
            writer = PredictionWriter(folder.path / "predictions" / "a__dots__test.npy", 2)
            writer.write(to_records(np.arange(2), pred))
            writer.close()
            frames = FrameCacheWriter(folder.path / "predictions" / "a__frames__test.frames.npz", 1)
            frames.write(FrameRecord(0, np.zeros((1, 2)), np.ones(1), None, np.zeros((1, 2)), None))
            frames.close()
            folder.commit()
        results_module.Results({"markerbench_version": "0", "results": []}).write(tmp_path / "written")
        atomic_write_bytes(tmp_path / "plain.bin", b"x")
    finally:
        os.umask(old)
    modes = {p.relative_to(tmp_path).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in tmp_path.rglob("*")}
    assert {"run", "run/predictions", "run/predictions/a__dots__test.npy", "written", "written/results.json",
            "written/errors.npz", "plain.bin"} <= set(modes)
    for name, mode in modes.items():
        assert mode == (0o750 if (tmp_path / name).is_dir() else 0o640), (name, oct(mode))


@pytest.mark.parametrize("out", ["", ".", "  "])
def test_empty_or_current_out_is_a_usage_error(reg, tmp_path, monkeypatch, capsys, out):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UsageError, match="empty or the current folder|current folder"):
        small(out)
    assert main(["run", "--detectors", "brightest-pixel", "--dataset", "dots", "--n", "20", "--tune-n", "20",
                 "--no-fps", "--quiet", "--out", out]) == 2
    assert "output folder" in capsys.readouterr().err
    from markerbench.workflows.sweep import run_sweep

    with pytest.raises(UsageError, match="current folder"):  # sweeps write into a folder of their own too
        run_sweep(detectors="brightest-pixel", vary=[("blur", [0.0])], n=10, tune_n=10, out=out, progress=False)
    assert list(tmp_path.iterdir()) == []  # nothing written into the current folder


def test_out_above_the_current_folder_or_not_a_run_folder_is_refused(reg, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    with pytest.raises(UsageError, match="current folder or one above it"):
        small(tmp_path)
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "thesis.tex").write_text("mine")
    with pytest.raises(UsageError, match="not a markerbench run folder"):
        small(notes)
    assert [p.name for p in notes.iterdir()] == ["thesis.tex"] and beside(notes) == ["work"]


def test_results_write_carries_caches_only_for_the_same_run(run_copy, reg, tmp_path):
    res = results_module.Results.load(run_copy)
    res.write(run_copy)  # the same run re-presented: its caches stay
    assert (run_copy / "predictions").is_dir()
    doc = dict(res.doc)
    doc.pop("run_id")
    results_module.Results(doc).write(run_copy)  # another document: the folder is replaced as a whole
    assert not (run_copy / "predictions").exists() and json.loads((run_copy / "results.json").read_text())["run_id"]
    validate(json.loads((run_copy / "results.json").read_text()))


# ----------------------------------------------------------------------------- damaged and foreign input


def _cache(out: Path, split: str = "test", det: str = "brightest-pixel") -> Path:
    return out / "predictions" / cache_name(det, "dots", split)


def _edit_doc(out: Path, fn) -> None:
    doc = json.loads((out / "results.json").read_text())
    fn(doc)
    (out / "results.json").write_text(json.dumps(doc))


def _truncate(out: Path) -> None:
    path = _cache(out)
    os.truncate(path, path.stat().st_size // 2)


def _unseal(out: Path) -> None:
    path = _cache(out, "tune")
    np.save(path, np.array(np.load(path)))  # the records without the identity: an older or unfinished run


def _foreign_npy(out: Path) -> None:
    np.save(_cache(out), np.arange(5.0))


def _other_run(out: Path) -> None:
    other = out.parent / "other"
    small(other)
    shutil.copy(_cache(other), _cache(out))


def _renamed(out: Path) -> None:
    shutil.copy(_cache(out, "test", "position-only"), _cache(out))


def _symlinked_predictions(out: Path) -> None:
    elsewhere = out.parent / "elsewhere"
    shutil.move(out / "predictions", elsewhere)
    (out / "predictions").symlink_to(elsewhere)


def _symlinked_cache(out: Path) -> None:
    elsewhere = out.parent / "elsewhere.npy"
    shutil.move(_cache(out), elsewhere)
    _cache(out).symlink_to(elsewhere)


def _escaping_detector(doc: dict) -> None:
    doc["results"][0]["detector"] = "../../../etc/passwd"


def _write(text: str):
    return lambda out: (out / "results.json").write_text(text)


DAMAGE = {
    "truncated cache": (_truncate, "brightest-pixel__dots__test.npy", "truncated"),
    "unsealed cache": (_unseal, "brightest-pixel__dots__tune.npy", "without a run identity"),
    "foreign npy": (_foreign_npy, "brightest-pixel__dots__test.npy", "not a predictions cache"),
    "cache of another run": (_other_run, "brightest-pixel__dots__test.npy", "predictions cache of another run"),
    "renamed cache": (_renamed, "brightest-pixel__dots__test.npy", "predictions cache renamed"),
    "missing cache": (lambda out: _cache(out).unlink(), "brightest-pixel__dots__test.npy", "cache missing"),
    "other sample count": (lambda out: _edit_doc(out, lambda d: d["config"].update(n=2000)),
                           "brightest-pixel__dots__test.npy", "holds 100 samples, results.json expects 2,000"),
    "no run id": (lambda out: _edit_doc(out, lambda d: d.pop("run_id")), "results.json", "has no run id"),
    "empty list": (_write("[]"), "results.json", "not a markerbench results file (a JSON list"),
    "other schema": (_write('{"schema": "tracking/1", "results": []}'), "results.json", "schema 'tracking/1'"),
    "newer schema": (_write('{"schema": "markerbench-results/2", "results": []}'), "results.json",
                     "update markerbench"),
    "not json": (_write('{"schema": '), "results.json", "not valid JSON"),
    "not utf-8": (lambda out: (out / "results.json").write_bytes(b"\xff\xfe{}"), "results.json", "not UTF-8"),
    "no results": (lambda out: (out / "results.json").unlink(), "results.json", "no results.json here"),
    "escaping detector": (lambda out: _edit_doc(out, _escaping_detector), "results.json", "not a name"),
    "string metric": (lambda out: _edit_doc(out, lambda d: d["results"][0].update(f1="0.9")), "results.json",
                      "results[0].f1 is '0.9', not a number"),
    "bad interval": (lambda out: _edit_doc(out, lambda d: d["results"][0].update(f1_ci=[1])), "results.json",
                     "expected [lo, hi]"),
    "symlinked predictions": (_symlinked_predictions, "predictions", "not a folder inside the run folder"),
    "symlinked cache": (_symlinked_cache, "brightest-pixel__dots__test.npy", "leads out of the run folder"),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_report_refuses_damaged_input_in_one_line(run_copy, reg, capsys, case):
    damage, file_name, problem = DAMAGE[case]
    damage(run_copy)
    capsys.readouterr()
    before = {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()}
    assert main(["report", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert re.search(rf"{re.escape(file_name)}\b", err) and problem in err, err
    assert {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()} == before  # nothing rewritten
    assert not [p for p in beside(run_copy) if re.search(r"\.staging-|\.lock$", p)]  # staging dropped, lock freed


@pytest.mark.parametrize("case", ["empty list", "other schema", "not json", "escaping detector", "string metric"])
def test_compare_refuses_damaged_input_in_one_line(base, run_copy, reg, capsys, case):
    damage, file_name, problem = DAMAGE[case]
    damage(run_copy)
    assert main(["compare", str(base), str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and file_name in err and problem in err, err


def test_damaged_errors_file_is_one_line(run_copy, reg, capsys):
    (run_copy / "errors.npz").write_bytes(b"PK\x03\x04 not a zip")
    assert main(["compare", str(run_copy), str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "errors.npz: damaged" in err
    assert main(["report", str(run_copy)]) == 0  # report recomputes the errors, so it does not need the file


def test_legacy_results_without_schema_still_load(run_copy, reg):
    _edit_doc(run_copy, lambda d: [d.pop("schema"), d.pop("run_id")])
    res = results_module.Results.load(run_copy)
    assert res.doc["schema"] == "markerbench-results/1" and res.run_id is None and len(res.rows) == 2
