"""The report's content as an ordered list of sections, drawn by both renderers.

``report.md`` (markdown.py) and ``report.html`` (html.py) differ only in how they draw a
block; what the report says, and in which order, is decided once here. Adding a section
is one entry in :func:`sections`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence, Union

from markerbench.reporting import fairness, summary
from markerbench.reporting.dataset_notes import dataset_notes
from markerbench.reporting.paper import NOTES as PAPER_NOTES
from markerbench.reporting.plots import Plot, all_figures
from markerbench.reporting.tables import (Table, coverage_table, detectors_table, extended_table, failures,
                                          frame_table, has_coverage, is_frame_run, metric_definitions, table_i)


@dataclass(frozen=True)
class Para:
    """A paragraph of prose (`backticks` become code)."""

    text: str


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]


@dataclass(frozen=True)
class Items:
    """Key/value lines (``summary.Item`` triples)."""

    items: tuple[summary.Item, ...]


@dataclass(frozen=True)
class Fenced:
    """Preformatted text (tracebacks), with a bold label above it."""

    label: str
    text: str


@dataclass(frozen=True)
class Figure:
    plot: Plot


@dataclass(frozen=True)
class PluginTable:
    plugins: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Collapsed:
    """Blocks a reader opens on demand (a <details> element): long reference material."""

    summary: str
    blocks: tuple["Block", ...]


Block = Union[Para, Bullets, Items, Fenced, Figure, PluginTable, Table, Collapsed]

#: Reference tables longer than this are folded into a collapsed block.
FOLD_ROWS = 12


@dataclass
class Section:
    """A heading (level 2 or 3) and its blocks."""

    title: str
    level: int = 2
    blocks: list[Block] = field(default_factory=list)


def figures(plots: Sequence[Plot]) -> list[Block]:
    """Each figure in order; a group of per-detector figures (``Plot.group``) folded into one
    collapsed block where the group's first figure stood."""
    out: list[Block] = []
    groups: dict[str, list[Plot]] = {}
    for p in plots:
        if not p.group:
            out.append(Figure(p))
        elif p.group not in groups:
            groups[p.group] = [p]
            out.append(Collapsed(p.group, ()))  # a placeholder, filled below
        else:
            groups[p.group].append(p)
    return [Collapsed(f"{b.summary} ({len(groups[b.summary])} figures)", tuple(Figure(p) for p in groups[b.summary]))
            if isinstance(b, Collapsed) else b for b in out]


def sections(results: Mapping[str, Any], plots: Sequence[Plot], analysis: Sequence[Plot] = ()) -> list[Section]:
    """Every section of the report of ``results``, in order (empty ones left out)."""
    out = [Section("Run", 2, [Items(tuple(summary.run_items(results)))])]
    notes = dataset_notes(results)  # skipped samples, reference method, tune-on-test (user data)
    if notes:
        out.append(Section("Dataset notes", 3, [Bullets(tuple(notes))]))
    if is_frame_run(results):
        out.append(Section("Frame-mode results", 2, [frame_table(results)]))
    else:
        out.append(Section("Table I layout", 2, [
            Para("Per-axis RMSE as in the paper's Table I, with the paper's values beside ours where a detector "
                 "reproduces a paper row."), table_i(results)]))
        out.append(Section("Paper comparison notes", 3, [Bullets(tuple(PAPER_NOTES))]))
    out.append(Section("All metrics", 2, [
        Para("RMSE here is Euclidean (rmse_px = √2 × per-axis); FPS are the median of repeats with their "
             "interquartile range."), extended_table(results)]))
    fails = failures(results)
    if fails:
        out.append(Section("Failures", 3, [Fenced(label, message) for label, message in fails]))
    if has_coverage(results):
        out.append(Section("Coverage and the physical limit", 2,
                           [Para(summary.coverage_text(results)), coverage_table(results)]))
    if fairness.tuned_pairs(results):
        out.append(Section("Default vs tuned", 2, [fairness.tuned_table(results)]))
    if fairness.has_intervals(results):
        out.append(Section("Confidence intervals", 2, [fairness.ci_table(results)]))
    if results.get("comparisons"):
        full = fairness.comparisons_table(results)
        out.append(Section("Pairwise comparisons", 2, [
            fairness.comparisons_summary(results),
            Collapsed(f"Every pair: {len(full.rows):,} comparisons", (full,))]))
    dets = detectors_table(results)
    # A long list is reference material: folded, as the metric definitions are.
    folded = Collapsed(f"{len(dets.rows)} detectors: plugin, options, description", (dets,))
    out.append(Section("Detectors", 2, [dets if len(dets.rows) <= FOLD_ROWS else folded]))
    out.append(Section("Plots", 2, figures(plots)))
    if analysis:
        out.append(Section("Error analysis", 2, figures(analysis)))
    if not all_figures(results):
        out.append(Section("Figures left out", 2, [Para(
            "This run is read through a summary (a robustness point), so it drew only the figures above. The "
            "localisation-recall curves, error-vs-variable figures, bias maps and failure galleries come from "
            "its cached predictions with `markerbench report RUN_DIR --all-figures`.")]))
    out.append(Section("Protocol notes", 2, [Items(tuple(summary.protocol_items(results))) if results.get("protocol")
                                             else Para("No protocol recorded.")]))
    diffs = fairness.paper_differences(results)
    if diffs:
        out.append(Section("Differences from the paper's protocol", 3, [Bullets(tuple(diffs))]))
    defs = metric_definitions()
    out.append(Section("Metric definitions", 2, [Collapsed(f"{len(defs.rows)} metrics: name, unit, which way is "
                                                           "better, definition", (defs,))]))
    env: list[Block] = [Items(tuple(summary.environment_items(results)))]
    plugins = summary.plugin_items(results)
    if plugins:
        env.append(PluginTable(tuple(plugins)))
    out.append(Section("Environment", 2, env))
    return out
