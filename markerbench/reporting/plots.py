"""The report's figures, drawn with matplotlib's object API (no pyplot, no global backend).

Each ``*_figure`` function returns a matplotlib :class:`~matplotlib.figure.Figure` (so a
test can read the plotted data back from its axes); the matching plot function renders it
into a :class:`Plot` holding PNG bytes. Nothing is written here. Output is deterministic:
the default style is applied in a context and PNG metadata carries no software version.

Every figure draws a detector with the style ``style.style_map`` gives its name and, past
``style.PANEL_MAX`` detectors, splits into one panel per related group with the other
detectors drawn faintly behind; legends sit outside the axes.
"""

from __future__ import annotations

import contextlib
import math
import re
import textwrap
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any, Iterator, Mapping, Sequence

import matplotlib.style
import numpy as np
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import LogFormatterSciNotation

from markerbench.reporting import fmt
from markerbench.reporting.style import (CONTEXT, REFERENCE, Group, Style, grid_shape, panel_groups, row_name,
                                         style_map)
from markerbench.reporting.summary import matching_radius
from markerbench.reporting.tables import dataset_label, detector_label, is_ok, result_rows
from markerbench.scoring.table import LOC_GRID_PX

DPI = 100
LEGEND_FONT = 7
#: Localisation-recall thresholds, px (log-spaced 0.001..4): the grid loc_auc is computed on.
LOC_GRID = LOC_GRID_PX


@dataclass
class Plot:
    filename: str  # relative to the report folder, e.g. "plots/error_distribution.png"
    title: str
    caption: str
    png: bytes
    notes: list[str] = field(default_factory=list)
    #: Figures of one kind drawn once per detector (bias maps, say) share a group; the report
    #: folds each group into one collapsed block instead of stacking them all.
    group: str = ""


def error_key(row: Mapping[str, Any]) -> str:
    from markerbench.running.variants import row_key

    return f"{row_key(row)}|{row.get('dataset')}"


# ----------------------------------------------------------------------------- shared drawing


@contextlib.contextmanager
def styled() -> Iterator[None]:
    """matplotlib's default style, whatever the caller's rcParams (drawing and saving both)."""
    with rc_context(), matplotlib.style.context("default"):
        yield


def render_png(fig: Figure) -> bytes:
    """The figure as PNG bytes (then cleared: a rendered figure is not drawn again)."""
    with styled():
        FigureCanvasAgg(fig)
        buf = BytesIO()
        fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    fig.clear()
    return buf.getvalue()


def _clean(values: Any) -> np.ndarray:
    if values is None:
        return np.zeros(0)
    a = np.asarray(values, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def figure(width: float, height: float) -> Figure:
    """A figure with constrained layout (it makes room for legends outside the axes)."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def run_styles(results: Mapping[str, Any]) -> tuple[dict[str, Style], list[Group]]:
    """The report's style per detector name and its panel groups (one computation per report)."""
    rows = result_rows(results)
    members = [(row_name(r), str(r.get("plugin") or "")) for r in rows]
    groups = panel_groups(members)
    return style_map([m for m, _ in members], [g.names for g in groups]), groups


def panels(groups: Sequence[Group], panel_w: float = 3.9, panel_h: float = 2.9, legend_w: float = 2.3,
           max_cols: int = 2, sharex: bool = True, sharey: bool = True, extra_h: float = 0.5
           ) -> tuple[Figure, list[Axes]]:
    """One axes per group in a grid (shared axes), room beside each for its legend."""
    nrows, ncols = grid_shape(len(groups), max_cols)
    fig = figure(ncols * (panel_w + legend_w), nrows * panel_h + extra_h)
    grid = fig.subplots(nrows, ncols, squeeze=False, sharex=sharex, sharey=sharey)
    axes = list(grid.ravel())
    for ax in axes[len(groups):]:
        ax.set_axis_off()  # a grid cell left empty
    for i, (ax, g) in enumerate(zip(axes, groups)):
        if g.title:
            ax.set_title(g.title, fontsize=9)
        if i + ncols >= len(groups):  # nothing drawn below it: show its x tick labels though they are shared
            ax.xaxis.set_tick_params(labelbottom=True)
    return fig, axes[:len(groups)]


def legend_outside(ax: Axes, **kw: Any) -> None:
    """The panel's legend to the right of its axes, never over the data."""
    handles, labels = ax.get_legend_handles_labels()
    # A line drawn in turns with others (interleaved dashes) keys as a plain solid line.
    handles = [Line2D([], [], color=h.get_color(), marker=h.get_marker(), markersize=h.get_markersize(),
                      markeredgecolor=h.get_markeredgecolor(), linewidth=1.5)
               if isinstance(h, Line2D) and h.get_gid() == INTERLEAVED else h for h in handles]
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  fontsize=LEGEND_FONT, frameon=False, **kw)


def note_below(fig: Figure, text: str) -> None:
    """A figure-wide note under the axes, wrapped to the figure's width (constrained layout leaves room)."""
    width = max(40, int(fig.get_figwidth() * 17))  # characters of 7 pt text per line
    fig.supxlabel(textwrap.fill(text, width), fontsize=7, ha="left", x=0.01, multialignment="left")


class PlainLogFormatter(LogFormatterSciNotation):
    """Log-axis labels: decades as powers of ten, the ticks between them as plain numbers (0.6, 2)."""

    def __call__(self, x: float, pos: Any = None) -> str:
        text = super().__call__(x, pos)
        decade = x > 0 and abs(math.log10(x) - round(math.log10(x))) < 1e-9
        return f"{x:g}" if text and not decade else text


def log_scale(ax: Axes, which: str = "y") -> None:
    """Put ``which`` axis of ``ax`` on a log scale labelled by :class:`PlainLogFormatter`."""
    (ax.set_yscale if which == "y" else ax.set_xscale)("log")
    (ax.yaxis if which == "y" else ax.xaxis).set_minor_formatter(PlainLogFormatter(labelOnlyBase=False))


def _datasets(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out: list[str] = []
    for r in rows:
        if dataset_label(r) not in out:
            out.append(dataset_label(r))
    return out


def _safe(text: str) -> str:
    """``synthetic-easy (test)`` -> ``synthetic-easy_test``: a file-name part."""
    return re.sub(r"_+", "_", "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)).strip("_")


def _per_dataset(rows: Sequence[Mapping[str, Any]], stem: str, title: str
                 ) -> list[tuple[str, str, str, list[dict[str, Any]]]]:
    """(dataset label, filename, title, rows) per dataset of a figure drawn once per dataset.

    A run on one dataset keeps the plain name (``plots/STEM.png``); with several, each
    dataset gets its own figure, named after it, so that no figure mixes datasets.
    """
    labels = _datasets(rows)
    if len(labels) <= 1:
        return [(labels[0] if labels else "", f"plots/{stem}.png", title, list(rows))]
    return [(d, f"plots/{stem}_{_safe(d)}.png", f"{title} — {d}", [r for r in rows if dataset_label(r) == d])
            for d in labels]


def crlb_euclidean(results: Mapping[str, Any], dataset: str | None) -> float | None:
    """The dataset's Cramér–Rao bound as a Euclidean error scale: √2 × the per-axis bound (px)."""
    for d in (results.get("coverage") or {}).get("datasets") or []:
        label = dataset_label({"dataset": d.get("dataset"), "split": d.get("split")})
        if dataset in (None, "", label, d.get("dataset")):
            b = fmt.number(d.get("crlb_axis_px"))
            if b is not None and b > 0:
                return math.sqrt(2.0) * b
    return None


def _context(ax: Axes, xs: Sequence[float], ys: Sequence[float]) -> None:
    """Every detector of the figure, grey, behind a panel's own."""
    if len(xs):
        ax.scatter(xs, ys, s=14, color=CONTEXT, zorder=1, linewidths=0, label="_context")


# ----------------------------------------------------------------------------- throughput


@dataclass(frozen=True)
class Throughput:
    """A row's best throughput: the higher of single-call and batched, with its spread."""

    fps: float
    batched: bool
    iqr: float | None
    batch_size: int | None


def best_throughput(row: Mapping[str, Any]) -> Throughput | None:
    single, batch = fmt.number(row.get("fps_single")), fmt.number(row.get("fps_batch"))
    options = [(v, b) for v, b in ((single, False), (batch, True)) if v is not None and v > 0]
    if not options:
        return None
    fps, batched = max(options, key=lambda o: o[0])
    iqr = fmt.number(row.get("fps_batch_iqr" if batched else "fps_single_iqr"))
    size = fmt.number(row.get("batch_size")) if batched else None
    return Throughput(fps, batched, iqr, int(size) if size else None)


def _interval(row: Mapping[str, Any], key: str) -> tuple[float, float] | None:
    ci = row.get(f"{key}_ci")
    if isinstance(ci, (list, tuple)) and len(ci) == 2:
        lo, hi = fmt.number(ci[0]), fmt.number(ci[1])
        if lo is not None and hi is not None:
            return lo, hi
    return None


def accuracy_vs_throughput_figure(results: Mapping[str, Any], rows: Sequence[Mapping[str, Any]] | None = None,
                                  dataset: str = "") -> tuple[Figure, list[str]]:
    """Per-axis RMSE against the better of single and batched throughput, one panel per group.

    Returns the figure and its notes (the rows that could not be plotted).
    """
    rows = [r for r in (rows if rows is not None else result_rows(results)) if is_ok(r)]
    styles, groups = run_styles(results)
    points: dict[str, tuple[Mapping[str, Any], float, float, Throughput]] = {}
    skipped: list[str] = []
    for r in rows:
        t, y = best_throughput(r), fmt.number(r.get("rmse_axis_px"))
        if t is None or y is None or y <= 0:
            skipped.append(detector_label(r))
        else:
            points[row_name(r)] = (r, t.fps, y, t)
    groups = [g for g in (Group(g.title, tuple(n for n in g.names if n in points)) for g in groups) if g.names]
    with styled():
        if not groups:
            fig = figure(8, 5)
            ax = fig.subplots()
            ax.text(0.5, 0.5, "no FPS measured", ha="center", va="center", transform=ax.transAxes)
            ax.set(xlabel="throughput (images/s)", ylabel="RMSE per axis (px)")
            return fig, _not_plotted(skipped)
        fig, axes = panels(groups)
        all_x = [p[1] for p in points.values()]
        all_y = [p[2] for p in points.values()]
        for ax, g in zip(axes, groups):
            _context(ax, all_x, all_y)
            for name in g.names:
                r, x, y, t = points[name]
                st = styles[name]
                xerr = None if t.iqr is None else [[min(t.iqr / 2, 0.9 * x)], [t.iqr / 2]]
                ci = _interval(r, "rmse_axis_px")
                yerr = None if ci is None else [[max(y - ci[0], 0.0)], [max(ci[1] - y, 0.0)]]
                label = detector_label(r) + (f" (batched{f', B={t.batch_size}' if t.batch_size else ''})"
                                             if t.batched else " (single)")
                ax.errorbar([x], [y], xerr=xerr, yerr=yerr, fmt="none", ecolor=st.colour, elinewidth=0.9,
                            capsize=2, zorder=2, alpha=0.8)
                ax.scatter([x], [y], s=46, marker=st.marker, zorder=3, linewidths=1.4,
                           facecolors=st.colour if t.batched else "white", edgecolors=st.colour, label=label)
            log_scale(ax, "x")
            log_scale(ax, "y")
            ax.set_xlabel("throughput (images/s, best of single and batched)", fontsize=8)
            ax.set_ylabel("RMSE per axis (px)", fontsize=8)
            ax.grid(True, which="both", alpha=0.25)
            legend_outside(ax)
        axes[0].margins(x=0.15, y=0.15)
        where = f" — {dataset}" if dataset else ""
        fig.suptitle(f"Accuracy vs throughput{where} (lower right is better)", fontsize=11)
        extra = ("filled: batched (detect_batch) is the faster; hollow: single calls (detect); bars: 95 % interval "
                 "of the RMSE (vertical) and the interquartile range of the timing repeats (horizontal); grey: the "
                 "other detectors")
        if skipped:
            extra += "; not plotted (no FPS or RMSE): " + ", ".join(skipped)
        note_below(fig, extra)
    return fig, _not_plotted(skipped)


def _not_plotted(labels: Sequence[str]) -> list[str]:
    return [f"Not plotted (FPS or rmse_axis_px missing): {', '.join(labels)}."] if labels else []


def accuracy_vs_throughput(results: Mapping[str, Any]) -> list[Plot]:
    out = []
    for ds, filename, title, rows in _per_dataset(result_rows(results), "accuracy_vs_throughput",
                                                  "Accuracy vs throughput"):
        fig, notes = accuracy_vs_throughput_figure(results, rows, ds)
        out.append(Plot(filename, title,
                        "Per-axis RMSE (the paper's definition) against the higher of single-call and batched "
                        "throughput: filled markers are batched (`detect_batch`), hollow ones single calls; "
                        "vertical bars are the RMSE's 95 % bootstrap interval where the run has one, horizontal "
                        "bars the interquartile range of the timing repeats. FPS measured on this machine only.",
                        render_png(fig), notes))
    return out


# ----------------------------------------------------------------------------- error distribution


def error_distribution_figure(results: Mapping[str, Any], errors: Mapping[str, Any],
                              rows: Sequence[Mapping[str, Any]] | None = None, dataset: str = ""
                              ) -> tuple[Figure, list[str]]:
    """One line per detector, sorted by median error: 5–95 % whisker, interquartile box, median marker.

    Returns the figure and its notes (the rows without true positives).
    """
    rows = [r for r in (rows if rows is not None else result_rows(results)) if is_ok(r)]
    styles, _ = run_styles(results)
    radius = matching_radius(results)
    stats, missing = [], []
    for r in rows:
        e = _clean(errors.get(error_key(r)))
        if e.size == 0:
            missing.append(detector_label(r))
            continue
        q = np.percentile(e, [5, 25, 50, 75, 95])
        stats.append((r, e.size, q))
    stats.sort(key=lambda s: (s[2][2], detector_label(s[0])))
    with styled():
        fig = figure(9.0, 1.4 + 0.26 * max(len(stats), 3))
        ax = fig.subplots()
        floor = 1e-4  # log axis: an error of exactly 0 (a whole-pixel hit) is drawn at the floor
        for i, (r, n, q) in enumerate(stats):
            st = styles[row_name(r)]
            q = np.maximum(q, floor)
            ax.hlines(i, q[0], q[4], color=st.colour, linewidth=1.0)
            ax.hlines(i, q[1], q[3], color=st.colour, linewidth=6.0, alpha=0.45)
            ax.plot([q[2]], [i], marker=st.marker, color=st.colour, markersize=6, linestyle="none",
                    markeredgecolor="black", markeredgewidth=0.5, label=detector_label(r))
        ax.set_yticks(range(len(stats)))
        ax.set_yticklabels([f"{detector_label(r)} (n={n:,})" for r, n, _ in stats], fontsize=7)
        ax.set_ylim(max(len(stats), 1) - 0.5, -0.5)  # the most precise on top
        log_scale(ax, "x")
        ax.axvline(radius, color=REFERENCE, linestyle=":", linewidth=1, label=f"matching radius {radius:g} px")
        bound = crlb_euclidean(results, dataset or None)
        if bound is not None:
            ax.axvline(bound, color=REFERENCE, linestyle="--", linewidth=1,
                       label=f"Cramér–Rao bound ×√2 ({fmt.rmse(bound)} px)")
        ax.set_xlabel("Euclidean error of true positives (px, log scale)", fontsize=8)
        ax.grid(True, axis="x", which="both", alpha=0.25)
        if not stats:
            ax.text(0.5, 0.5, "no true positives to plot", ha="center", va="center", transform=ax.transAxes)
        handles = [h for h, lab in zip(*ax.get_legend_handles_labels()) if lab.startswith(("matching", "Cramér"))]
        if handles:
            ax.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=2, fontsize=LEGEND_FONT,
                      frameon=False, borderaxespad=0.0)
        where = f" — {dataset}" if dataset else ""
        fig.suptitle(f"Error distribution{where}: median (marker), interquartile range (box), 5–95 % (line)",
                     fontsize=10)
        if missing:
            note_below(fig, "no true positives: " + ", ".join(missing))
    return fig, [f"No true-positive errors for: {', '.join(missing)}."] if missing else []


def error_distribution(results: Mapping[str, Any], errors: Mapping[str, Any]) -> list[Plot]:
    out = []
    for ds, filename, title, rows in _per_dataset(result_rows(results), "error_distribution", "Error distribution"):
        fig, notes = error_distribution_figure(results, errors, rows, ds)
        out.append(Plot(filename, title,
                        "Euclidean error of each detector's true positives, most precise first: the marker is the "
                        "median, the box the interquartile range, the line the 5th to 95th percentile (log "
                        "scale); the dashed line is the dataset's Cramér–Rao bound as a Euclidean error "
                        "(√2 × per axis) where known.", render_png(fig), notes))
    return out


# ----------------------------------------------------------------------------- localisation recall


def loc_recall(errors: Any, n_positive: int, grid: np.ndarray = LOC_GRID) -> np.ndarray:
    """The share of all positives matched within each t of ``grid``: count(err <= t) / n_positive."""
    e = np.sort(_clean(errors))
    return np.searchsorted(e, grid, side="right") / float(n_positive)


def _loc_rows(rows: Sequence[Mapping[str, Any]], errors: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    out = []
    for r in rows:
        n = fmt.number(r.get("n_positive"))
        if is_ok(r) and n and r.get("loc_auc") is not None and error_key(r) in errors:
            out.append(r)
    return out


def localisation_recall_figure(results: Mapping[str, Any], errors: Mapping[str, Any],
                               rows: Sequence[Mapping[str, Any]] | None = None, dataset: str = ""
                               ) -> tuple[Figure, list[str]]:
    """Localisation-recall curves (share of all positives matched within t px), one panel per group.

    Returns the figure and its notes (curves that coincide, drawn apart).
    """
    rows = _loc_rows(rows if rows is not None else result_rows(results), errors)
    styles, groups = run_styles(results)
    by_name = {row_name(r): r for r in rows}
    groups = [g for g in (Group(g.title, tuple(n for n in g.names if n in by_name)) for g in groups) if g.names]
    bound = crlb_euclidean(results, dataset or None)
    with styled():
        fig, axes = panels(groups or [Group("", ())], sharey=True)
        curves = {n: loc_recall(errors[error_key(r)], int(fmt.number(r["n_positive"]))) for n, r in by_name.items()}
        every: list[list[str]] = []
        for ax, g in zip(axes, groups):
            for other in curves.values():
                ax.plot(LOC_GRID, other, color=CONTEXT, linewidth=0.7, zorder=1, label="_context")
            clusters = coincident_lines({n: (LOC_GRID, curves[n]) for n in g.names})
            every += clusters
            shift = spread(clusters)
            for name in g.names:
                r, st = by_name[name], styles[name]
                ax.plot(LOC_GRID, curves[name], color=st.colour, marker=st.marker, markersize=4, zorder=3,
                        label=f"{detector_label(r)} (AUC {fmt.ratio(r.get('loc_auc'))})",
                        **line_kw(shift.get(name, (0, 1)), step=12))
        for ax in axes:
            if bound is not None:
                ax.axvline(bound, color=REFERENCE, linestyle="--", linewidth=1, zorder=2,
                           label=f"Cramér–Rao bound ×√2 = {fmt.rmse(bound)} px")
            log_scale(ax, "x")
            ax.set(xlim=(LOC_GRID[0], LOC_GRID[-1]), ylim=(0.0, 1.02))
            ax.set_xlabel("error threshold t (px, Euclidean, log scale)", fontsize=8)
            ax.set_ylabel("share of all positives matched within t", fontsize=8)
            ax.grid(True, which="both", alpha=0.25)
            legend_outside(ax)
        if not rows:
            axes[0].text(0.5, 0.5, "no localisation-recall data", ha="center", va="center",
                         transform=axes[0].transAxes)
        where = f" — {dataset}" if dataset else ""
        fig.suptitle(f"Localisation recall{where}", fontsize=11)
        note = coincidence_note(every, {n: detector_label(r) for n, r in by_name.items()})
        if note:
            note_below(fig, note)
    return fig, [note] if note else []


def localisation_recall(results: Mapping[str, Any], errors: Mapping[str, Any]) -> list[Plot]:
    out = []
    for ds, filename, title, rows in _per_dataset(_loc_rows(result_rows(results), errors), "localisation_recall",
                                                  "Localisation recall"):
        fig, notes = localisation_recall_figure(results, errors, rows, ds)
        out.append(Plot(filename, title,
                        "Share of all true markers matched within t px (t log-spaced 0.001 to 4 px; misses never "
                        "count), the curve whose normalised area is Loc. AUC. The dashed line is the dataset's "
                        "Cramér–Rao bound as a Euclidean error scale (√2 × the per-axis bound, the RMS error "
                        "of an efficient detector): one at the physical limit, unbiased with Gaussian errors, "
                        "matches 63 % of the markers it finds within it. Grey: the other detectors.",
                        render_png(fig), notes))
    return out


# ----------------------------------------------------------------------------- precision-recall


#: Dash patterns telling the datasets of a multi-dataset figure apart.
DASHES: tuple[Any, ...] = ("-", (0, (5, 2)), (0, (1.5, 1.5)), (0, (6, 2, 1.5, 2)), (0, (3, 3)), (0, (1, 3)))
SEGMENT_PT = 5.0  # dash length of coinciding curves: n such curves take turns along the line
INTERLEAVED = "interleaved"  # the gid of such a line (its legend key is drawn solid)


def _clusters(items: Mapping[str, np.ndarray], same: Any) -> list[list[str]]:
    clusters: list[list[str]] = []
    for name, v in items.items():
        for c in clusters:
            if same(items[c[0]], v):
                c.append(name)
                break
        else:
            clusters.append([name])
    return [c for c in clusters if len(c) > 1]


def coincident_lines(series: Mapping[str, tuple[Sequence[float], Sequence[float]]], tol: float = 0.002,
                     log: bool = False) -> list[list[str]]:
    """Names whose lines (same x) coincide: y within ``tol`` everywhere (in log10 units with ``log``)."""
    def key(x: Sequence[float], y: Sequence[float]) -> np.ndarray:
        y = np.asarray(y, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            y = np.where(y > 0, np.log10(y), np.nan) if log else y
        return np.concatenate([np.asarray(x, float), y])

    def same(a: np.ndarray, b: np.ndarray) -> bool:
        if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)) or np.isnan(a).all():
            return False
        return bool(np.nanmax(np.abs(a - b)) <= tol)

    return _clusters({n: key(x, y) for n, (x, y) in series.items()}, same)


def coincident(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], tol: float = 0.003) -> list[list[str]]:
    """Names whose precision-recall curves coincide (within ``tol`` everywhere), in drawing order."""
    grid = np.linspace(0.0, 1.0, 201)

    def resample(rc: np.ndarray, p: np.ndarray) -> np.ndarray:
        if rc.size == 0:
            return np.full(grid.shape, np.nan)
        order = np.argsort(rc, kind="stable")
        inside = (grid >= rc.min() - 1e-9) & (grid <= rc.max() + 1e-9)
        return np.where(inside, np.interp(grid, rc[order], p[order]), np.nan)

    def same(a: np.ndarray, b: np.ndarray) -> bool:
        return bool(np.array_equal(np.isnan(a), np.isnan(b)) and np.nanmax(np.abs(a - b), initial=0.0) <= tol)

    return _clusters({n: resample(np.asarray(r, float), np.asarray(p, float)) for n, (r, p) in curves.items()}, same)


def spread(clusters: Sequence[Sequence[str]]) -> dict[str, tuple[int, int]]:
    """Each coinciding line's (place k, cluster size n); lines not listed are drawn as usual."""
    return {name: (k, len(c)) for c in clusters for k, name in enumerate(c)}


def interleaved(k: int, n: int) -> Any:
    """The k-th of n dash patterns that take turns along one path, so that every colour shows
    while each line stays exactly on its data (no offset)."""
    return (k * SEGMENT_PT, (SEGMENT_PT, (n - 1) * SEGMENT_PT))


def marks(k: int, n: int, step: int = 1) -> Any:
    """``markevery`` for the k-th of n coinciding lines: markers staggered, each point marked once."""
    return step if n <= 1 else (k * step, n * step)


def line_kw(place: tuple[int, int], linestyle: Any = "-", step: int = 1, linewidth: float = 1.5) -> dict[str, Any]:
    """Keyword arguments of ``Axes.plot`` for a line at ``place`` = (k, n) of its coinciding cluster
    ((0, 1): it coincides with none and is drawn as ``linestyle``)."""
    k, n = place
    if n <= 1:
        return {"linestyle": linestyle, "linewidth": linewidth, "markevery": step}
    return {"linestyle": interleaved(k, n), "linewidth": linewidth + 0.5, "markevery": marks(k, n, step),
            "gid": INTERLEAVED}


def coincidence_note(clusters: Sequence[Sequence[str]], labels: Mapping[str, str] | None = None) -> str:
    """One sentence naming the lines drawn apart because they coincide (empty if none do)."""
    if not clusters:
        return ""
    labels = labels or {}
    names = "; ".join(" = ".join(labels.get(n, n) for n in c) for c in clusters)
    return f"Identical curves, drawn in turns (interleaved dashes) so that each colour shows: {names}."


def pr_curves_figure(results: Mapping[str, Any]) -> tuple[Figure, list[str]]:
    """Precision against recall over all thresholds, one panel per group; returns the figure and notes."""
    rows = [r for r in result_rows(results) if is_ok(r) and r.get("pr_curve")]
    styles, groups = run_styles(results)
    multi = len(_datasets(rows)) > 1
    by_name: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_name.setdefault(row_name(r), []).append(r)
    groups = [g for g in (Group(g.title, tuple(n for n in g.names if n in by_name)) for g in groups) if g.names]
    dataset_dash = {d: DASHES[i % len(DASHES)] for i, d in enumerate(_datasets(rows))}
    notes: list[str] = []
    with styled():
        fig, axes = panels(groups or [Group("", ())], panel_w=3.6, panel_h=3.2)
        for ax, g in zip(axes, groups):
            members = [(n, r) for n in g.names for r in by_name[n]]
            labels = {f"{n}|{dataset_label(r)}": detector_label(r) + (f" [{dataset_label(r)}]" if multi else "")
                      for n, r in members}
            curves = {f"{n}|{dataset_label(r)}": (np.asarray(r["pr_curve"]["recall"], float),
                                                  np.asarray(r["pr_curve"]["precision"], float)) for n, r in members}
            clusters = coincident(curves)
            shift = spread(clusters)
            for cluster in clusters:
                notes.append(", ".join(labels[k] for k in cluster) + " have the same precision-recall curve, drawn "
                             "in turns (interleaved dashes) so that each colour shows.")
            for name, r in members:
                key = f"{name}|{dataset_label(r)}"
                st = styles[name]
                k, n = shift.get(key, (0, 1))
                rc, p = curves[key]
                ap = fmt.ratio(fmt.number(r.get("ap")))
                ax.plot(rc, p, color=st.colour, zorder=3, label=f"{labels[key]} (AP {ap})",
                        **line_kw((k, n), dataset_dash[dataset_label(r)] if multi else "-"))
                op_p, op_r = fmt.number(r.get("precision")), fmt.number(r.get("recall"))
                if op_p is not None and op_r is not None:  # the operating point at the tuned threshold
                    # Coinciding points are drawn concentric, the first largest, so that every colour shows.
                    ax.plot([op_r], [op_p], marker=st.marker, color=st.colour, markersize=6 + 3 * (n - 1 - k),
                            linestyle="none", markeredgecolor="black", markeredgewidth=0.5, zorder=4 + k,
                            clip_on=False)
            ax.set(xlim=(0.0, 1.03), ylim=(0.0, 1.03))
            ax.set_xlabel("recall (share of true points found)", fontsize=8)
            ax.set_ylabel("precision (envelope, share of detections right)", fontsize=8)
            ax.grid(True, alpha=0.25)
            legend_outside(ax)
        if not rows:
            axes[0].text(0.5, 0.5, "no frame-mode rows", ha="center", va="center", transform=axes[0].transAxes)
        fig.suptitle("Precision-recall over all score thresholds (markers: the tuned operating point)", fontsize=10)
        if notes:
            note_below(fig, " ".join(notes))
    return fig, notes


def pr_curves(results: Mapping[str, Any]) -> Plot:
    fig, notes = pr_curves_figure(results)
    return Plot("plots/pr_curves.png", "Precision-recall curves",
                "Precision envelope against recall on the test split, one curve per detector; markers show the "
                "operating point at the threshold chosen on the tune split.", render_png(fig), notes)


def all_figures(results: Mapping[str, Any]) -> bool:
    """Whether the run asked for every figure (else the summary's: error distribution, accuracy vs
    throughput, precision-recall). Runs before the option drew them all."""
    config = results.get("config") or {}
    return bool(config.get("all_figures", config.get("detector_figures", True)))


def make_plots(results: Mapping[str, Any], errors: Mapping[str, Any] | None) -> Sequence[Plot]:
    """Every figure of a run's report, in report order."""
    errors = errors or {}
    plots = [*error_distribution(results, errors), *accuracy_vs_throughput(results)]
    if all_figures(results) and _loc_rows(result_rows(results), errors):
        plots += localisation_recall(results, errors)
    if any(r.get("pr_curve") for r in result_rows(results)):
        plots.append(pr_curves(results))
    return plots
