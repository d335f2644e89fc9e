"""Robustness sweeps and the synthetic-controlled dataset they run on."""

from __future__ import annotations

import json

import numpy as np
import pytest

from markerbench.commands.cli import main
from markerbench.dataset import SPLITS
from markerbench.errors import UsageError
from markerbench.datasets.synthetic.controlled import NUISANCES, SyntheticControlled, gaussian_blur
from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, checksums, manifest_path
from markerbench.workflows.sweep import crossing, parse_vary, points, run_sweep


def test_controlled_bytes_match_the_manifest():
    stored = json.loads(manifest_path(SyntheticControlled).read_text())
    for split in SPLITS:
        got = checksums(SyntheticControlled().iter_chunks(split, BLOCK_SIZE), 0)
        assert got == stored["checksums"][split], "regenerate: python -m markerbench.datasets.synthetic.controlled"
    assert stored == json.loads(json.dumps(SyntheticControlled().manifest()))


def test_controlled_draws_do_not_depend_on_the_options():
    base = next(SyntheticControlled().iter_chunks("test", 200))
    for opt in ({"blur": 2.0}, {"noise": 10.0}, {"scale": 0.5}, {"angle": 0.0}, {"contrast": 0.3},
                {"perspective": 60.0}):
        other = next(SyntheticControlled(**opt).iter_chunks("test", 200))
        assert all(np.array_equal(a, b) for a, b in zip(base.points, other.points)), opt
        assert not np.array_equal(base.images, other.images), opt
        if "blur" not in opt and "noise" not in opt:  # marker nuisances leave the negatives alone
            assert np.array_equal(base.images[1::2], other.images[1::2]), opt
    later = list(SyntheticControlled(blur=1.0).iter_chunks("test", 300, 100, start=1000))
    whole = list(SyntheticControlled(blur=1.0).iter_chunks("test", 1300, 100))[10:]
    assert all(np.array_equal(a.images, b.images) for a, b in zip(later, whole))


def test_gaussian_blur_preserves_constants_and_mean():
    flat = np.full((2, 24, 24), 77.0, np.float32)
    assert np.allclose(gaussian_blur(flat, 1.5), 77.0)
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (1, 24, 24)).astype(np.float32)
    out = gaussian_blur(img, 1.0)
    assert out.std() < img.std() and abs(out.mean() - img.mean()) < 2


def test_parse_vary_and_points():
    assert parse_vary("blur=0:3:7", NUISANCES) == ("blur", [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    for bad in ("blur", "blur=0:3", "blurr=0:1:2", "blur=0:x:3", "noise=0:500:3", "blur=0:1:0"):
        with pytest.raises(UsageError):
            parse_vary(bad, NUISANCES)
    vary = [("blur", [0.0, 1.0]), ("noise", [0.0, 5.0, 10.0])]
    assert len(points(vary)) == 5 and len(points(vary, grid=True)) == 6
    assert crossing([0, 1, 2], [1.0, 0.95, 0.85]) == pytest.approx(1.5)
    assert crossing([0, 1], [1.0, 0.95]) is None


def test_sweep_writes_curves_for_every_detector(tmp_path, capsys):
    out = tmp_path / "sw"
    code = main(["sweep", "--detectors", "shi-tomasi,corner-subpix,corner-subpix-oracle", "--vary", "blur=0:3:3",
                 "--vary", "noise=0:30:3", "--n", "80", "--tune-n", "40", "--out", str(out), "--quiet"])
    assert code == 0
    doc = json.loads((out / "sweep.json").read_text())
    rows = doc["results"]
    assert len(rows) == 3 * 6 and all(r["status"] == "ok" for r in rows)
    for var in ("blur", "noise"):
        for metric in ("rmse_axis_px", "f1", "accuracy"):
            assert (out / "plots" / f"sweep_{metric}_vs_{var}.png").stat().st_size > 1000
        per = {(r["detector"], r[var]) for r in rows if r["variable"] == var}
        assert per == {(d, v) for d in ("shi-tomasi", "corner-subpix", "corner-subpix-oracle")
                       for v in (0.0, 1.5, 3.0) if var == "blur"} | {
            (d, v) for d in ("shi-tomasi", "corner-subpix", "corner-subpix-oracle")
            for v in (0.0, 15.0, 30.0) if var == "noise"}
    r0 = rows[0]
    for key in ("rmse_px", "rmse_axis_px", "f1", "accuracy", "threshold", "blur", "noise", "scale", "angle",
                "contrast", "perspective", "variable", "value"):
        assert key in r0
    csv = (out / "sweep.csv").read_text().splitlines()
    assert len(csv) == 1 + len(rows) and csv[0].startswith("point,variable,value,blur,noise")
    report = (out / "report.md").read_text()
    assert "## Headline" in report and "sweep_f1_vs_noise.png" in report
    assert [h["variable"] for h in doc["headline"]] == ["blur", "noise"] and doc["headline"][0]["text"]
    # Same seed at every point: noise hurts, more noise hurts more (for the fair detector).
    f1 = {r["noise"]: r["f1"] for r in rows if r["variable"] == "noise" and r["detector"] == "shi-tomasi"}
    assert f1[30.0] < f1[0.0]


def test_sweep_grid_and_bad_usage(tmp_path, capsys):
    res = run_sweep(detectors="shi-tomasi", vary=[("contrast", [0.2, 1.0]), ("angle", [0.0, 45.0])], grid=True,
                    n=40, tune_n=20, progress=False, out=tmp_path / "g")
    assert len(res.rows) == 4 and {(r["contrast"], r["angle"]) for r in res.rows} == {
        (0.2, 0.0), (0.2, 45.0), (1.0, 0.0), (1.0, 45.0)}
    assert (tmp_path / "g" / "plots" / "sweep_f1_vs_angle.png").exists()
    assert main(["sweep", "--vary", "nope=0:1:2", "--out", str(tmp_path / "x")]) == 2
    assert "unknown nuisance" in capsys.readouterr().err


def test_sweep_timing_is_interleaved_per_point():
    res = run_sweep(detectors="shi-tomasi,corner-subpix", vary=[("blur", [0.0, 1.0])], n=100, tune_n=60, fps=True,
                    timing_n=32, repeats=3, progress=False)
    assert res.doc["config"]["timing"] == "interleaved" and res.doc["config"]["baseline_detector"] == "corner-subpix"
    assert len(res.doc["results"]) == 4
    for row in res.doc["results"]:
        assert row["timing_protocol"] == "interleaved, 3 rounds" and row["fps_batch"] > 0
        assert row["fps_ratio_baseline"] == "corner-subpix"
        if row["detector"] == "corner-subpix":
            assert row["fps_batch_ratio"] == 1.0  # timed in the same rounds as itself, at its own point
