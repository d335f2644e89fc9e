"""The metric table: every metric's name, unit, better direction, modes and definition.

The scorers, results, ``compare``, the bootstrap and the reports all read this table,
so adding a metric is one :class:`Metric` entry and, for a per-row metric, one function
of a :class:`Tally` (the counts a scorer accumulates over a split at the row's
threshold). Metrics that need several rows at once (the common-subset RMSE, the
efficiency against the Cramér–Rao bound) have no per-row function: the run's finishing
step (:mod:`markerbench.scoring.coverage`) fills them in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Protocol

import numpy as np

PATCH, FRAME = "patch", "frame"
BOTH = frozenset({PATCH, FRAME})

#: Localisation-recall grid: t from 1e-3 to 4 px, log-spaced (loc_auc is the normalised area).
LOC_GRID_PX = np.geomspace(1e-3, 4.0, 121)


class Tally(Protocol):
    """What a scorer has accumulated over one split at a fixed threshold."""

    mode: str
    n: int  # samples (patches or frames)
    n_pos: int  # true markers
    tp: int
    fp: int
    tn: int | None  # patch mode only (frames have no per-image decision)
    sum_sq: float  # sum over true positives of dx^2 + dy^2
    sum_dx: float  # sum over true positives of (prediction - truth) in x
    sum_dy: float

    def quantile(self, q: float) -> float | None:
        """The q-quantile of the true positives' Euclidean errors (None without any)."""

    def matched_within(self, t: np.ndarray) -> np.ndarray:
        """Number of true positives with error <= each t (same shape as ``t``)."""

    def worst_sum_sq(self, share: float) -> float | None:
        """Sum of dx^2 + dy^2 over the worst ``share`` of the true positives (None without any).

        ``share * tp`` matches' worth, largest errors first; the match on the boundary counts
        with its fraction, so the figure moves smoothly with ``tp`` (see :func:`worst_share`).
        """


@dataclass(frozen=True)
class Metric:
    """One metric. ``better``: "lower", "higher" or None (a count or a setting, never gated)."""

    name: str
    unit: str
    better: str | None
    modes: frozenset[str]
    definition: str
    compute: Callable[[Tally], float | int | None] | None = None
    #: in the results.json columns fixed by the design contract
    design: bool = False
    #: shown in compare's deltas (the gate itself reads ``gated``)
    compared: bool = True
    #: compare's gate applies its tolerance to this metric (see workflows/compare.py)
    gated: bool = False


def _div(a: float, b: float) -> float | None:
    return a / b if b else None


def _rmse(t: Tally) -> float | None:
    return math.sqrt(t.sum_sq / t.tp) if t.tp else None


def _rmse_axis(t: Tally) -> float | None:
    r = _rmse(t)
    return None if r is None else r / math.sqrt(2)


def _fn(t: Tally) -> int:
    return t.n_pos - t.tp


def _f1(t: Tally) -> float | None:
    return _div(2 * t.tp, 2 * t.tp + t.fp + _fn(t))


def _accuracy(t: Tally) -> float | None:
    return None if t.mode != PATCH or t.tn is None else _div(t.tp + t.tn, t.n)


#: The tail whose share of the squared error says whether an RMSE rests on a few matches.
WORST_SHARE = 0.001
#: The share of matches the trimmed RMSE keeps (the best ones).
TRIM_KEEP = 0.99
#: A row whose worst 0.1 % of matches carry more than this share of the MSE gets a note: its
#: RMSE is fragile. For Gaussian errors the worst 0.1 % carry about 0.8 % (a chi-square-2 tail).
FRAGILE_MSE_SHARE = 0.25


def worst_share(t: Tally) -> float | None:
    """Share of the sum of squared errors carried by the worst ``WORST_SHARE`` of the matches."""
    tail = t.worst_sum_sq(WORST_SHARE) if t.tp else None
    return None if tail is None or t.sum_sq <= 0 else min(1.0, tail / t.sum_sq)


def _rmse_trimmed(t: Tally) -> float | None:
    if not t.tp:
        return None
    # Exact total minus the (large, so well-binned) worst 1 %; never below 0 from binning.
    kept = max(0.0, t.sum_sq - (t.worst_sum_sq(1 - TRIM_KEEP) or 0.0))
    return math.sqrt(kept / (TRIM_KEEP * t.tp))


def n_worst(tp: int | None) -> int:
    """About how many matches the worst ``WORST_SHARE`` spans (at least one), for notes."""
    return max(1, math.floor(WORST_SHARE * tp + 0.5)) if tp else 0


def loc_recall(t: Tally, grid: np.ndarray = LOC_GRID_PX) -> np.ndarray:
    """The localisation-recall curve: share of all true markers matched within each t (grid,)."""
    if not t.n_pos:
        return np.full(grid.shape, np.nan)
    return np.asarray(t.matched_within(grid), dtype=np.float64) / t.n_pos


def _loc_auc(t: Tally) -> float | None:
    if not t.n_pos:
        return None
    # Normalised over log t: the mean of the curve on the log-uniform grid (trapezoids).
    y, u = loc_recall(t), np.log(LOC_GRID_PX)
    return float(np.sum((y[1:] + y[:-1]) * np.diff(u)) / 2 / (u[-1] - u[0]))


METRICS: list[Metric] = [
    Metric("n_samples", "", None, BOTH, "samples scored (patches, or frames in frame mode)",
           lambda t: t.n, design=True, compared=False),
    Metric("n_positive", "", None, BOTH, "true markers among them", lambda t: t.n_pos, design=True,
           compared=False),
    Metric("rmse_px", "px", "lower", BOTH, "sqrt(mean(dx^2 + dy^2)) over true positives (Euclidean)", _rmse,
           design=True, gated=True),
    Metric("rmse_axis_px", "px", "lower", BOTH,
           "sqrt(mean over both axes of d^2) over true positives = rmse_px/sqrt(2), the paper's Table I RMSE",
           _rmse_axis, design=True),
    Metric("median_err_px", "px", "lower", BOTH, "median Euclidean error of the true positives",
           lambda t: t.quantile(0.5), design=True),
    Metric("p95_err_px", "px", "lower", BOTH, "95th percentile of the true positives' Euclidean errors",
           lambda t: t.quantile(0.95), design=True),
    Metric("rmse_trimmed_px", "px", "lower", BOTH,
           "rmse_px over the best 99 % of the true positives (the worst 1 % left out, the boundary match by its "
           "fraction): what rmse_px is without its outliers", _rmse_trimmed),
    Metric("mse_share_worst_0p1pct", "", None, BOTH,
           "share of the true positives' summed squared error (dx^2 + dy^2) carried by the worst 0.1 % of them "
           f"(about 0.008 for Gaussian errors; above {FRAGILE_MSE_SHARE:g} rmse_px rests on a few outliers)",
           worst_share),
    Metric("precision", "", "higher", BOTH, "true positives / detections called positive",
           lambda t: _div(t.tp, t.tp + t.fp), design=True),
    Metric("recall", "", "higher", BOTH, "true positives / true markers", lambda t: _div(t.tp, t.n_pos),
           design=True),
    Metric("f1", "", "higher", BOTH, "2 TP / (2 TP + FP + FN)", _f1, design=True, gated=True),
    Metric("accuracy", "", "higher", frozenset({PATCH}),
           "patch mode: share of samples whose marker/no-marker decision is right (a far-off detection is wrong)",
           _accuracy, design=True),
    Metric("loc_auc", "", "higher", BOTH,
           "area under the localisation-recall curve (share of all true markers matched within t px, t log-spaced "
           "0.001..4 px, misses never found), normalised to 0..1 over log t", _loc_auc),
    Metric("bias_x_px", "px", None, BOTH, "mean signed error in x (prediction minus truth) over true positives",
           lambda t: _div(t.sum_dx, t.tp)),
    Metric("bias_y_px", "px", None, BOTH, "mean signed error in y (prediction minus truth) over true positives",
           lambda t: _div(t.sum_dy, t.tp)),
    Metric("n_tp", "", None, BOTH, "true positives", lambda t: t.tp, compared=False),
    Metric("n_fp", "", None, BOTH, "false positives (a positive called far off counts here and as a miss)",
           lambda t: t.fp, compared=False),
    Metric("n_fn", "", None, BOTH, "misses", _fn, compared=False),
    Metric("n_tn", "", None, frozenset({PATCH}), "true negatives", lambda t: t.tn, compared=False),
    # Filled in from several rows at once (scoring/coverage.py), so no per-row function.
    Metric("rmse_axis_common_px", "px", "lower", BOTH,
           "rmse_axis over the positives that every ok, non-oracle row of the same dataset matched"),
    Metric("n_common", "", None, BOTH, "how many positives rmse_axis_common_px is taken over", compared=False),
    Metric("crlb_axis_px", "px", None, frozenset({PATCH}),
           "RMS over the matched test positives of the per-sample Cramér–Rao bound on one coordinate, nuisance "
           "parameters unknown (datasets whose renderer and noise model are known)", compared=False),
    Metric("efficiency", "", "higher", frozenset({PATCH}),
           "crlb_axis_px / rmse_axis_px on the same samples (1 = at the physical limit)"),
]


def names(mode: str | None = None, *, design: bool | None = None) -> list[str]:
    """Metric names in table order, optionally for one mode or only the design columns."""
    return [m.name for m in METRICS if (mode is None or mode in m.modes)
            and (design is None or m.design == design)]


def get(name: str) -> Metric:
    for m in METRICS:
        if m.name == name:
            return m
    raise KeyError(f"unknown metric {name!r}; known: {', '.join(names())}")


def per_row(mode: str) -> Iterator[Metric]:
    """The metrics a scorer computes for a row in ``mode``."""
    return (m for m in METRICS if mode in m.modes and m.compute is not None)


def compute_all(t: Tally) -> dict[str, float | int | None]:
    """Every per-row metric of ``t``'s mode; metrics of the other mode are None."""
    out: dict[str, float | int | None] = {m.name: None for m in METRICS if m.compute is not None}
    for m in per_row(t.mode):
        out[m.name] = m.compute(t)
    return out


def compared() -> list[str]:
    """The metrics whose deltas ``compare`` shows."""
    return [m.name for m in METRICS if m.compared]


def lower_is_better(name: str) -> bool:
    return get(name).better == "lower"


def register(metric: Metric) -> None:
    """Add a metric to the table (plugins and tests); names must be new."""
    if any(m.name == metric.name for m in METRICS):
        raise ValueError(f"metric {metric.name!r} is already in the table")
    METRICS.append(metric)


def unregister(name: str) -> None:
    METRICS[:] = [m for m in METRICS if m.name != name]


def rows_for_docs(metrics: Iterable[Metric] | None = None) -> list[tuple[str, str, str, str, str]]:
    """(name, unit, better, modes, definition) per metric, for the report's definitions section."""
    return [(m.name, m.unit or "-", m.better or "-", ", ".join(sorted(m.modes)), m.definition)
            for m in (METRICS if metrics is None else metrics)]
