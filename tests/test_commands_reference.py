"""``markerbench reference``: its throughput ratios use run's baseline rule, or --baseline."""

from __future__ import annotations

import pytest

from markerbench.commands.reference import make_reference

SMALL = {"datasets": ["dots"], "n": 40, "tune_n": 20, "timing_n": 8, "repeats": 2, "progress": False}


@pytest.mark.parametrize("baseline, expected", [(None, "brightest-pixel"), ("position-only", "position-only")])
def test_reference_baseline_follows_runs_rule(registry, baseline, expected):
    res = make_reference(None, detectors="brightest-pixel,position-only", baseline=baseline, **SMALL)
    assert res.doc["config"]["baseline_detector"] == expected
    assert {r["fps_ratio_baseline"] for r in res.rows} == {expected}
    assert f"ratio to {expected} timed in the same round" in res.doc["protocol"]["timing"]


def test_reference_without_timing_records_no_baseline(registry):
    res = make_reference(None, detectors="brightest-pixel", fps=False, **SMALL)
    assert res.doc["config"]["baseline_detector"] is None
