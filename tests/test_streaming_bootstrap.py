"""The streamed Poisson bootstrap: seeded, independent of how the cache is read, equal to the
dense computation it replaces, covering the full-sample estimates, paired, and flat in memory."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from markerbench.running.predictions import PATCH_DTYPE, PredictionWriter
from markerbench.scoring import uncertainty as U
from markerbench.scoring.metrics import HIST_BIN_PX


def _records(n: int, err_scale: float, p_call: float, seed: int, err: np.ndarray | None = None) -> np.ndarray:
    """(n,) PATCH_DTYPE: even samples positive with errors |N(0, err_scale)| (or ``err``), every
    sample a candidate, positives called with probability ``p_call``, negatives with 0.1."""
    rng = np.random.default_rng(seed)
    has_gt = np.arange(n) % 2 == 0
    rec = np.zeros(n, dtype=PATCH_DTYPE)
    rec["index"] = np.arange(n)
    rec["has_gt"] = has_gt
    rec["gt_x"] = np.where(has_gt, 10.0, np.nan)
    rec["gt_y"] = rec["gt_x"]
    e = np.abs(rng.normal(0, err_scale, n)) if err is None else err
    ang = rng.uniform(0, 2 * np.pi, n)
    rec["has_pred"] = True
    rec["x"] = np.where(has_gt, 10.0, 5.0) + e * np.cos(ang)
    rec["y"] = np.where(has_gt, 10.0, 5.0) + e * np.sin(ang)
    rec["score"] = (rng.random(n) < np.where(has_gt, p_call, 0.1)).astype(np.float64)
    return rec


def _row(name: str, source, max_samples: int | None = None) -> U._Row:
    return U._Row({"detector": name, "dataset": "toy", "split": "test", "threshold": 0.5, "status": "ok"},
                  source, 4.0, max_samples)


@pytest.fixture(scope="module")
def pair():
    return [_row("a", _records(3000, 0.3, 0.9, 1)), _row("b", _records(3000, 0.05, 0.7, 2))]


def test_poisson_weights_are_poisson_one_and_do_not_depend_on_the_chunking():
    keys = U.resample_keys(5, 4)
    w = U.poisson_weights(keys, 0, 200_000)
    assert w.shape == (4, 200_000) and np.all(w == np.rint(w)) and w.min() >= 0
    assert abs(w.mean() - 1) < 0.005 and abs(w.var() - 1) < 0.01
    assert abs(np.mean(w == 0) - math.exp(-1)) < 0.003 and abs(np.mean(w == 2) - math.exp(-1) / 2) < 0.003
    # sample s of resample k is the same weight however the samples are cut into chunks
    parts = np.concatenate([U.poisson_weights(keys, s, min(808, 200_000 - s)) for s in range(0, 200_000, 808)],
                           axis=1)
    assert np.array_equal(parts, w)
    # and resample k's weights depend on (seed, k) alone
    assert np.array_equal(U.resample_keys(5, 10)[:4], keys)
    with pytest.raises(ValueError):
        U.poisson_weights(keys, 4, 10)


def test_same_seed_same_intervals_other_seed_others(pair):
    a = U.bootstrap(pair, 200, seed=3)
    b = U.bootstrap(pair, 200, seed=3)
    c = U.bootstrap(pair, 200, seed=4)
    for m in U.METRICS + ("pair_rmse",):
        assert np.array_equal(a[m], b[m], equal_nan=True), m
        assert not np.array_equal(a[m], c[m], equal_nan=True), m
    # the first 100 resamples of a 200-resample run are a 100-resample run
    d = U.bootstrap(pair, 100, seed=3)
    assert np.array_equal(d["median_err_px"], a["median_err_px"][:100])
    assert np.allclose(d["rmse_px"], a["rmse_px"][:100], rtol=1e-12)


def test_chunk_size_changes_nothing(pair):
    ref = U.bootstrap(pair, 120, seed=0)
    for chunk in (8, 808, 2048, 65_536):
        got = U.bootstrap(pair, 120, seed=0, chunk=chunk)
        # counts and medians are sums of integers: exact; squared-error sums to rounding
        for m in ("precision", "recall", "f1", "median_err_px"):
            assert np.array_equal(got[m], ref[m], equal_nan=True), (chunk, m)
        for m in ("rmse_px", "rmse_axis_px", "pair_rmse"):
            assert np.allclose(got[m], ref[m], rtol=1e-12, equal_nan=True), (chunk, m)
        assert np.array_equal(got["n_both"], ref["n_both"])
    with pytest.raises(ValueError):
        U.bootstrap(pair, 10, chunk=100)


@pytest.mark.parametrize("n", [400, 3000])
def test_equals_the_dense_weighted_computation(n, monkeypatch):
    """Every resampled metric, the median's two-level histogram included, equals the same
    weights applied to whole arrays (at 400 samples some medians need the second pass)."""
    recs = [_records(n, 0.3, 0.9, 11), _records(n, 0.05, 0.7, 12)]
    rows = [_row(name, rec) for name, rec in zip("ab", recs)]
    refined = []
    real = U._refine

    def spy(row, hist, keys, ks, size):
        refined.append(ks.size)
        return real(row, hist, keys, ks, size)

    monkeypatch.setattr(U, "_refine", spy)
    boot = U.bootstrap(rows, 64, seed=9)
    if n == 400:
        assert sum(refined) > 0  # the second pass ran and is checked below
    w = U.poisson_weights(U.resample_keys(9, 64), 0, n)  # (64, n)
    outs = [r.outcome(rec) for r, rec in zip(rows, recs)]
    pos = w @ recs[0]["has_gt"].astype(float)
    for j, o in enumerate(outs):
        dense = U._metrics(w @ o.tp, w @ o.fp, pos, w @ o.e2)
        for m, v in dense.items():
            assert np.allclose(boot[m][:, j], v, rtol=1e-12, equal_nan=True), m
        # lower weighted median of the binned errors, as the former sorted-cumsum estimator
        binned = (np.floor(np.sqrt(o.e2[o.tp_idx]) / HIST_BIN_PX) + 0.5) * HIST_BIN_PX
        order = np.argsort(binned, kind="stable")
        cum = np.cumsum(w[:, o.tp_idx[order]], axis=1)
        k = np.argmax(cum >= 0.5 * cum[:, -1:], axis=1)
        assert np.allclose(boot["median_err_px"][:, j], binned[order][k], rtol=0, atol=1e-12)
    for i in range(2):
        for j in range(2):
            both = (w * outs[i].tp) @ outs[j].tp
            err = (w * outs[i].e2) @ outs[j].tp
            assert np.allclose(boot["pair_rmse"][:, i, j], np.sqrt(err / both), rtol=1e-12)
    assert boot["n_both"][0, 1] == int(outs[0].tp @ outs[1].tp)


def test_intervals_cover_the_full_sample_estimates():
    rows = [_row("a", _records(4000, 0.3, 0.9, 21)), _row("b", _records(4000, 0.1, 0.8, 22))]
    boot = U.bootstrap(rows, 300, seed=0)
    for j, r in enumerate(rows):
        p = U.point(r)
        for m in U.METRICS:
            lo, hi = U._interval(boot[m][:, j])
            assert lo < p[m] < hi, (r.row["detector"], m, lo, p[m], hi)
            # about the width a normal approximation expects: sd of the mean of 4,000 samples
            assert hi - lo < 0.25 * p[m], m
    lo, hi = U._interval(boot["pair_rmse"][:, 0, 1])
    assert lo < boot["pair_rmse_point"][0, 1] < hi


def test_point_median_is_patch_scorers():
    from markerbench.running.predictions import from_records
    from markerbench.scoring.metrics import PatchScorer

    rec = _records(5000, 0.2, 0.9, 31)
    scorer = PatchScorer(threshold=0.5, radius=4.0)
    scorer.update(from_records(rec))
    p = U.point(_row("a", rec))
    assert p["median_err_px"] == pytest.approx(scorer.quantile(0.5), abs=1e-12)
    assert p["recall"] == pytest.approx(scorer.tp / scorer.n_pos)


def test_paired_design_separates_a_small_real_difference_from_noise():
    """b's errors are a's times 1.03 on the same samples: the separate intervals overlap, but with the
    same weights for both rows the paired difference is clearly below 0; a copy of a is noise."""
    n = 6000
    err = np.abs(np.random.default_rng(41).normal(0, 0.3, n))
    a = _row("a", _records(n, 0.3, 0.9, 42, err=err))
    b = _row("b", _records(n, 0.3, 0.9, 42, err=err * 1.03))
    a2 = _row("a-copy", _records(n, 0.3, 0.9, 42, err=err * (1 + 1e-5 * np.random.default_rng(43).standard_normal(n))))
    rows = [a, b, a2]
    boot = U.bootstrap(rows, 400, seed=0)
    ia, ib = U._interval(boot["rmse_px"][:, 0]), U._interval(boot["rmse_px"][:, 1])
    assert ia[1] > ib[0]  # unpaired, the two would be "inside the noise"
    verdicts = {(c["metric"], c["a"], c["b"]): c for c in U.compare(rows, boot)}
    ab = verdicts[("rmse_px", "a", "b")]
    assert ab["verdict"] == "A better" and ab["ci"][1] < 0 and ab["n_both"] == boot["n_both"][0, 1] > 0
    assert verdicts[("rmse_px", "a", "a-copy")]["verdict"] == "inside the noise"
    assert verdicts[("f1", "a", "b")]["verdict"] == "inside the noise"  # identical calls: F1 differs by 0
    assert verdicts[("f1", "a", "b")]["ci"] == [0.0, 0.0]


def _write_cache(path: Path, n: int) -> Path:
    w = PredictionWriter(path, n)
    for s in range(0, n, 50_000):
        rec = _records(min(50_000, n - s), 0.2, 0.9, s)
        rec["index"] += s
        w.write(rec)
    w.close()
    return path


def test_memory_does_not_grow_with_the_number_of_samples(tmp_path):
    peaks = {}
    for n in (20_000, 400_000):
        path = _write_cache(tmp_path / f"a{n}.npy", n)
        tracemalloc.start()
        rows = [_row("a", path), _row("b", path)]
        boot = U.bootstrap(rows, 40, seed=0)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert np.isfinite(boot["median_err_px"]).all()
    # 20x the samples; the former bootstrap held (resamples x n) weights and per-row arrays over n
    assert peaks[400_000] < 1.2 * peaks[20_000] + 2**20, peaks


def test_max_samples_truncates_to_the_first_samples(tmp_path):
    path = _write_cache(tmp_path / "c.npy", 30_000)
    full = np.load(path)
    r = _row("a", path, max_samples=10_000)
    assert r.truncated and r.n == 10_000
    ref = _row("a", full[:10_000])
    assert r.key == ref.key and r.point_sums[:3] == ref.point_sums[:3]
    a, b = U.bootstrap([r], 30, seed=1), U.bootstrap([ref], 30, seed=1)
    assert np.array_equal(a["median_err_px"], b["median_err_px"])
