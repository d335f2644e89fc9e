"""Report pieces for fair comparisons: interval tables, default vs tuned, pairwise verdicts,
the differences from the paper's protocol, and the error-analysis figures.

Presentation only: the numbers come from results.json (``*_ci``, ``comparisons``,
``error_analysis``) and ``analysis.npz`` (written by :mod:`markerbench.analysis`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from markerbench.reporting import fmt
from markerbench.reporting.plots import (Plot, all_figures, coincidence_note, coincident_lines, figure, legend_outside, line_kw,
                                         log_scale, note_below, render_png, run_styles, spread, styled)
from markerbench.reporting.style import CONTEXT, MARKERS, PALETTE, Group, Style
from markerbench.reporting.tables import (Cell, Table, detector_label, is_frame_run, is_ok, result_rows,
                                          row_classes)

CI_NOTE = ("Brackets: 95 % bootstrap interval (test samples resampled, each with a Poisson(1) weight; thresholds "
           "and options fixed). FPS: median over repeats (IQR).")
FRAME_CI_NOTE = ("Brackets: 95 % bootstrap interval (test frames resampled, each with all its true points and "
                 "detections; thresholds and options fixed). FPS: median over repeats (IQR).")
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
    frames = is_frame_run(results)  # frames, not true points, are the resampling unit there
    t = Table(columns=cols, align=["l"] + ["r"] * (len(cols) - 1), col_classes=[""] * len(cols),
              notes=[FRAME_CI_NOTE if frames else CI_NOTE])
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
    cols = ["Metric", "A", "B", "A value", "B value", "Δ = A − B", "95 % CI", "P(A better)", "Verdict",
            "Compared on"]
    t = Table(columns=cols, align=["l", "l", "l", "r", "r", "r", "r", "r", "l", "r"], col_classes=[""] * len(cols),
              notes=[COMPARE_NOTE])
    for c in results.get("comparisons") or []:
        f = fmt.rmse if c.get("metric", "").startswith("rmse") else fmt.ratio
        # Other verdicts ("not called: low recall") are shown as they are, never as noise.
        verdict = {"A better": f"{c['a']} better", "B better": f"{c['b']} better"}.get(
            c.get("verdict"), str(c.get("verdict") or "inside the noise"))
        # RMSE is paired over what both rows matched: say how many (samples, or true points in frame mode).
        on = f"{c['n_both']:,} {c.get('on') or 'both matched'}" if isinstance(c.get("n_both"), int) else fmt.DASH
        t.rows.append([Cell(str(c.get("metric"))), Cell(str(c.get("a"))), Cell(str(c.get("b"))),
                       Cell(f(c.get("a_value"))), Cell(f(c.get("b_value"))), Cell(f"{c['delta'] + 0.0:+.4f}"),
                       Cell(f"[{c['ci'][0] + 0.0:+.4f}, {c['ci'][1] + 0.0:+.4f}]"),
                       Cell(fmt.ratio(c.get("p_a_better"))),
                       Cell(verdict, bold=c.get("verdict") in ("A better", "B better")), Cell(on)])
        t.row_classes.append([])
    return t


COMPARED_METRICS = (("rmse_px", "RMSE px (Euclid.)", fmt.rmse), ("f1", "F1", fmt.ratio))
SUMMARY_NOTE = ("Each row against the best row of its dataset and against the baseline: Δ = this row − the "
                "other, with the paired-bootstrap 95 % interval; better / worse only where the interval "
                "excludes 0. The full matrix of every pair is below.")


def _verdict_for(c: Mapping[str, Any], key: str) -> str:
    """The verdict of comparison ``c`` from the side of the row ``key``."""
    v = c.get("verdict")
    if v == "A better":
        return "better" if c.get("a_key") == key else "worse"
    if v == "B better":
        return "better" if c.get("b_key") == key else "worse"
    return str(v or "inside the noise")


def _versus(results: Mapping[str, Any], metric: str, key: str, other: str | None, dataset: Any) -> Cell:
    if other is None:
        return Cell(fmt.DASH)
    if other == key:
        return Cell("(itself)")
    for c in results.get("comparisons") or []:
        # Comparisons written before they named their dataset match any.
        if c.get("metric") == metric and c.get("dataset") in (None, dataset) \
                and {c.get("a_key"), c.get("b_key")} == {key, other}:
            sign = 1.0 if c.get("a_key") == key else -1.0
            lo, hi = sorted((sign * c["ci"][0], sign * c["ci"][1]))
            verdict = _verdict_for(c, key)
            return Cell(f"{sign * c['delta'] + 0.0:+.4f} [{lo + 0.0:+.4f}, {hi + 0.0:+.4f}] {verdict}",
                        bold=verdict == "better")
    return Cell(fmt.DASH)


def _compared_rows(results: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    from markerbench.running.variants import row_key

    keys = {(c.get("dataset"), k) for c in results.get("comparisons") or [] for k in (c.get("a_key"), c.get("b_key"))}
    return [r for r in result_rows(results) if is_ok(r)
            and ((r.get("dataset"), row_key(r)) in keys or (None, row_key(r)) in keys)]


def best_keys(results: Mapping[str, Any], metric: str) -> dict[Any, str]:
    """dataset -> the key of the best compared row on ``metric`` (no oracles; no low-recall rows on errors)."""
    from markerbench.running.variants import row_key

    better = next((c.get("better") for c in results.get("comparisons") or [] if c.get("metric") == metric), None)
    out: dict[Any, tuple[float, str]] = {}
    for r in _compared_rows(results):
        x = fmt.number(r.get(metric))
        if x is None or r.get("oracle") or (metric.startswith("rmse") and r.get("low_recall")):
            continue
        score = x if better == "lower" else -x
        ds = r.get("dataset")
        if ds not in out or score < out[ds][0]:
            out[ds] = (score, row_key(r))
    return {ds: k for ds, (_, k) in out.items()}


def comparisons_summary(results: Mapping[str, Any]) -> Table:
    """Per row: each compared metric's value, Δ against the best row and against the baseline."""
    from markerbench.running.variants import row_key

    rows = _compared_rows(results)
    metrics = [m for m in COMPARED_METRICS if any(c.get("metric") == m[0] for c in results.get("comparisons") or [])]
    base = (results.get("config") or {}).get("baseline_detector")
    base = base if any(row_key(r) == base for r in rows) else None
    multi = len({r.get("dataset") for r in rows}) > 1
    cols = ["Detector"] + (["Dataset"] if multi else [])
    for _, header, _ in metrics:
        cols += [header, "Δ vs best [95 % CI]"] + ([f"Δ vs {base} [95 % CI]"] if base else [])
    t = Table(columns=cols, align=["l"] * (1 + multi) + ["r"] * (len(cols) - 1 - multi),
              col_classes=[""] * len(cols), notes=[SUMMARY_NOTE])
    best = {m: best_keys(results, m) for m, _, _ in metrics}
    for r in rows:
        key, ds = row_key(r), r.get("dataset")
        cells = [Cell(detector_label(r))] + ([Cell(str(ds))] if multi else [])
        for m, _, f in metrics:
            cells.append(Cell(f(r.get(m)), bold=best[m].get(ds) == key))
            cells.append(_versus(results, m, key, best[m].get(ds), ds))
            if base:
                cells.append(_versus(results, m, key, base, ds))
        t.rows.append(cells)
        t.row_classes.append(row_classes(r))
    by_key = {(r.get("dataset"), row_key(r)): detector_label(r) for r in rows}
    for m, header, _ in metrics:
        names = [f"{by_key.get((ds, k), k)}" + (f" ({ds})" if multi else "") for ds, k in best[m].items()]
        if names:
            t.notes.append(f"Best {header} (bold): {', '.join(names)}.")
    return t


def paper_differences(results: Mapping[str, Any]) -> list[str]:
    diffs = (results.get("protocol") or {}).get("paper_differences")
    return [str(d) for d in diffs] if isinstance(diffs, list) else []


# ----------------------------------------------------------------------------- error analysis figures


def analysis_plots(out_dir: str | Path, results: Mapping[str, Any]) -> list[Plot]:
    """error_vs_<variable>.png, bias_map_<detector>.png, failures_<detector>.png from analysis.npz."""
    from markerbench.scoring.analysis import load

    summary = results.get("error_analysis") or {}
    if not summary.get("rows") or not all_figures(results):  # a summary's run draws none of these
        return []
    arrays = load(out_dir)
    if not arrays:
        return []
    rows = summary["rows"]
    note = summary.get("note") or f"all {summary.get('n_analysed', 0):,} samples analysed"
    plots = []
    for name, var in (summary.get("variables") or {}).items():
        plots.append(_error_vs(name, var, rows, arrays, note, results))
    for r in rows:
        plots.append(_bias_map(r, arrays, summary.get("phase_bins", 8)))
    for r in rows:
        plots.append(_failures(r, arrays, results))
    return plots


def _safe(key: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in key.replace("@", "_"))


#: Axis label of each analysed variable, with its unit (the analysis names how each is computed).
VARIABLE_AXES = {
    "scale": "marker scale: geometric-mean semi-axis (px)",
    "rotation": "rotation of the quadrant lines (deg)",
    "contrast": "contrast: bright minus dark (grey levels)",
    "blur": "blur radius (px)",
    "noise": "noise amplitude (grey levels)",
}


def variable_axis(name: str, var: Mapping[str, Any]) -> str:
    """The x-axis label of an analysed variable, with its unit."""
    return VARIABLE_AXES.get(name) or f"{name} ({var.get('how') or 'as recorded'})"


def _error_vs_figure(name: str, var: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                     arrays: Mapping[str, np.ndarray], results: Mapping[str, Any]) -> Figure:
    """Median (and RMSE) of the true-positive error and recall per bin of ``name``: one row of panels per group."""
    from matplotlib.lines import Line2D

    edges = np.asarray(arrays[f"var_{name}_edges"])
    centres = 0.5 * (edges[:-1] + edges[1:])
    styles, groups = run_styles(results)
    drawn = {r["key"]: r for r in rows if f"{r['prefix']}_bin_{name}_median" in arrays}
    groups = [g for g in (Group(g.title, tuple(n for n in g.names if n in drawn)) for g in groups) if g.names]
    fallback = {k: _fallback_style(i) for i, k in enumerate(sorted(drawn))}  # rows the results do not list
    series = {}
    for key, r in drawn.items():
        p = r["prefix"]
        cnt = arrays[f"{p}_bin_{name}_count"].astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            recall = arrays[f"{p}_bin_{name}_tp"] / np.maximum(cnt, 1)
        series[key] = (arrays[f"{p}_bin_{name}_median"], arrays[f"{p}_bin_{name}_rmse"], recall, cnt)
    axis = variable_axis(name, var)
    # Recall from 0 would flatten every curve against the top when all are near 1.
    lows = [float(np.nanmin(v[2])) for v in series.values() if np.isfinite(v[2]).any()]
    recall_floor = max(0.0, math.floor((min(lows, default=0.0) - 0.02) * 10) / 10)
    n_rows = max(len(groups), 1)
    every: list[list[str]] = []
    with styled():
        fig = figure(12.0, 1.0 + 1.8 * n_rows)
        grid = fig.subplots(n_rows + 1, 2, squeeze=False, sharex=True, height_ratios=[0.45] + [1.0] * n_rows)
        top_n, top_key = grid[0]
        counts = next(iter(series.values()))[3] if series else np.zeros(centres.size)
        top_n.bar(centres, counts, width=np.diff(edges) * 0.9, color="0.75")
        top_n.set_ylabel("positives\nper bin", fontsize=8)
        top_n.set_title(f"{name}: {len(centres)} quantile bins", fontsize=9)
        top_key.set_axis_off()
        kinds = [Line2D([], [], color="0.3", marker="o", ms=3, label="median error (markers)"),
                 Line2D([], [], color="0.3", linestyle=":", label="RMSE of the errors (dotted)")]
        if any(r.get("oracle") for r in drawn.values()):
            kinds.append(Line2D([], [], color="0.3", linestyle="--", label="oracle rows: dashed"))
        kinds.append(Line2D([], [], color=CONTEXT, linewidth=2, label="grey: the other detectors"))
        top_key.legend(handles=kinds, loc="center left", fontsize=7, frameon=False, ncols=2)
        for (ax_err, ax_rec), g in zip(grid[1:], groups):
            for key, (med, _, rec, _) in series.items():
                if key not in g.names:
                    ax_err.plot(centres, med, color=CONTEXT, linewidth=0.7, zorder=1)
                    ax_rec.plot(centres, rec, color=CONTEXT, linewidth=0.7, zorder=1)
            # Recall is often 1 in every bin for several detectors: draw such lines apart.
            clusters = coincident_lines({k: (centres, series[k][2]) for k in g.names})
            every += clusters
            shift = spread(clusters)
            for key in g.names:
                r = drawn[key]
                med, rmse, rec, _ = series[key]
                st = styles.get(key) or fallback[key]
                dash = "--" if r.get("oracle") else "-"
                ax_err.plot(centres, med, dash, color=st.colour, marker=st.marker, ms=4, zorder=3)
                ax_err.plot(centres, rmse, ":", color=st.colour, linewidth=1, zorder=2)
                ax_rec.plot(centres, rec, color=st.colour, marker=st.marker, ms=4, zorder=3, label=r["label"],
                            **line_kw(shift.get(key, (0, 1)), dash))
            log_scale(ax_err, "y")
            ax_err.set_ylabel("error of true\npositives (px)", fontsize=8)
            ax_rec.set_ylabel("recall (share of\npositives matched)", fontsize=8)
            ax_rec.set_ylim(recall_floor, 1.02)
            if g.title:
                ax_err.set_title(g.title, fontsize=8, loc="left")
            for ax in (ax_err, ax_rec):
                ax.grid(True, alpha=0.25)
            legend_outside(ax_rec)
        for ax in grid[-1]:
            ax.set_xlabel(axis, fontsize=8)  # the x axis is shared: labelled once, under the last row
        if not groups:
            grid[1][0].text(0.5, 0.5, "no binned errors", ha="center", va="center", transform=grid[1][0].transAxes)
        fig.suptitle(f"Error and recall vs {axis}", fontsize=10)
        note = coincidence_note(every, {k: r["label"] for k, r in drawn.items()})
        if note:
            note_below(fig, "Recall: " + note[0].lower() + note[1:])
    return fig


def _fallback_style(i: int) -> Style:
    return Style(PALETTE[i % len(PALETTE)], MARKERS[i // len(PALETTE) % len(MARKERS)])


def _error_vs(name: str, var: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], arrays: Mapping[str, np.ndarray],
              note: str, results: Mapping[str, Any]) -> Plot:
    fig = _error_vs_figure(name, var, rows, arrays, results)
    n_bins = len(arrays[f"var_{name}_edges"]) - 1
    return Plot(f"plots/error_vs_{name}.png", f"Error vs {name}",
                f"Binned by {var.get('how')} ({n_bins} quantile bins over the positives); left: median "
                "(markers) and RMSE (dotted) of the true-positive errors, right: recall, one row of panels per "
                f"detector group; {note}.", render_png(fig))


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
    with styled():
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
        fig.subplots_adjust(left=0.05, right=0.98, bottom=0.13, top=0.86, wspace=0.35)
        png = render_png(fig)
    return Plot(f"plots/bias_map_{_safe(r['key'])}.png", f"Bias map: {r['label']}",
                "Mean signed error of the true positives against the fractional part of the true position "
                f"({bins}×{bins} bins). A detector locked to whole pixels follows the dotted sawtooth; an "
                "unbiased one stays at 0.", png, group="Bias maps")


def _failures(r: Mapping[str, Any], arrays: Mapping[str, np.ndarray], results: Mapping[str, Any]) -> Plot:
    p = r["prefix"]
    k = max(len(arrays[f"{p}_pos_index"]), len(arrays[f"{p}_neg_index"]), 1)
    kinds = ("pos", "neg")
    shapes = [arrays[f"{p}_{kind}_images"].shape[1:3] for kind in kinds if len(arrays[f"{p}_{kind}_index"])]
    h, w = shapes[0] if shapes else (24, 24)
    gap = max(2, w // 6)
    # One axes showing a tiled mosaic: a grid of 2k small axes cost most of a report's drawing time.
    mosaic = np.full((2 * h + gap, k * (w + gap) - gap), np.nan)
    marks: list[tuple[float, float, str]] = []
    labels: list[tuple[float, float, str]] = []
    for row_i, kind in enumerate(kinds):
        imgs = arrays[f"{p}_{kind}_images"]
        y0 = row_i * (h + gap)
        if not len(arrays[f"{p}_{kind}_index"]):
            labels.append((0.0, y0 + (h - 1) / 2, "none" if kind == "neg" else "no positive missed or off"))
        for j in range(len(arrays[f"{p}_{kind}_index"])):
            x0 = j * (w + gap)
            mosaic[y0 : y0 + h, x0 : x0 + w] = imgs[j][:h, :w]
            gt, pred = arrays[f"{p}_{kind}_gt"][j], arrays[f"{p}_{kind}_pred"][j]
            if np.all(np.isfinite(gt)):
                marks.append((x0 + gt[0], y0 + gt[1], "gt"))
            if np.all(np.isfinite(pred)):
                marks.append((x0 + pred[0], y0 + pred[1], "pred"))
            idx = int(arrays[f"{p}_{kind}_index"][j])
            if kind == "pos":
                e = float(arrays[f"{p}_pos_err"][j])
                called = bool(arrays[f"{p}_pos_called"][j])
                what = "no cand." if not np.isfinite(e) else f"{e:.2f}px" + ("" if called else " rej.")
            else:
                what = f"s={float(arrays[f'{p}_neg_score'][j]):.3g}"
            labels.append((x0 + (w - 1) / 2, y0 - 0.8, f"#{idx} {what}"))
    with styled():
        fig = Figure(figsize=(1.6 * k, 3.8))
        ax = fig.add_axes((0.06, 0.04, 0.93, 0.82))
        ax.imshow(np.ma.masked_invalid(mosaic), cmap="gray", vmin=0, vmax=255, interpolation="nearest")
        ax.set_facecolor("white")
        for kind, style in (("gt", dict(marker="+", color="lime", ms=10, mew=2)),
                            ("pred", dict(marker="x", color="red", ms=8, mew=2))):
            pts = np.array([(x, y) for x, y, what in marks if what == kind]).reshape(-1, 2)
            ax.plot(pts[:, 0], pts[:, 1], linestyle="none", **style)
        for x, y, text in labels:
            left = x == 0.0  # an empty row's note starts at the left edge
            ax.text(x, y, text, fontsize=7, ha="left" if left else "center", va="center" if left else "bottom")
        ax.set_xlim(-0.5, mosaic.shape[1] - 0.5)
        ax.set_ylim(mosaic.shape[0] - 0.5, -0.5)
        ax.set_xticks([])
        ax.set_yticks([(h - 1) / 2, h + gap + (h - 1) / 2], ["worst\npositives", "false\npositives"], fontsize=8)
        for side in ax.spines.values():
            side.set_visible(False)
        fig.suptitle(f"{r['label']}: worst failures (green + true, red × predicted)", fontsize=9)
        png = render_png(fig)
    return Plot(f"plots/failures_{_safe(r['key'])}.png", f"Worst failures: {r['label']}",
                "Top: the positives with the largest error (misses first: far-off, rejected by the threshold "
                "(rej.) or no candidate); bottom: the negatives called positive with the highest scores. "
                "#: sample index in the split; green +: true centre; red ×: top candidate.", png,
                group="Worst failures")
