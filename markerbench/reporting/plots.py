"""The report's figures, drawn with matplotlib's object API (no pyplot, no global backend).

Each function returns a :class:`Plot` holding PNG bytes; nothing is written here.
Output is deterministic: the default style is applied in a context and PNG metadata
carries no software version.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from io import BytesIO
from typing import Any, Mapping, Sequence

import matplotlib.style
import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from markerbench.reporting import fmt
from markerbench.reporting.summary import matching_radius
from markerbench.reporting.tables import detector_label, is_ok, multi_dataset, result_rows

DPI = 100


@dataclass
class Plot:
    filename: str  # relative to the report folder, e.g. "plots/error_distribution.png"
    title: str
    caption: str
    png: bytes
    notes: list[str] = field(default_factory=list)


def error_key(row: Mapping[str, Any]) -> str:
    from markerbench.running.variants import row_key

    return f"{row_key(row)}|{row.get('dataset')}"


def _label(row: Mapping[str, Any], multi: bool) -> str:
    return detector_label(row) + (f" [{row.get('dataset')}]" if multi else "")


def _colours(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def _render(fig: Figure) -> bytes:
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


def error_distribution(results: Mapping[str, Any], errors: Mapping[str, Any]) -> Plot:
    """ECDF (and histogram) of the Euclidean error of true positives, 0 to the matching radius."""
    radius = matching_radius(results)
    rows = [r for r in result_rows(results) if is_ok(r)]
    multi = multi_dataset(rows)
    colours = _colours(len(rows))
    missing: list[str] = []
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(12, 4.8))
        ax_cdf, ax_hist = fig.subplots(1, 2)
        bins = np.linspace(0.0, radius, 41)
        drawn = 0
        for row, colour in zip(rows, colours):
            e = _clean(errors.get(error_key(row)))
            label = _label(row, multi)
            if e.size == 0:
                missing.append(label)
                continue
            drawn += 1
            e = np.sort(e)
            x = np.concatenate([[0.0], e, [radius]])
            y = np.concatenate([[0.0], np.arange(1, e.size + 1) / e.size, [1.0]])
            style = "--" if row.get("oracle") else "-"
            ax_cdf.step(x, y, where="post", color=colour, linestyle=style, linewidth=1.4,
                        label=f"{label} (n={e.size:,}, median {fmt.rmse(np.median(e))})")
            ax_hist.hist(np.clip(e, 0.0, radius), bins=bins, weights=np.full(e.size, 1.0 / e.size),
                         histtype="step", color=colour, linestyle=style, linewidth=1.2, label=label)
        ax_cdf.set(xlim=(0.0, radius), ylim=(0.0, 1.0), xlabel="Euclidean error of true positives (px)",
                   ylabel="fraction of true positives ≤ error", title="Error ECDF")
        ax_hist.set(xlim=(0.0, radius), xlabel="Euclidean error of true positives (px)",
                    ylabel="fraction per bin", title=f"Error histogram ({len(bins) - 1} bins)")
        for ax in (ax_cdf, ax_hist):
            ax.grid(True, alpha=0.3)
        if drawn:
            ax_cdf.legend(loc="lower right", fontsize=7)
        else:
            ax_cdf.text(0.5, 0.5, "no true positives to plot", ha="center", va="center", transform=ax_cdf.transAxes)
        if missing:
            fig.text(0.01, 0.01, "no true positives: " + ", ".join(missing), fontsize=7, ha="left", va="bottom")
        fig.tight_layout(rect=(0, 0.04 if missing else 0, 1, 1))
        png = _render(fig)
    notes = [f"No true-positive errors for: {', '.join(missing)}."] if missing else []
    return Plot("plots/error_distribution.png", "Error distribution",
                f"ECDF and histogram of the Euclidean error of true positives, 0 to the matching radius "
                f"({radius:g} px); dashed lines are oracle variants.", png, notes)


def accuracy_vs_throughput(results: Mapping[str, Any]) -> Plot:
    """rmse_axis_px against fps_single (log x), one labelled point per ok row."""
    rows = [r for r in result_rows(results) if is_ok(r)]
    multi = multi_dataset(rows)
    colours = _colours(len(rows))
    points, skipped = [], []
    for row, colour in zip(rows, colours):
        x, y = fmt.number(row.get("fps_single")), fmt.number(row.get("rmse_axis_px"))
        if x is None or x <= 0 or y is None or y <= 0:
            skipped.append(_label(row, multi))
        else:
            points.append((x, y, _label(row, multi), colour, bool(row.get("oracle"))))
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(8, 5.5))
        ax = fig.subplots()
        for x, y, label, colour, oracle in points:
            ax.scatter([x], [y], s=40, marker="s" if oracle else "o", facecolors="none" if oracle else [colour],
                       edgecolors=[colour], zorder=3)
            ax.annotate(label, (x, y), xytext=(5, 4), textcoords="offset points", fontsize=8)
        ax.set_xscale("log")
        ax.margins(x=0.2, y=0.12)
        ys = [p[1] for p in points]
        if ys and max(ys) / min(ys) > 20:
            ax.set_yscale("log")
        ax.set(xlabel="fps_single (images/s, log scale)", ylabel="rmse_axis_px (px, per axis)",
               title="Accuracy vs throughput (lower right is better)")
        ax.grid(True, which="both", alpha=0.3)
        if not points:
            ax.text(0.5, 0.5, "no FPS measured", ha="center", va="center", transform=ax.transAxes)
        if skipped:
            fig.text(0.01, 0.01, "not plotted (no fps_single or RMSE): " + ", ".join(skipped), fontsize=7,
                     ha="left", va="bottom")
        fig.tight_layout(rect=(0, 0.04 if skipped else 0, 1, 1))
        png = _render(fig)
    notes = [f"Not plotted (fps_single or rmse_axis_px missing): {', '.join(skipped)}."] if skipped else []
    return Plot("plots/accuracy_vs_throughput.png", "Accuracy vs throughput",
                "Per-axis RMSE (the paper's definition) against single-call throughput; hollow squares "
                "are oracle variants. FPS measured on this machine only.", png, notes)


def pr_curves(results: Mapping[str, Any]) -> Plot:
    """Precision against recall over all thresholds, one curve per frame-mode row."""
    rows = [r for r in result_rows(results) if is_ok(r) and r.get("pr_curve")]
    multi = multi_dataset(rows)
    colours = _colours(len(rows))
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(7, 5.5))
        ax = fig.subplots()
        for row, colour in zip(rows, colours):
            pr = row["pr_curve"]
            ap = fmt.number(row.get("ap"))
            ax.plot(pr["recall"], pr["precision"], color=colour, linewidth=1.4,
                    label=f"{_label(row, multi)} (AP {fmt.ratio(ap)})")
            p, rc = fmt.number(row.get("precision")), fmt.number(row.get("recall"))
            if p is not None and rc is not None:
                ax.scatter([rc], [p], color=[colour], s=25, zorder=3)  # the tuned operating point
        ax.set(xlim=(0.0, 1.01), ylim=(0.0, 1.01), xlabel="recall", ylabel="precision (envelope)",
               title="Precision-recall over all score thresholds")
        ax.grid(True, alpha=0.3)
        if rows:
            ax.legend(loc="lower left", fontsize=7)
        else:
            ax.text(0.5, 0.5, "no frame-mode rows", ha="center", va="center", transform=ax.transAxes)
        fig.tight_layout()
        png = _render(fig)
    return Plot("plots/pr_curves.png", "Precision-recall curves",
                "Precision envelope against recall on the test split, one curve per detector; dots mark the "
                "operating point at the threshold chosen on the tune split.", png)


def make_plots(results: Mapping[str, Any], errors: Mapping[str, Any] | None) -> Sequence[Plot]:
    errors = errors or {}
    plots = [error_distribution(results, errors), accuracy_vs_throughput(results)]
    if any(r.get("pr_curve") for r in result_rows(results)):
        plots.append(pr_curves(results))
    return plots
