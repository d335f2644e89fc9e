"""When a number is fragile: the share of the squared error carried by the worst 0.1 % of
matches, the 99 % trimmed RMSE, the row note that says so, and the finishing step's
progress lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markerbench.scoring import coverage, fairness, table
from markerbench.scoring.frame_metrics import FrameMatches, FrameScorer
from markerbench.scoring.metrics import HIST_BIN_PX, PatchPredictions, PatchScorer


def _patch(err_xy: np.ndarray, chunks: int = 1) -> PatchScorer:
    """A patch scorer fed positives whose predictions are off by ``err_xy`` (every one a true positive)."""
    n = len(err_xy)
    gt = np.full((n, 2), 16.0)
    s = PatchScorer(threshold=0.5)
    for idx in np.array_split(np.arange(n), chunks):
        s.update(PatchPredictions(np.ones(idx.size, bool), gt[idx], np.ones(idx.size, bool), gt[idx] + err_xy[idx],
                                  np.ones(idx.size)))
    return s


def _frame(err_xy: np.ndarray) -> dict:
    n = len(err_xy)
    s = FrameScorer(threshold=0.5)
    s.update(FrameMatches(np.ones(n), np.ones(n, bool), np.asarray(err_xy, float), n, 1))
    return s.result()


def _errors(n: int = 2000, sigma: float = 0.02, outliers: tuple[float, ...] = (), seed: int = 0) -> np.ndarray:
    """Gaussian per-axis errors, the last len(outliers) replaced by x-offsets of those sizes (px)."""
    e = np.random.default_rng(seed).normal(0.0, sigma, (n, 2))
    for i, size in enumerate(outliers):
        e[n - 1 - i] = (size, 0.0)
    return e


def _exact(e: np.ndarray) -> dict:
    """The definitions, straight from sorted squared errors (whole matches: tp is a multiple of 1000)."""
    e2 = np.sort((e ** 2).sum(axis=1))
    n = len(e2)
    k_worst, k_keep = n // 1000, n * 99 // 100
    return {"share": e2[-k_worst:].sum() / e2.sum(), "trimmed": math.sqrt(e2[:k_keep].mean()),
            "rmse": math.sqrt(e2.mean()), "clean": math.sqrt(e2[:-k_worst].mean())}


def test_two_outliers_in_2000_carry_the_mse_and_the_trimmed_rmse_does_not_move():
    # The measured case: ~2,000 matches near 0.027 px, and two patches far off.
    e = _errors(outliers=(1.3, 1.2))
    ref = _exact(e)
    r = _patch(e).result()
    assert r["mse_share_worst_0p1pct"] == pytest.approx(ref["share"], rel=1e-3)
    assert r["mse_share_worst_0p1pct"] > table.FRAGILE_MSE_SHARE
    assert r["rmse_trimmed_px"] == pytest.approx(ref["trimmed"], rel=1e-3)
    # rmse_px rests on the two: without them it is about the trimmed figure's scale, not rmse_px's.
    assert r["rmse_px"] > 1.5 * ref["clean"] and r["rmse_trimmed_px"] < 1.1 * ref["clean"]
    assert r["median_err_px"] == pytest.approx(np.median(np.hypot(*e.T)), abs=HIST_BIN_PX)
    # Frame mode keeps exact errors: the same definitions give the same figures.
    f = _frame(e)
    assert f["mse_share_worst_0p1pct"] == pytest.approx(ref["share"], rel=1e-12)
    assert f["rmse_trimmed_px"] == pytest.approx(ref["trimmed"], rel=1e-12)


def test_gaussian_errors_are_not_fragile():
    # A chi-square-2 tail: the worst 0.1 % carry (1 + ln 1000) / 1000, about 0.8 %, of the MSE.
    e = _errors(n=200_000, sigma=0.05, seed=1)
    r = _patch(e).result()
    assert r["mse_share_worst_0p1pct"] == pytest.approx((1 + math.log(1000)) / 1000, rel=0.1)
    assert r["rmse_trimmed_px"] == pytest.approx(r["rmse_px"], rel=0.05) and r["rmse_trimmed_px"] < r["rmse_px"]
    row = {"status": "ok", "n_tp": r["n_tp"], **r}
    assert coverage.fragile_rmse_note(row) is None and coverage.row_warnings(row) == []


def test_fewer_than_1000_matches_weigh_the_worst_by_its_fraction():
    # 500 matches: the worst 0.1 % is half a match, so the largest error counts half.
    e = _errors(n=500, outliers=(2.0,))
    e2 = (e ** 2).sum(axis=1)
    for r in (_patch(e).result(), _frame(e)):
        assert r["mse_share_worst_0p1pct"] == pytest.approx(0.5 * e2.max() / e2.sum(), rel=1e-3)
        kept = np.sort(e2)[:495].sum()  # 99 % of 500 = 495 whole matches
        assert r["rmse_trimmed_px"] == pytest.approx(math.sqrt(kept / 495), rel=1e-3)


def test_figures_do_not_depend_on_chunking_and_need_true_positives():
    e = _errors(outliers=(0.9,))
    whole, parts = _patch(e).result(), _patch(e, chunks=7).result()
    for k in ("mse_share_worst_0p1pct", "rmse_trimmed_px"):
        assert whole[k] == pytest.approx(parts[k], rel=1e-12)
    empty = PatchScorer(threshold=0.5).result()
    assert empty["mse_share_worst_0p1pct"] is None and empty["rmse_trimmed_px"] is None
    # Every error exactly 0: no squared error to share, a trimmed RMSE of (almost) 0.
    zero = _frame(np.zeros((10, 2)))
    assert zero["mse_share_worst_0p1pct"] is None and zero["rmse_trimmed_px"] == 0.0


def test_the_metric_table_defines_both_and_never_gates_them():
    trimmed, share = table.get("rmse_trimmed_px"), table.get("mse_share_worst_0p1pct")
    assert trimmed.better == "lower" and trimmed.unit == "px" and not trimmed.gated
    assert share.better is None and not share.gated and "0.1 %" in share.definition
    assert {"rmse_trimmed_px", "mse_share_worst_0p1pct", "median_err_px"} <= set(table.compared())
    assert table.n_worst(2000) == 2 and table.n_worst(500) == 1 and table.n_worst(0) == 0


def test_row_note_names_the_outliers_and_the_trimmed_rmse():
    e = _errors(outliers=(1.3, 1.2))
    r = _patch(e).result()
    row = {"status": "ok", **r}
    notes = coverage.row_warnings(row)
    assert len(notes) == 1
    assert notes[0].startswith("rmse_px rests on 2 outliers: the worst 0.1 % of the 2,000 matches carry")
    assert f"{r['rmse_trimmed_px']:.4f} px (per axis {r['rmse_trimmed_px'] / math.sqrt(2):.4f})" in notes[0]
    assert f"(rmse_px {r['rmse_px']:.4f}, per axis {r['rmse_axis_px']:.4f})" in notes[0]
    # A failed row gets no note; a share at the limit is not fragile.
    assert coverage.row_warnings({**row, "status": "failed"}) == []
    assert coverage.fragile_rmse_note({**row, "mse_share_worst_0p1pct": table.FRAGILE_MSE_SHARE}) is None


def test_add_coverage_puts_the_note_in_the_warnings_column():
    e = _errors(outliers=(1.3, 1.2))
    doc = {"results": [{"status": "ok", "detector": "x", "dataset": "d", "split": "test", **_patch(e).result()}]}
    coverage.add_coverage(doc, None)
    assert any("rests on 2 outliers" in w for w in doc["results"][0]["warnings"])


def test_finish_names_each_phase_and_their_times(tmp_path, capsys):
    (tmp_path / "predictions").mkdir()
    lines: list[str] = []
    fairness.finish({"results": []}, tmp_path, None, bootstrap=10, progress=lines.append)
    assert len(lines) == 3, lines
    assert lines[0].startswith("coverage:") and lines[1].startswith("bootstrap: 95 % intervals, 10 resamples")
    assert lines[2].startswith("finishing took") and "coverage" in lines[2] and "bootstrap" in lines[2]
    # No callback: nothing said; the CLI's printer writes to stderr unless quiet.
    fairness.finish({"results": []}, tmp_path, None, bootstrap=10)
    assert capsys.readouterr().err == ""
    assert fairness.stderr_progress(False) is None
    say = fairness.stderr_progress(None)
    assert say is not None
    say("bootstrap: 1000 resamples ...")
    assert capsys.readouterr().err == "markerbench: bootstrap: 1000 resamples ...\n"
