"""``markerbench sweep --baseline``: the same flag and default as run's."""

from __future__ import annotations

from markerbench.workflows.sweep import run_sweep


def test_sweep_baseline_is_chosen_like_runs():
    kw = dict(detectors="shi-tomasi,corner-subpix", vary=[("blur", [0.0])], n=60, tune_n=40, fps=True,
              timing_n=16, repeats=2, progress=False)
    assert run_sweep(**kw).doc["config"]["baseline_detector"] == "corner-subpix"
    res = run_sweep(**kw, baseline="shi-tomasi")
    assert res.doc["config"]["baseline_detector"] == "shi-tomasi"
    assert {r["fps_ratio_baseline"] for r in res.rows} == {"shi-tomasi"}
