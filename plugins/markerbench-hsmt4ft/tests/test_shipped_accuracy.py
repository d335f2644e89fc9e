"""The shipped hsmt4ft, hsmt4ft-s2-refine and hsmt4ft-wider meet meaningful bounds on a small test set (issue 3).

Full-size figures (32,000 samples, beside corner-subpix) come from `markerbench run`;
this pins that the committed weights are the trained ones, not a regression.
"""

from __future__ import annotations

import pytest

import markerbench
from markerbench_hsmt4ft.catalog import MODELS_DIR


@pytest.mark.skipif(not (MODELS_DIR / "hsmt4ft.onnx").exists(), reason="hsmt4ft is not shipped")
def test_shipped_hsmt4ft_bound_on_2000_samples() -> None:
    res = markerbench.run(detectors="hsmt4ft", dataset="synthetic-easy", n=2000, tune_n=1000, fps=False,
                          progress=False, bootstrap=0)
    row = res.rows[0]
    assert row["status"] == "ok", row.get("error")
    assert row["rmse_axis_px"] <= 0.12
    assert row["f1"] >= 0.98


@pytest.mark.skipif(not (MODELS_DIR / "hsmt4ft-s2-refine.onnx").exists(), reason="hsmt4ft-s2-refine is not shipped")
def test_shipped_s2_refine_bound_on_2000_samples() -> None:
    # hsmt4ft-s2 alone reads ~0.20 px here: a refiner that stopped refining fails this.
    res = markerbench.run(detectors="hsmt4ft-s2-refine", dataset="synthetic-easy", n=2000, tune_n=1000, fps=False,
                          progress=False, bootstrap=0)
    row = res.rows[0]
    assert row["status"] == "ok", row.get("error")
    assert row["rmse_axis_px"] <= 0.06
    assert row["f1"] >= 0.99


@pytest.mark.skipif(not (MODELS_DIR / "hsmt4ft-wider.onnx").exists(), reason="hsmt4ft-wider is not shipped")
def test_shipped_wider_beats_the_papers_figure_on_2000_samples() -> None:
    # The paper's Wider reads 0.067; these weights read 0.038 here (0.0386 on 32,000 test
    # samples). The widened weights shipped before read 0.081 and fail this.
    res = markerbench.run(detectors="hsmt4ft-wider", dataset="synthetic-easy", n=2000, tune_n=1000, fps=False,
                          progress=False, bootstrap=0)
    row = res.rows[0]
    assert row["status"] == "ok", row.get("error")
    assert row["rmse_axis_px"] <= 0.06
    assert row["f1"] >= 0.99
