"""Robustness sweeps: metric-vs-nuisance curves per detector on ``synthetic-controlled``.

``run_sweep(vary=[("blur", [0, 0.5, ...]), ("noise", [...])])`` evaluates every detector at
every point. Without ``grid`` each variable is moved alone, the others at their nominal
values (one curve per variable); with ``grid`` the full product is run. Each point is a
standard evaluation (``runner.evaluate``): the decision threshold is chosen on *that
point's* tune split and applied to that point's test split (see ``THRESHOLD_RULE``), the
metrics are the DESIGN ones. Every point uses the same seed, so the samples differ only
by the nuisance moved (the dataset draws everything independently of its options).

Outputs (``write_sweep``): sweep.json (rows: every DESIGN column, plus ``variable``,
``value`` and the value of every nuisance at that point), sweep.csv, report.md and
plots/sweep_<metric>_vs_<variable>.png for rmse_axis_px, f1 and accuracy.
"""

from __future__ import annotations

import datetime as _dt
import itertools
import math
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from markerbench import __version__, environment
from markerbench.errors import UsageError
from markerbench.io import RunFolder, aborts_unfinished_folders
from markerbench.results import DESIGN_COLUMNS, Results
from markerbench.scoring import coverage

DATASET = "synthetic-controlled"
PLOT_METRICS = ("rmse_axis_px", "f1", "accuracy")
F1_LEVEL = 0.9
F1_DROP = 0.05  # "degrades fastest": first to lose this much of its own nominal F1
DEFAULT_N, DEFAULT_TUNE_N, DEFAULT_CHUNK = 1000, 500, 250
THRESHOLD_RULE = (
    "per point: the F1-maximising threshold on that point's tune split, applied to that point's test split. "
    "Chosen over one threshold fixed at the nominal point because score scales move with the nuisance (noise "
    "inflates corner responses on negatives, blur and low contrast shrink them), so a fixed threshold would mostly "
    "measure its own miscalibration; per-point tuning measures what each detector can still do at that level, as "
    "the standard protocol does on any dataset.")


def parse_vary(text: str, options: Mapping[str, Any]) -> tuple[str, list[float]]:
    """``blur=0:3:7`` -> ("blur", [0, 0.5, ..., 3]) (STEPS evenly spaced values, ends included)."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    parts = spec.split(":")
    if not sep or len(parts) != 3:
        raise UsageError(f"bad --vary {text!r}: expected NAME=LO:HI:STEPS, e.g. blur=0:3:7")
    if name not in options:
        raise UsageError(f"--vary {text!r}: unknown nuisance {name!r}; nuisances: {', '.join(options)}")
    try:
        lo, hi, steps = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise UsageError(f"bad --vary {text!r}: LO and HI must be numbers and STEPS an integer") from None
    if steps < 1:
        raise UsageError(f"bad --vary {text!r}: STEPS must be >= 1")
    values = [float(v) for v in (np.linspace(lo, hi, steps) if steps > 1 else [lo])]
    for v in (lo, hi):
        options[name].coerce(DATASET, name, v)  # range check, naming the option
    return name, values


def points(vary: Sequence[tuple[str, Sequence[float]]], grid: bool = False) -> list[tuple[str, dict[str, float]]]:
    """(variable label, {nuisance: value}) per point: one 1-D curve per variable, or the full grid."""
    if not vary:
        raise UsageError("a sweep needs at least one --vary NAME=LO:HI:STEPS")
    names = [n for n, _ in vary]
    if len(set(names)) != len(names):
        raise UsageError(f"--vary names a nuisance twice: {', '.join(names)}")
    if grid:
        return [("grid", dict(zip(names, combo))) for combo in itertools.product(*(v for _, v in vary))]
    return [(name, {name: v}) for name, values in vary for v in values]


class _Cached:
    """A dataset whose chunks are generated once and reused by every detector at a point."""

    def __init__(self, ds: Any) -> None:
        self._ds = ds
        self.name = ds.name
        self._memo: dict[tuple, list] = {}

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None) -> Iterator[Any]:
        key = (split, n, chunk_size)
        if key not in self._memo:
            self._memo[key] = list(self._ds.iter_chunks(split, n, chunk_size))
        return iter(self._memo[key])


@aborts_unfinished_folders
def run_sweep(detectors: Any = None, vary: Sequence[tuple[str, Sequence[float]]] = (), grid: bool = False,
              fixed: Mapping[str, Any] | None = None, n: int = DEFAULT_N, tune_n: int = DEFAULT_TUNE_N,
              seed: int | None = None, out: str | Path | None = None, fps: bool = False, timing_n: int = 512,
              repeats: int = 5, threads: int | None = None, chunk_size: int = DEFAULT_CHUNK, executor: Any = None,
              address: str | None = None, progress: bool | None = None, registry: Any = None,
              command: str | None = None, baseline: str | None = None, isolation: Any = None) -> Results:
    """Run a sweep and return its document as a Results (``.doc``); written to ``out`` if given.

    ``baseline``: the detector throughput ratios are taken against (None: corner-subpix
    when it runs, else the first detector). ``isolation``: a
    ``markerbench.running.isolation.Isolation`` (None: the default, each detector in its own
    worker process, kept from point to point; a failure at one point fails only that row)."""
    from markerbench.api import _plugin_list, _plugin_of, _progress_factory, resolve_detectors
    from markerbench.running.executors import ShardSource, make_executor, splits_needed
    from markerbench.plugins import get_registry
    from markerbench.running.isolation import WorkerPool
    from markerbench.running.runner import RunSettings, evaluate, TIMING_WHERE
    from markerbench.running.throughput import choose_baseline, time_rows

    registry = registry or get_registry()
    entry = registry.dataset_entry(DATASET)
    fixed = dict(fixed or {})
    pts = points(vary, grid)
    for name in fixed:
        if any(name in p for _, p in pts):
            raise UsageError(f"--set {name} conflicts with --vary {name}")
    datasets = [registry.build_dataset(DATASET, seed=seed, **{**fixed, **p}) for _, p in pts]
    dets = resolve_detectors(detectors, registry, "patch")
    # Written into a staging folder swapped in when complete (as a run is): never half a sweep.
    folder = RunFolder(out) if out is not None else None
    out_path = folder.path if folder is not None else None
    if threads is not None:
        import cv2

        cv2.setNumThreads(int(threads))
    settings = RunSettings(split="test", n=int(n), tune_n=int(tune_n), fps=False, timing_n=int(timing_n),
                           repeats=int(repeats), chunk_size=int(chunk_size), threads=threads)
    make_bar = _progress_factory(progress)
    ex = make_executor(executor, address)
    pool = WorkerPool(isolation)
    rows: list[dict[str, Any]] = []
    try:
        where = ex.describe()
        sources: dict[tuple[int, int], Any] = {}
        if ex.name != "local":  # every shard of every point submitted up front
            for i, ds in enumerate(datasets):
                for j, det in enumerate(dets):
                    sources[i, j] = ShardSource(ex, det, ds, splits_needed(det, "test", settings.n, settings.tune_n),
                                                settings.chunk_size, threads)
        # Timing per point, after that point's accuracy passes: every detector once per round,
        # back to back, ratios to the baseline within each round (throughput.py).
        timing = RunSettings(**{**settings.__dict__, "fps": True, "baseline": choose_baseline(dets, baseline)})
        for i, ((label, p), ds) in enumerate(zip(pts, datasets)):
            cached = _Cached(ds)
            point_rows = []
            # Each point keeps its predictions (as a run does), so coverage is computed per point.
            point_dir = out_path / "predictions" / f"point-{i:03d}" if out_path is not None else None
            for j, det in enumerate(dets):
                row, _ = evaluate(det, _plugin_of(registry, det), cached if not sources else ds, settings, point_dir,
                                  make_bar, source=sources.get((i, j)), workers=pool)
                row.update({"point": i, "variable": label, "value": p.get(label) if label != "grid" else None,
                            **{k: ds.config[k] for k in entry.cls.options}})
                point_rows.append(row)
            coverage.add_coverage({"results": point_rows, "config": {"radius_px": settings.radius}}, point_dir, ds)
            if fps:
                time_rows(dets, point_rows, ds, timing, workers=pool)
            rows.extend(point_rows)
    finally:
        pool.close()
        if ex is not executor:
            ex.close()
    doc = {
        "markerbench_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "kind": "sweep",
        "environment": environment.collect(threads, _plugin_list(registry), registry.pm),
        "config": {"command": command, "detectors": [d.name for d in dets], "dataset": DATASET, "split": "test",
                   "n": int(n), "tune_n": int(tune_n), "seed": datasets[0].seed, "threads": threads, "fps": fps,
                   "grid": grid, "vary": {k: list(v) for k, v in vary}, "fixed": fixed,
                   "timing": "interleaved" if fps else None, "repeats": repeats if fps else None,
                   "baseline_detector": timing.baseline if fps else None,
                   "chunk_size": chunk_size, "executor": ex.name, "address": address},
        "datasets": [{**datasets[0].describe(), "options": {k: o.default for k, o in entry.cls.options.items()},
                      "note": "options at the nominal point; each row records its own"}],
        "nominal": {k: o.default for k, o in entry.cls.options.items()} | fixed,
        "protocol": {"threshold_rule": THRESHOLD_RULE,
                     "where_measured": f"accuracy: {where}; timing: {TIMING_WHERE}" if fps else f"accuracy: {where}",
                     "matching_radius_px": settings.radius},
        "results": rows,
    }
    doc["headline"] = headline(doc)
    results = Results(doc)
    if folder is not None:
        write_sweep(folder.path, results.doc)
        folder.commit()
    return results


def curves(doc: Mapping[str, Any], variable: str, metric: str) -> dict[str, tuple[list[float], list[float | None]]]:
    """detector -> (x values, metric values) along ``variable`` (a 1-D curve or, in a grid, the
    slice with every other variable at its value closest to nominal)."""
    rows = [r for r in doc["results"]]
    grid = bool(doc["config"].get("grid"))
    if grid:
        nominal = doc.get("nominal", {})
        others = [k for k in doc["config"]["vary"] if k != variable]
        keep = {}
        for k in others:
            vals = doc["config"]["vary"][k]
            keep[k] = min(vals, key=lambda v: abs(v - float(nominal.get(k, vals[0]))))
        rows = [r for r in rows if all(r.get(k) == v for k, v in keep.items())]
    else:
        rows = [r for r in rows if r.get("variable") == variable]
    out: dict[str, tuple[list[float], list[float | None]]] = {}
    for r in rows:
        xs, ys = out.setdefault(r["detector"], ([], []))
        xs.append(float(r[variable]))
        ys.append(r.get(metric) if r.get("status") == "ok" else None)
    return out


def crossing(xs: Sequence[float], ys: Sequence[float | None], level: float = F1_LEVEL) -> float | None:
    """The first x at which y falls below ``level`` (linear interpolation); None if it never does.

    Finer than the grid supports on a coarse sweep: the headline reports :func:`bracket` instead."""
    prev = None
    for x, y in zip(xs, ys):
        if y is None:
            continue
        if y < level:
            if prev is None:
                return x
            (x0, y0) = prev
            return x0 + (y0 - level) / (y0 - y) * (x - x0) if y0 != y else x
        prev = (x, y)
    return None


def bracket(xs: Sequence[float], ys: Sequence[float | None], level: float = F1_LEVEL
            ) -> tuple[float | None, float] | None:
    """Where y first falls below ``level``, as the grid brackets it: (the last x still at or above
    ``level``, the first x below it); (None, x) if the first measured point is already below;
    None if it never falls below. No interpolation: the grid says no more than that."""
    prev = None
    for x, y in zip(xs, ys):
        if y is None:
            continue
        if y < level:
            return (prev, float(x))
        prev = float(x)
    return None


def _between(var: str, b: tuple[float | None, float] | None) -> str:
    lo, hi = b if b is not None else (None, math.nan)
    return f"at {var} = {hi:g} already" if lo is None else f"between {var} {lo:g} and {hi:g}"


def headline(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per variable: per detector F1 and RMSE at both ends and the grid interval where F1 first drops below 0.9."""
    oracle = {r["detector"] for r in doc["results"] if r.get("oracle")}
    below, drop_key = f"f1_below_{F1_LEVEL}_between", f"f1_drop_{F1_DROP}_between"
    out = []
    for var in doc["config"]["vary"]:
        f1 = curves(doc, var, "f1")
        rmse = curves(doc, var, "rmse_axis_px")
        per = []
        for det, (xs, ys) in f1.items():
            rx, ry = rmse.get(det, ([], []))
            first = ys[0] if ys else None
            per.append({"detector": det, "oracle": det in oracle, "f1_first": first,
                        "f1_last": ys[-1] if ys else None, below: bracket(xs, ys),
                        drop_key: bracket(xs, ys, first - F1_DROP) if first is not None else None,
                        "rmse_axis_first": ry[0] if ry else None, "rmse_axis_last": ry[-1] if ry else None})
        fair = [p for p in per if not p["oracle"] and p["f1_first"] is not None]
        text = ""
        if fair:
            def key(p: dict[str, Any]) -> tuple[float, float]:
                # Fastest to degrade: the first grid point at which it has lost F1_DROP of its own
                # starting F1; between two that lose it at the same point, the larger total drop.
                b = p[drop_key]
                drop = (p["f1_first"] or 0) - (p["f1_last"] if p["f1_last"] is not None else 0)
                return (b[1] if b is not None else math.inf, -drop)

            worst, best = min(fair, key=key), max(fair, key=key)
            xs = doc["config"]["vary"][var]

            def where(p: dict[str, Any]) -> str:
                c, d = p[below], p[drop_key]
                a = f"F1 < {F1_LEVEL} {_between(var, c)}" if c is not None else \
                    f"F1 ≥ {F1_LEVEL} up to {var} = {xs[-1]:g}"
                b = f"loses {F1_DROP} of F1 {_between(var, d)}" if d is not None else f"never loses {F1_DROP} of F1"
                return f"{b}; {a}"
            top = max(fair, key=lambda p: p["f1_last"] if p["f1_last"] is not None else -1.0)
            text = (f"{var} {xs[0]:g}→{xs[-1]:g}: {worst['detector']} degrades fastest ({where(worst)}; F1 "
                    f"{_g(worst['f1_first'])}→{_g(worst['f1_last'])}), {best['detector']} slowest ({where(best)}; "
                    f"F1 {_g(best['f1_first'])}→{_g(best['f1_last'])}); highest F1 at {var} = {xs[-1]:g}: "
                    f"{top['detector']} ({_g(top['f1_last'])}).")
        out.append({"variable": var, "detectors": per, "text": text})
    return out


def _g(v: Any) -> str:
    return "–" if v is None else f"{v:.3f}"


def _span(b: Sequence[float | None] | None) -> str:
    """A headline bracket for the table: "0–1.5", "≤ 0" (below from the first point) or "never"."""
    if b is None:
        return "never"
    lo, hi = b
    return f"≤ {hi:g}" if lo is None else f"{lo:g}–{hi:g}"


# --- output ------------------------------------------------------------------------------


def sweep_columns(doc: Mapping[str, Any]) -> list[str]:
    nuisances = list(doc.get("nominal", {}))
    first = ["point", "variable", "value", *nuisances, *DESIGN_COLUMNS]
    rest = sorted({k for r in doc["results"] for k in r} - set(first) - {"traceback", "options"})
    return first + rest


def write_sweep(out: Path, doc: Mapping[str, Any]) -> list[Path]:
    """sweep.json, sweep.csv, plots/sweep_<metric>_vs_<var>.png and report.md into ``out``."""
    import pandas as pd

    from markerbench.io import atomic_write_bytes, atomic_write_json, atomic_write_text

    out = Path(out)
    written = [atomic_write_json(out / "sweep.json", doc)]
    df = pd.DataFrame(doc["results"])
    cols = [c for c in sweep_columns(doc) if c in df.columns]
    written.append(atomic_write_text(out / "sweep.csv", df[cols].to_csv(index=False)))
    plots = []
    for var in doc["config"]["vary"]:
        for metric in PLOT_METRICS:
            name = f"plots/sweep_{metric}_vs_{var}.png"
            written.append(atomic_write_bytes(out / name, plot_curve(doc, var, metric)))
            plots.append((var, metric, name))
    written.append(atomic_write_text(out / "report.md", render_markdown(doc, plots)))
    return written


#: y-axis label of each plotted metric, with its unit.
METRIC_AXES = {"rmse_axis_px": "RMSE per axis (px)", "f1": "F1 (0–1)",
               "accuracy": "accuracy (share of samples decided right)"}


def sweep_figure(doc: Mapping[str, Any], variable: str, metric: str) -> Any:
    """``metric`` against ``variable``, one panel per detector group (others grey behind); a Figure.

    Detectors without a value of ``metric`` at any point (position-only detectors have no
    F1) are named under the figure; curves that coincide take turns along their common path
    (interleaved dashes) and are named there too.
    """
    from markerbench.reporting.plots import (coincidence_note, coincident_lines, legend_outside, line_kw, log_scale,
                                             note_below, panels, run_styles, spread, styled)
    from markerbench.reporting.style import CONTEXT, REFERENCE, Group

    data = curves(doc, variable, metric)
    oracle = {r["detector"] for r in doc["results"] if r.get("oracle")}
    styles, groups = run_styles(doc)
    arrays = {det: (xs, np.array([np.nan if v is None else v for v in ys], dtype=float))
              for det, (xs, ys) in data.items()}
    empty = sorted(det for det, (_, y) in arrays.items() if not np.isfinite(y).any())
    # Sweep rows are keyed by detector (a sweep runs no tuned variants), as the style map is.
    groups = [g for g in (Group(g.title, tuple(n for n in g.names if n in arrays and n not in empty))
                          for g in groups) if g.names]
    log = metric == "rmse_axis_px"
    ys = [v for _, y in arrays.values() for v in y if np.isfinite(v) and v > 0]
    log = log and bool(ys) and max(ys) / max(min(ys), 1e-9) > 20
    nominal = doc.get("nominal", {})
    unit = NUISANCE_UNITS.get(variable)
    notes, every = [], []
    with styled():
        fig, axes = panels(groups or [Group("", ())], panel_w=3.8, panel_h=2.8)
        for ax, g in zip(axes, groups):
            for det, (xs, y) in arrays.items():
                if det not in g.names:
                    ax.plot(xs, y, color=CONTEXT, linewidth=0.8, zorder=1)
            clusters = coincident_lines({d: arrays[d] for d in g.names}, tol=0.002, log=log)
            every += clusters
            shift = spread(clusters)
            for det in g.names:
                xs, y = arrays[det]
                st = styles[det]
                ax.plot(xs, y, marker=st.marker, markersize=4.5, color=st.colour, zorder=3,
                        label=det + (" (oracle)" if det in oracle else ""),
                        **line_kw(shift.get(det, (0, 1)), "--" if det in oracle else "-"))
        for ax in axes:
            if metric == "f1":
                ax.axhline(F1_LEVEL, color=REFERENCE, linestyle=":", linewidth=1, label=f"F1 = {F1_LEVEL}")
            if log:
                log_scale(ax, "y")
            ax.set_xlabel(f"{variable} ({unit})" if unit else variable, fontsize=8)
            ax.set_ylabel(METRIC_AXES.get(metric, metric), fontsize=8)
            ax.grid(True, which="both", alpha=0.25)
            legend_outside(ax)
        if not groups:
            axes[0].text(0.5, 0.5, f"no {metric} values", ha="center", va="center", transform=axes[0].transAxes)
        others = ", ".join(f"{k}={v:g}" for k, v in nominal.items() if k != variable)
        fig.suptitle(f"{metric} vs {variable} on {DATASET}" + (f" (others nominal: {others})" if others else ""),
                     fontsize=10)
        notes = [n for n in (coincidence_note(every), f"No {metric} at any point: {', '.join(empty)}." if empty
                             else "") if n]
        if notes:
            note_below(fig, " ".join(notes))
    return fig


def plot_curve(doc: Mapping[str, Any], variable: str, metric: str) -> bytes:
    """PNG bytes of :func:`sweep_figure`."""
    from markerbench.reporting.plots import render_png

    return render_png(sweep_figure(doc, variable, metric))


NUISANCE_UNITS = {"blur": "Gaussian sigma, px", "noise": "Gaussian sigma, grey levels",
                  "scale": "factor on the marker radius", "angle": "degrees from the pixel axes",
                  "contrast": "factor on the marker's grey-level contrast", "perspective": "tilt, degrees"}


def render_markdown(doc: Mapping[str, Any], plots: Sequence[tuple[str, str, str]]) -> str:
    cfg = doc["config"]
    lines = [f"# markerbench sweep — {DATASET}", ""]
    if cfg.get("command"):
        lines += [f"- **Command**: `{cfg['command']}`"]
    lines += [f"- **Created**: {doc['created']}", f"- **Detectors**: {', '.join(cfg['detectors'])}",
              f"- **Samples per point**: {cfg['n']} test + {cfg['tune_n']} tune (half positives), seed {cfg['seed']}, "
              f"same samples at every point (only the nuisance moves)",
              "- **Varied**: " + "; ".join(f"{k} = {', '.join(f'{v:g}' for v in vals)}"
                                           for k, vals in cfg["vary"].items())
              + (" (full grid)" if cfg.get("grid") else " (one at a time, others nominal)"),
              "- **Nominal**: " + ", ".join(f"{k}={v:g}" for k, v in doc["nominal"].items()),
              f"- **Thresholds**: {doc['protocol']['threshold_rule']}",
              f"- **Where measured**: {doc['protocol']['where_measured']}", "", "## Headline", ""]
    lines += [f"- {h['text']}" for h in doc["headline"] if h["text"]] + [""]
    for h in doc["headline"]:
        lines += [f"### {h['variable']}", "", f"| detector | F1 first | F1 last | F1 < {F1_LEVEL} between | "
                  f"F1 −{F1_DROP} between | rmse_axis first | rmse_axis last |", "|---|---:|---:|---:|---:|---:|---:|"]
        for p in h["detectors"]:
            c, d = p.get(f"f1_below_{F1_LEVEL}_between"), p.get(f"f1_drop_{F1_DROP}_between")
            lines.append(f"| {p['detector']}{' †oracle' if p['oracle'] else ''} | {_g(p['f1_first'])} | "
                         f"{_g(p['f1_last'])} | {_span(c)} | {_span(d)} | "
                         f"{_g(p['rmse_axis_first'])} | {_g(p['rmse_axis_last'])} |")
        lines.append("")
    lines += ["## Plots", ""]
    for var, metric, name in plots:
        lines += [f"### {metric} vs {var}", "", f"![{metric} vs {var}]({name})", ""]
    lines += ["The data of every point (all metric columns, thresholds, nuisance values) is in sweep.json and "
              "sweep.csv.", "", "## Environment", ""]
    env = doc["environment"]
    for k in ("markerbench", "python", "numpy", "opencv", "onnxruntime", "torch", "cpu", "threads", "git_commit"):
        lines.append(f"- **{k}**: {env.get(k)}")
    lines.append("- **plugins**: " + ", ".join(f"{p['name']} {p['version']}" for p in env.get("plugins", [])))
    return "\n".join(lines) + "\n"
