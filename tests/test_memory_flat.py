"""Flat memory: the benchmark's ratio gate, and the post-run passes (coverage, error analysis)
streaming or bounding their reads of the predictions cache."""

from __future__ import annotations

import importlib.util
import math
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from markerbench.running.predictions import PATCH_DTYPE, PredictionWriter, cache_name
from markerbench.scoring import analysis, coverage

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "memory_flat.py"


def _benchmark():
    spec = importlib.util.spec_from_file_location("memory_flat", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_gate_passes_at_and_below_the_ratio_and_fails_above():
    mf = _benchmark()
    assert mf.gate(200.0, 240.0, 1.25) == (1.2, 0)
    assert mf.gate(200.0, 250.0, 1.25) == (1.25, 0)
    ratio, status = mf.gate(200.0, 251.0, 1.25)
    assert status == 1 and ratio == pytest.approx(1.255)


def test_main_prints_the_ratio_and_exits_by_the_gate(monkeypatch, capsys):
    mf = _benchmark()
    peaks = {"2000": (100.0, 1.0), "40000": (130.0, 2.0)}
    monkeypatch.setattr(mf, "peak_rss_mib", lambda argv: peaks[argv[argv.index("--n") + 1]])
    assert mf.main(["--small", "2000", "--big", "40000"]) == 1  # 1.30 > 1.25
    out = capsys.readouterr().out
    assert "ratio 40,000 / 2,000 patches: 1.300" in out and "FAIL" in out
    assert mf.main(["--small", "2000", "--big", "40000", "--max-ratio", "1.3"]) == 0
    assert "1.300 (max 1.30: ok)" in capsys.readouterr().out

    def failing(argv):
        raise mf.RunFailed("command failed: x")

    monkeypatch.setattr(mf, "peak_rss_mib", failing)
    assert mf.main(["--small", "10", "--big", "20"]) == 2


@pytest.mark.slow
def test_benchmark_run_is_flat_at_a_small_size():
    """The real thing at 2,000 vs 40,000 patches (about a minute): within the default gate."""
    proc = subprocess.run([sys.executable, str(SCRIPT), "--small", "2000", "--big", "40000", "--bootstrap", "200"],
                          check=False, capture_output=True, text=True, cwd=ROOT, timeout=900)
    m = re.search(r"ratio 40,000 / 2,000 patches: ([0-9.]+)", proc.stdout)
    assert m, proc.stdout + proc.stderr
    assert proc.returncode == 0 and float(m.group(1)) <= 1.25, proc.stdout


def _write(pred_dir: Path, name: str, n: int, scale: float, p_call: float) -> None:
    """A PATCH_DTYPE cache of ``n`` samples (even ones positive) for row ``name``."""
    w = PredictionWriter(pred_dir / cache_name(name, "toy", "test"), n)
    rng = np.random.default_rng(len(name))
    for s in range(0, n, 50_000):
        k = min(50_000, n - s)
        rec = np.zeros(k, PATCH_DTYPE)
        rec["index"] = np.arange(s, s + k)
        has = rec["index"] % 2 == 0
        rec["has_gt"] = has
        rec["gt_x"] = np.where(has, 10.0, np.nan)
        rec["gt_y"] = rec["gt_x"]
        rec["has_pred"] = True
        e, a = np.abs(rng.normal(0, scale, k)), rng.uniform(0, 2 * np.pi, k)
        rec["x"], rec["y"] = rec["gt_x"] + e * np.cos(a), rec["gt_y"] + e * np.sin(a)
        rec["x"] = np.where(has, rec["x"], 5.0)
        rec["y"] = np.where(has, rec["y"], 5.0)
        rec["score"] = (rng.random(k) < p_call).astype(float)
        w.write(rec)
    w.close()


def _doc(names: list[str], oracle: str | None = None) -> dict:
    rows = [{"detector": name, "dataset": "toy", "split": "test", "status": "ok", "threshold": 0.5,
             "recall": 0.9, "oracle": name == oracle} for name in names]
    return {"config": {"radius_px": 4.0}, "results": rows}


def test_coverage_streams_the_same_common_subset(tmp_path):
    names = ["wide", "narrow", "oracle"]
    for name, scale, p in zip(names, (1.5, 0.1, 0.05), (0.95, 0.6, 0.99)):
        _write(tmp_path, name, 100_000, scale, p)
    doc = coverage.add_coverage(_doc(names, oracle="oracle"), tmp_path)
    # the in-memory definition it replaces
    recs = [np.load(tmp_path / cache_name(n, "toy", "test")) for n in names]
    hits = [coverage._hits(r, rec, 4.0) for r, rec in zip(doc["results"], recs)]
    common = hits[0] & hits[1]
    for r, rec, hit in zip(doc["results"], recs, hits):
        mask = common & hit if r["oracle"] else common
        dx, dy = rec["x"][mask] - rec["gt_x"][mask], rec["y"][mask] - rec["gt_y"][mask]
        assert r["n_common"] == int(mask.sum()) > 1000
        assert r["rmse_axis_common_px"] == pytest.approx(math.sqrt(np.mean(np.r_[dx * dx, dy * dy])), rel=1e-12)
    assert doc["coverage"]["datasets"][0]["n_common"] == int(common.sum())
    assert doc["coverage"]["datasets"][0]["rows_in_common"] == ["wide", "narrow"]


def test_coverage_and_analysis_reads_do_not_grow_with_n(tmp_path):
    peaks = {}
    for n in (20_000, 400_000):
        folder = tmp_path / str(n)
        for name, scale in (("a", 0.3), ("b", 0.1)):
            _write(folder, name, n, scale, 0.9)
        tracemalloc.start()
        doc = coverage.add_coverage(_doc(["a", "b"]), folder)
        loaded = analysis._load_rows(doc, folder, analysis.MAX_SAMPLES)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert [len(rec) for _, rec in loaded] == [min(n, analysis.MAX_SAMPLES)] * 2
        assert doc["results"][0]["n_common"] > 0
    # 20x the samples: at most the error analysis's bounded first 50,000 records more
    extra = 2 * (analysis.MAX_SAMPLES - 20_000) * PATCH_DTYPE.itemsize
    assert peaks[400_000] < 1.1 * peaks[20_000] + extra + 2**20, peaks
