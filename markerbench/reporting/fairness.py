"""Report pieces for fair comparisons: interval tables, default vs tuned, pairwise verdicts,
the differences from the paper's protocol, and the error-analysis figures.

Presentation only: the numbers come from results.json (``*_ci``, ``comparisons``,
``error_analysis``) and ``analysis.npz`` (written by :mod:`markerbench.analysis`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib.style
import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure

from markerbench.reporting import fmt
from markerbench.reporting.plots import Plot, _colours, _render
from markerbench.reporting.tables import Cell, Table, detector_label, is_ok, result_rows, row_classes

CI_NOTE = ("Brackets: 95 % bootstrap interval (test samples resampled, stratified by class; thresholds and options "
           "fixed). FPS: median over repeats (IQR).")
COMPARE_NOTE = ("Paired bootstrap on the same resampled samples: Δ = A − B; a difference whose 95 % interval "
                "contains 0 is inside the noise, not a win. Oracle rows are not compared; no correction for "
                "multiple comparisons.")


def _ci(value: Any, ci: Any, f=fmt.rmse) -> str:
    text = f(value)
    if text == fmt.DASH or not (isinstance(ci, (list, tuple)) and len(ci) == 2):
        return text
    lo, hi = fmt.number(ci[0]), fmt.number(ci[1])
    if lo is None or hi is None:
        return text
    return f"{text} [{f(lo)}, {f(hi)}]"


def has_intervals(results: Mapping[str, Any]) -> bool:
    return any(r.get("rmse_px_ci") is not None or r.get("f1_ci") is not None for r in result_rows(results))


def ci_table(results: Mapping[str, Any]) -> Table:
    """Every ok row's metrics with their 95 % intervals."""
    cols = ["Detector", "RMSE px (Euclid.)", "RMSE px (per-axis)", "Median px", "Precision", "Recall", "F1",
            "FPS single", "FPS batch"]
    t = Table(columns=cols, align=["l"] + ["r"] * (len(cols) - 1), col_classes=[""] * len(cols), notes=[CI_NOTE])
    for r in result_rows(results):
        if not is_ok(r):
            continue
        t.rows.append([Cell(detector_label(r)),
                       Cell(_ci(r.get("rmse_px"), r.get("rmse_px_ci"))),
                       Cell(_ci(r.get("rmse_axis_px"), r.get("rmse_axis_px_ci"))),
                       Cell(_ci(r.get("median_err_px"), r.get("median_err_px_ci"))),
                       Cell(_ci(r.get("precision"), r.get("precision_ci"), fmt.ratio)),
                       Cell(_ci(r.get("recall"), r.get("recall_ci"), fmt.ratio)),
                       Cell(_ci(r.get("f1"), r.get("f1_ci"), fmt.ratio)),
                       Cell(fmt.fps_iqr(r.get("fps_single"), r.get("fps_single_iqr"))),
                       Cell(fmt.fps_iqr(r.get("fps_batch"), r.get("fps_batch_iqr")))])
        t.row_classes.append(row_classes(r))
    return t


def _comparison(results: Mapping[str, Any], metric: str, a: str, b: str) -> Mapping[str, Any] | None:
    for c in results.get("comparisons") or []:
        if c.get("metric") == metric and {c.get("a_key"), c.get("b_key")} == {a, b}:
            return c
    return None


def _delta_text(c: Mapping[str, Any] | None, a_key: str, f) -> str:
    """Δ = (the row ``a_key``) − (the other), with interval and verdict."""
    if c is None:
        return fmt.DASH
    sign = 1.0 if c.get("a_key") == a_key else -1.0
    lo, hi = (sign * c["ci"][0], sign * c["ci"][1]) if sign > 0 else (sign * c["ci"][1], sign * c["ci"][0])
    verdict = c.get("verdict")
    if verdict != "inside the noise":
        mine = (verdict == "A better") == (sign > 0)
        verdict = "tuned better" if mine else "default better"
    return f"{sign * c['delta'] + 0.0:+.4f} [{lo + 0.0:+.4f}, {hi + 0.0:+.4f}] {verdict}"


def tuned_pairs(results: Mapping[str, Any]) -> list[tuple[Mapping[str, Any], Mapping[str, Any]]]:
    rows = [r for r in result_rows(results) if is_ok(r)]
    out = []
    for t in rows:
        if t.get("variant") != "tuned":
            continue
        for d in rows:
            if d.get("detector") == t.get("detector") and d.get("dataset") == t.get("dataset") \
                    and (d.get("variant") or "default") == "default":
                out.append((d, t))
                break
    return out


def tuned_table(results: Mapping[str, Any]) -> Table:
    """Default and tuned rows of each tuned detector, with the tuned − default difference."""
    cols = ["Detector", "RMSE default", "RMSE tuned", "Δ RMSE (tuned − default) [95 % CI]", "F1 default", "F1 tuned",
            "Δ F1 [95 % CI]", "Tuned options"]
    t = Table(columns=cols, align=["l", "r", "r", "l", "r", "r", "l", "l"], col_classes=[""] * 7 + ["code"],
              notes=["RMSE: Euclidean, px. Tuned options: the values that differ from the declared defaults, "
                     "searched on the tune split only (`markerbench tune`)."])
    for d, tr in tuned_pairs(results):
        tk = f"{tr['detector']}@tuned"
        dk = str(d["detector"])
        t.rows.append([Cell(str(tr["detector"])),
                       Cell(_ci(d.get("rmse_px"), d.get("rmse_px_ci"))),
                       Cell(_ci(tr.get("rmse_px"), tr.get("rmse_px_ci"))),
                       Cell(_delta_text(_comparison(results, "rmse_px", tk, dk), tk, fmt.rmse)),
                       Cell(_ci(d.get("f1"), d.get("f1_ci"), fmt.ratio)),
                       Cell(_ci(tr.get("f1"), tr.get("f1_ci"), fmt.ratio)),
                       Cell(_delta_text(_comparison(results, "f1", tk, dk), tk, fmt.ratio)),
                       Cell(fmt.compact_json(tr.get("tuned_options") or {}) if tr.get("tuned_options")
                            else "(defaults kept)")])
        t.row_classes.append([])
    return t


def comparisons_table(results: Mapping[str, Any]) -> Table:
    cols = ["Metric", "A", "B", "A value", "B value", "Δ = A − B", "95 % CI", "P(A better)", "Verdict"]
    t = Table(columns=cols, align=["l", "l", "l", "r", "r", "r", "r", "r", "l"], col_classes=[""] * len(cols),
              notes=[COMPARE_NOTE])
    for c in results.get("comparisons") or []:
        f = fmt.rmse if c.get("metric", "").startswith("rmse") else fmt.ratio
        verdict = {"A better": f"{c['a']} better", "B better": f"{c['b']} better"}.get(c.get("verdict"),
                                                                                        "inside the noise")
        t.rows.append([Cell(str(c.get("metric"))), Cell(str(c.get("a"))), Cell(str(c.get("b"))),
                       Cell(f(c.get("a_value"))), Cell(f(c.get("b_value"))), Cell(f"{c['delta'] + 0.0:+.4f}"),
                       Cell(f"[{c['ci'][0] + 0.0:+.4f}, {c['ci'][1] + 0.0:+.4f}]"),
                       Cell(fmt.ratio(c.get("p_a_better"))),
                       Cell(verdict, bold=c.get("verdict") != "inside the noise")])
        t.row_classes.append([])
    return t


def paper_differences(results: Mapping[str, Any]) -> list[str]:
    diffs = (results.get("protocol") or {}).get("paper_differences")
    return [str(d) for d in diffs] if isinstance(diffs, list) else []


# ----------------------------------------------------------------------------- error analysis figures


def analysis_plots(out_dir: str | Path, results: Mapping[str, Any]) -> list[Plot]:
    """error_vs_<variable>.png, bias_map_<detector>.png, failures_<detector>.png from analysis.npz."""
    from markerbench.scoring.analysis import load

    summary = results.get("error_analysis") or {}
    if not summary.get("rows"):
        return []
    arrays = load(out_dir)
    if not arrays:
        return []
    rows = summary["rows"]
    note = summary.get("note") or f"all {summary.get('n_analysed', 0):,} samples analysed"
    plots = []
    for name, var in (summary.get("variables") or {}).items():
        plots.append(_error_vs(name, var, rows, arrays, note))
    for r in rows:
        plots.append(_bias_map(r, arrays, summary.get("phase_bins", 8)))
    for r in rows:
        plots.append(_failures(r, arrays, results))
    return plots


def _safe(key: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in key.replace("@", "_"))


def _error_vs(name: str, var: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], arrays: Mapping[str, np.ndarray],
              note: str) -> Plot:
    edges = np.asarray(arrays[f"var_{name}_edges"])
    centres = 0.5 * (edges[:-1] + edges[1:])
    colours = _colours(len(rows))
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(12, 4.6))
        ax_err, ax_rec = fig.subplots(1, 2)
        ax_n = ax_rec.twinx()
        counts = None
        for r, colour in zip(rows, colours):
            p = r["prefix"]
            if f"{p}_bin_{name}_median" not in arrays:
                continue
            style = "--" if r.get("oracle") else "-"
            ax_err.plot(centres, arrays[f"{p}_bin_{name}_median"], style, color=colour, marker="o", ms=3,
                        label=f"{r['label']} median")
            ax_err.plot(centres, arrays[f"{p}_bin_{name}_rmse"], ":", color=colour, linewidth=1)
            cnt = arrays[f"{p}_bin_{name}_count"].astype(float)
            counts = cnt
            with np.errstate(invalid="ignore", divide="ignore"):
                ax_rec.plot(centres, arrays[f"{p}_bin_{name}_tp"] / np.maximum(cnt, 1), style, color=colour,
                            marker="o", ms=3, label=r["label"])
        if counts is not None:
            ax_n.bar(centres, counts, width=np.diff(edges) * 0.9, color="0.85", zorder=0)
            ax_n.set_ylabel("positives per bin (grey bars)")
            ax_rec.set_zorder(ax_n.get_zorder() + 1)
            ax_rec.patch.set_visible(False)
        ax_err.set(xlabel=f"{name}: {var.get('how')}", ylabel="error of true positives (px)",
                   title=f"Error vs {name} (solid/dashed: median, dotted: RMSE)")
        ax_err.set_yscale("log")
        ax_rec.set(xlabel=f"{name}", ylabel="recall (true positives / positives)", title=f"Recall vs {name}",
                   ylim=(0, 1.02))
        for ax in (ax_err, ax_rec):
            ax.grid(True, alpha=0.3)
        ax_err.legend(fontsize=7, loc="best")
        fig.tight_layout()
        png = _render(fig)
    return Plot(f"plots/error_vs_{name}.png", f"Error vs {name}",
                f"Binned by {var.get('how')} ({len(centres)} quantile bins over the positives); {note}.", png)


def _bias_map(r: Mapping[str, Any], arrays: Mapping[str, np.ndarray], bins: int) -> Plot:
    p = r["prefix"]
    count = arrays[f"{p}_bias_count"].astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mdx = arrays[f"{p}_bias_sdx"] / count
        mdy = arrays[f"{p}_bias_sdy"] / count
        cx, cy = count.sum(axis=0), count.sum(axis=1)
        dx_fx = arrays[f"{p}_bias_sdx"].sum(axis=0) / cx
        dy_fy = arrays[f"{p}_bias_sdy"].sum(axis=1) / cy
    mdx[count == 0] = np.nan
    mdy[count == 0] = np.nan
    lim = float(np.nanmax(np.abs(np.concatenate([mdx.ravel(), mdy.ravel(), [1e-3]]))))
    phase = (np.arange(bins) + 0.5) / bins
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(13, 4.0))
        a1, a2, a3 = fig.subplots(1, 3)
        for ax, m, what in ((a1, mdx, "mean dx (pred − true x)"), (a2, mdy, "mean dy (pred − true y)")):
            im = ax.imshow(m, origin="lower", extent=(0, 1, 0, 1), cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set(xlabel="sub-pixel phase of true x", ylabel="sub-pixel phase of true y", title=what)
            fig.colorbar(im, ax=ax, label="px")
        a3.plot(phase, dx_fx, "o-", label="mean dx vs phase of x")
        a3.plot(phase, dy_fy, "s-", label="mean dy vs phase of y")
        a3.plot([0, 0.5, 0.5, 1], [0, -0.5, 0.5, 0], ":", color="0.5", label="whole-pixel rounding")
        a3.axhline(0, color="k", linewidth=0.6)
        a3.set(xlabel="sub-pixel phase (0: pixel centre, 0.5: between)", ylabel="mean signed error (px)",
               title="Pixel locking", xlim=(0, 1))
        a3.grid(True, alpha=0.3)
        a3.legend(fontsize=7)
        fig.suptitle(f"{r['label']}: bias vs sub-pixel position ({int(count.sum()):,} true positives)", fontsize=10)
        fig.tight_layout()
        png = _render(fig)
    return Plot(f"plots/bias_map_{_safe(r['key'])}.png", f"Bias map: {r['label']}",
                "Mean signed error of the true positives against the fractional part of the true position "
                f"({bins}×{bins} bins). A detector locked to whole pixels follows the dotted sawtooth; an "
                "unbiased one stays at 0.", png)


def _failures(r: Mapping[str, Any], arrays: Mapping[str, np.ndarray], results: Mapping[str, Any]) -> Plot:
    p = r["prefix"]
    k = max(len(arrays[f"{p}_pos_index"]), len(arrays[f"{p}_neg_index"]), 1)
    with rc_context(), matplotlib.style.context("default"):
        fig = Figure(figsize=(1.6 * k, 3.8))
        axes = np.atleast_2d(fig.subplots(2, k, squeeze=False))
        for row_i, kind in enumerate(("pos", "neg")):
            imgs = arrays[f"{p}_{kind}_images"]
            for j in range(k):
                ax = axes[row_i, j]
                ax.set_xticks([])
                ax.set_yticks([])
                if j >= len(arrays[f"{p}_{kind}_index"]):
                    ax.axis("off")
                    continue
                img = imgs[j]
                ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
                gt, pred = arrays[f"{p}_{kind}_gt"][j], arrays[f"{p}_{kind}_pred"][j]
                if np.all(np.isfinite(gt)):
                    ax.plot(gt[0], gt[1], "+", color="lime", ms=10, mew=2)
                if np.all(np.isfinite(pred)):
                    ax.plot(pred[0], pred[1], "x", color="red", ms=8, mew=2)
                ax.set_xlim(-0.5, img.shape[1] - 0.5)
                ax.set_ylim(img.shape[0] - 0.5, -0.5)
                idx = int(arrays[f"{p}_{kind}_index"][j])
                if kind == "pos":
                    e = float(arrays[f"{p}_pos_err"][j])
                    called = bool(arrays[f"{p}_pos_called"][j])
                    what = "no cand." if not np.isfinite(e) else f"{e:.2f}px" + ("" if called else " rej.")
                else:
                    what = f"s={float(arrays[f'{p}_neg_score'][j]):.3g}"
                ax.set_title(f"#{idx} {what}", fontsize=7)
        axes[0, 0].set_ylabel("worst positives", fontsize=8)
        axes[1, 0].set_ylabel("false positives", fontsize=8)
        fig.suptitle(f"{r['label']}: worst failures (green + true, red × predicted)", fontsize=9)
        fig.tight_layout()
        png = _render(fig)
    return Plot(f"plots/failures_{_safe(r['key'])}.png", f"Worst failures: {r['label']}",
                "Top: the positives with the largest error (misses first: far-off, rejected by the threshold "
                "(rej.) or no candidate); bottom: the negatives called positive with the highest scores. "
                "#: sample index in the split; green +: true centre; red ×: top candidate.", png)
