"""Every figure kind, drawn from small real runs: each PNG is written and shows something, and
the data on its axes are the run's (read back from the matplotlib Figure before it is saved)."""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.image import imread

import markerbench
from markerbench.reporting import fairness
from markerbench.reporting.plots import (LOC_GRID, accuracy_vs_throughput_figure, best_throughput,
                                         error_distribution_figure, error_key, localisation_recall_figure,
                                         pr_curves_figure, run_styles)
from markerbench.reporting.style import PANEL_MAX, panel_groups, style_map
from markerbench.reporting.tables import detector_label
from markerbench.results import Results
from markerbench.scoring.analysis import load as load_analysis

DETECTORS = ["shi-tomasi", "corner-subpix", "harris"]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, dict, dict]:
    out = tmp_path_factory.mktemp("figures")
    markerbench.run(detectors=DETECTORS, dataset="synthetic-easy", n=200, tune_n=100, timing_n=64, repeats=3,
                    progress=False, out=out, bootstrap=100)
    stored = Results.load(out)
    return out, stored.doc, stored.errors


def _labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []


def _row(doc: dict, det: str) -> dict:
    return next(r for r in doc["results"] if r["detector"] == det)


def test_every_png_is_written_shows_something_and_is_in_the_report(run):
    out, doc, _ = run
    pngs = sorted((out / "plots").glob("*.png"))
    names = {p.name for p in pngs}
    for kind in ("error_distribution", "accuracy_vs_throughput", "localisation_recall", "error_vs_scale"):
        assert f"{kind}.png" in names, kind
    assert {f"bias_map_{d}.png" for d in DETECTORS} | {f"failures_{d}.png" for d in DETECTORS} <= names
    md = (out / "report.md").read_text(encoding="utf-8")
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p.name
        img = imread(io.BytesIO(p.read_bytes()), format="png")
        assert img.shape[0] >= 200 and img.shape[1] >= 500, (p.name, img.shape)
        assert float(img[..., :3].std()) > 0.05, f"{p.name} is (nearly) blank"
        assert f"(plots/{p.name})" in md, p.name


def test_throughput_plots_the_better_of_single_and_batched_with_intervals(run):
    _, doc, _ = run
    fig, notes = accuracy_vs_throughput_figure(doc)
    assert notes == []
    ax = fig.axes[0]
    assert "images/s" in ax.get_xlabel() and "(px)" in ax.get_ylabel()
    points = {c.get_label(): c for c in ax.collections if isinstance(c, PathCollection) and c.get_label()[0] != "_"}
    for det in DETECTORS:
        row = _row(doc, det)
        best = best_throughput(row)
        assert best.fps == max(row["fps_single"], row["fps_batch"])
        label = next(k for k in points if k.startswith(detector_label(row) + " ("))
        assert ("batched" in label) == (row["fps_batch"] > row["fps_single"])
        (x, y), = points[label].get_offsets()
        assert x == pytest.approx(best.fps) and y == pytest.approx(row["rmse_axis_px"])
        filled = points[label].get_facecolor()[0][:3].tolist() != [1.0, 1.0, 1.0]
        assert filled == best.batched  # filled marker = batched
    # One error bar per detector; vertical extent = the RMSE interval.
    bars = [c for c in ax.containers if c.__class__.__name__ == "ErrorbarContainer"]
    assert len(bars) == len(DETECTORS)
    spans = sorted(np.asarray(seg)[:, 1].tolist() for b in bars for seg in b.lines[2][-1].get_segments())
    np.testing.assert_allclose(spans, sorted(_row(doc, d)["rmse_axis_px_ci"] for d in DETECTORS))
    # The legend sits right of the axes, never over the data.
    fig.canvas.draw()
    assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1


def test_localisation_recall_curves_are_recomputed_from_the_errors(run):
    _, doc, errors = run
    fig, _ = localisation_recall_figure(doc, errors)
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    u = np.log(LOC_GRID)
    for det in DETECTORS:
        row = _row(doc, det)
        line = next(v for k, v in lines.items() if k.startswith(detector_label(row) + " (AUC"))
        e = errors[error_key(row)]
        want = np.array([(e <= t).sum() for t in LOC_GRID]) / row["n_positive"]
        np.testing.assert_allclose(line.get_ydata(), want)
        area = np.sum((want[1:] + want[:-1]) * np.diff(u)) / 2 / (u[-1] - u[0])
        # The scorer counts errors in 1e-4 px bins, so its area can differ by a step at a grid point.
        assert area == pytest.approx(row["loc_auc"], abs=2e-3)
    bound = doc["coverage"]["datasets"][0]["crlb_axis_px"]
    vertical = [ln for ln in ax.get_lines() if ln.get_label().startswith("Cramér–Rao")]
    assert len(vertical) == 1 and vertical[0].get_xdata()[0] == pytest.approx(math.sqrt(2) * bound)
    assert "(px" in ax.get_xlabel() and "share" in ax.get_ylabel()


def test_error_distribution_marks_each_median(run):
    _, doc, errors = run
    fig, _ = error_distribution_figure(doc, errors)
    ax = fig.axes[0]
    medians = {ln.get_label(): ln.get_xdata()[0] for ln in ax.get_lines() if not ln.get_label().startswith("_")}
    for det in DETECTORS:
        row = _row(doc, det)
        assert medians[detector_label(row)] == pytest.approx(max(np.median(errors[error_key(row)]), 1e-4))
    assert "(px" in ax.get_xlabel()


def test_a_detector_looks_the_same_in_every_figure(run):
    out, doc, errors = run
    styles, _ = run_styles(doc)
    thr, _ = accuracy_vs_throughput_figure(doc)
    loc, _ = localisation_recall_figure(doc, errors)
    summary = doc["error_analysis"]
    rec = fairness._error_vs_figure("scale", summary["variables"]["scale"], summary["rows"], load_analysis(out), doc)
    for det in DETECTORS:
        colour = styles[det].colour
        scatter = next(c for c in thr.axes[0].collections if c.get_label().startswith(det + " ("))
        assert tuple(scatter.get_edgecolor()[0]) == pytest.approx(_rgba(colour))
        line = next(ln for ln in loc.axes[0].get_lines() if ln.get_label().startswith(det + " ("))
        assert line.get_color() == colour and line.get_marker() == styles[det].marker
        recall = next(ln for ax in rec.axes for ln in ax.get_lines() if ln.get_label() == det)
        assert recall.get_color() == colour


def _rgba(colour: str) -> tuple[float, ...]:
    from matplotlib.colors import to_rgba

    return to_rgba(colour)


def test_error_vs_axes_carry_units_and_say_only_what_is_drawn(run):
    out, doc, _ = run
    summary = doc["error_analysis"]
    arrays = load_analysis(out)
    for name, var in summary["variables"].items():
        fig = fairness._error_vs_figure(name, var, summary["rows"], arrays, doc)
        bottom = fig.axes[-2:]
        for ax in bottom:
            label = ax.get_xlabel()
            assert "(" in label and f"{name}: {name}" not in label, label
        assert all(ax.get_ylabel() for ax in fig.axes[2:])
        keys = _labels(fig.axes[1])
        assert not any("dashed" in k for k in keys)  # no oracle row in this run, so no dashed lines promised
        recall = [ln for ax in fig.axes[3::2] for ln in ax.get_lines() if ln.get_label() in DETECTORS]
        assert sorted(ln.get_label() for ln in recall) == sorted(DETECTORS)


def test_coinciding_curves_stay_visible_and_are_named():
    curve = {"recall": [0.0, 0.5, 1.0], "precision": [1.0, 1.0, 0.9]}
    rows = [{"detector": d, "dataset": "frames", "split": "test", "status": "ok", "mode": "frame", "ap": 0.97,
             "precision": 0.95, "recall": 0.9, "plugin": "p", "pr_curve": curve} for d in ("a-one", "a-two")]
    rows.append({**rows[0], "detector": "b", "pr_curve": {"recall": [0.0, 1.0], "precision": [0.5, 0.4]}})
    fig, notes = pr_curves_figure({"results": rows, "datasets": [{"name": "frames", "mode": "frame"}]})
    lines = {ln.get_label().split(" (")[0]: ln for ln in fig.axes[0].get_lines() if "AP" in ln.get_label()}
    assert set(lines) == {"a-one", "a-two", "b"}
    np.testing.assert_array_equal(lines["a-one"].get_ydata(), lines["a-two"].get_ydata())  # data untouched
    assert lines["a-one"].get_linestyle() != "-" and lines["a-one"].get_linestyle() == lines["a-two"].get_linestyle()
    assert lines["a-one"]._dash_pattern[0] != lines["a-two"]._dash_pattern[0]  # they take turns along the path
    assert lines["b"].get_linestyle() == "-"
    assert len(notes) == 1 and "a-one, a-two" in notes[0] and "b" not in notes[0].split("curve")[0]


def test_style_map_is_fixed_by_name_and_distinct_within_a_panel():
    families = ["net", "net-s2", "net-wide", "mix-centroid", "corner"]
    names = [f"{f}-{v}" if v else f for f in families for v in ("", "fp16", "tta", "int8", "x", "y", "z")][:38]
    members = [(n, "plug-a" if n.startswith(("net", "mix")) else "plug-b") for n in names]
    groups = panel_groups(members)
    assert sorted(n for g in groups for n in g.names) == sorted(names)
    assert all(len(g.names) <= PANEL_MAX for g in groups) and len(groups) > 1
    one = style_map(names, [g.names for g in groups])
    again = style_map(list(reversed(names)), [g.names for g in reversed(groups)])
    assert one == again  # the set decides, not the order
    assert len({(s.colour, s.marker) for s in one.values()}) == len(names)
    for g in groups:
        assert len({one[n].colour for n in g.names}) == len(g.names), g.title
    assert style_map(["corner"])["corner"] == style_map(["corner", "other"])["corner"]  # no clash: its own slot


def test_sweep_figures_and_headline_stay_on_the_grid(tmp_path):
    from markerbench.workflows.sweep import bracket, curves, run_sweep, sweep_figure

    res = run_sweep(detectors=DETECTORS, vary=[("blur", [0.0, 1.5, 3.0])], n=60, tune_n=30, progress=False,
                    out=tmp_path)
    doc = res.doc
    for metric in ("rmse_axis_px", "f1", "accuracy"):
        fig = sweep_figure(doc, "blur", metric)
        ax = fig.axes[0]
        assert ax.get_xlabel() == "blur (Gaussian sigma, px)" and ax.get_ylabel()
        drawn = {ln.get_label(): ln for ln in ax.get_lines()}
        for det, (xs, ys) in curves(doc, "blur", metric).items():
            np.testing.assert_allclose(drawn[det].get_xdata(), xs)
            np.testing.assert_allclose(drawn[det].get_ydata(), [np.nan if v is None else v for v in ys])
        assert (tmp_path / "plots" / f"sweep_{metric}_vs_blur.png").stat().st_size > 5000
    text = doc["headline"][0]["text"]
    assert "≈" not in text and re.search(r"between blur \d|up to blur|at blur = 0 already|never loses", text)
    assert bracket([0, 1.5, 3], [1.0, 0.95, 0.85]) == (1.5, 3.0)
    assert bracket([0, 1.5, 3], [0.8, 0.7, 0.6]) == (None, 0.0)
    assert bracket([0, 1.5, 3], [1.0, None, 0.95]) is None


def test_trajectory_has_a_panel_per_pose_component(tmp_path):
    from markerbench.workflows.tracking.outputs import trajectory_figure, trajectory_plot

    frames = np.arange(20)
    head = ["frame", "body"] + [f"{p}_{a}" for p in ("tvec", "rvec", "true_tvec", "true_rvec") for a in "xyz"]
    rows = []
    for f in frames:
        t = [0.05 + 0.001 * f, -0.44 + 0.002 * f, 3.24 - 0.0005 * f]  # metres: tz dwarfs tx and ty
        r = [1.7, -0.3 + 0.001 * f, 0.1]
        rows.append([f, "store", *[v + 1e-4 for v in t], *r, *t, *r])
    path = tmp_path / "pose_x.csv"
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows([head, *rows])
    with path.open() as fh:
        fig = trajectory_figure(list(csv.DictReader(fh)), "x")
    panels = [ax for ax in fig.axes if ax.get_ylabel()]
    assert [ax.get_ylabel() for ax in panels[:3]] == ["tx (mm)", "ty (mm)", "tz (mm)"]
    for j, ax in enumerate(panels[:3]):  # each component on its own axis, in mm
        est = next(ln for ln in ax.get_lines() if ln.get_label() == "estimated")
        np.testing.assert_allclose(est.get_ydata(), [1000 * (r[2 + j]) for r in rows])
        low, high = ax.get_ylim()
        assert high - low < 100  # the motion fills the panel (a shared axis would span 0-3,240 mm)
    assert trajectory_plot(tmp_path / "t.png", path, "x").stat().st_size > 10000

