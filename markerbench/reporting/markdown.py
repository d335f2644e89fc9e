"""report.md: the run summary, the Table I layout, the extended table, plots and protocol."""

from __future__ import annotations

import re
from typing import Any, Mapping, Sequence

from markerbench.reporting import fairness, fmt, summary
from markerbench.reporting.dataset_notes import dataset_notes
from markerbench.reporting.paper import NOTES as PAPER_NOTES
from markerbench.reporting.plots import Plot
from markerbench.reporting.tables import (Table, coverage_table, detectors_table, extended_table, failures,
                                          frame_table, has_coverage, is_frame_run, metric_definitions, table_i)

_SPECIAL = re.compile(r"([\\`*_\[\]<>|])")
FAILURE_LIMIT = 2000


def escape(text: str) -> str:
    """Escape Markdown specials (pipes included) in one line of text."""
    return _SPECIAL.sub(r"\\\1", " ".join(str(text).split()))


def code(text: str, in_table: bool = False) -> str:
    """An inline code span that survives backticks (and, with ``in_table``, pipes) in ``text``."""
    text = " ".join(str(text).split())
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    if in_table:
        text = text.replace("|", "\\|")
    return f"{fence}{pad}{text}{pad}{fence}"


def table(t: Table) -> str:
    def cell(c: Any, css: str) -> str:
        s = code(c.text, in_table=True) if css == "code" and c.text != fmt.DASH else escape(c.text)
        return f"**{s}**" if c.bold else s

    lines = [
        "| " + " | ".join(escape(h) for h in t.columns) + " |",
        "|" + "|".join("---:" if a == "r" else "---" for a in t.align) + "|",
    ]
    for row in t.rows:
        lines.append("| " + " | ".join(cell(c, css) for c, css in zip(row, t.col_classes)) + " |")
    out = "\n".join(lines) + "\n"
    if t.notes:
        out += "\n" + "\n".join(f"- {escape_prose(n)}" for n in t.notes) + "\n"
    return out


def escape_prose(text: str) -> str:
    """Escape ``text`` but keep its `code` spans (our own notes use them) as they are."""
    parts = re.split(r"(`[^`]+`)", text)
    return "".join(p if p.startswith("`") and p.endswith("`") and len(p) > 1 else _SPECIAL.sub(r"\\\1", p)
                   for p in parts)


def _items(items: Sequence[summary.Item]) -> str:
    return "\n".join(f"- **{escape(k)}**: {code(v) if is_code else escape(v)}" for k, v, is_code in items) + "\n"


def _fenced(text: str) -> str:
    text = str(text)
    if len(text) > FAILURE_LIMIT:
        text = text[:FAILURE_LIMIT] + "\n… (truncated)"
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    fence = "`" * max(3, longest + 1)
    return f"{fence}text\n{text.rstrip()}\n{fence}\n"


def render(results: Mapping[str, Any], plots: Sequence[Plot], analysis: Sequence[Plot] = ()) -> str:
    parts = [f"# {escape(summary.title(results))}\n", "## Run\n", _items(summary.run_items(results))]
    notes = dataset_notes(results)  # skipped samples, reference method, tune-on-test (user data)
    if notes:
        parts += ["### Dataset notes\n", "\n".join(f"- {escape_prose(n)}" for n in notes) + "\n"]

    if is_frame_run(results):
        parts += ["## Frame-mode results\n", table(frame_table(results))]
    else:
        parts += ["## Table I layout\n",
                  "Per-axis RMSE as in the paper's Table I, with the paper's values beside ours "
                  "where a detector reproduces a paper row.\n", table(table_i(results))]
        parts += ["### Paper comparison notes\n", "\n".join(f"- {escape_prose(n)}" for n in PAPER_NOTES) + "\n"]

    parts += ["## All metrics\n",
              "RMSE here is Euclidean (rmse_px = √2 × per-axis); FPS are the median of repeats "
              "with their interquartile range.\n", table(extended_table(results))]

    fails = failures(results)
    if fails:
        parts.append("### Failures\n")
        for label, message in fails:
            parts += [f"**{escape(label)}**\n", _fenced(message)]

    if has_coverage(results):
        parts += ["## Coverage and the physical limit\n", escape_prose(summary.coverage_text(results)) + "\n",
                  table(coverage_table(results))]
    parts += _fairness_sections(results)
    parts += ["## Detectors\n", table(detectors_table(results))]

    parts.append("## Plots\n")
    for p in plots:
        parts.append(f"### {escape(p.title)}\n")
        parts.append(f"![{escape(p.title)}]({p.filename})\n")
        parts.append(escape(p.caption) + "\n")
        parts += [escape(n) + "\n" for n in p.notes]

    if analysis:
        parts.append("## Error analysis\n")
        for p in analysis:
            parts += [f"### {escape(p.title)}\n", f"![{escape(p.title)}]({p.filename})\n", escape(p.caption) + "\n"]

    parts += ["## Protocol notes\n", _items(summary.protocol_items(results)) if results.get("protocol")
              else "No protocol recorded.\n"]
    diffs = fairness.paper_differences(results)
    if diffs:
        parts += ["### Differences from the paper's protocol\n", "\n".join(f"- {escape_prose(d)}" for d in diffs) + "\n"]

    parts += ["## Metric definitions\n", table(metric_definitions())]
    parts += ["## Environment\n", _items(summary.environment_items(results))]
    plugins = summary.plugin_items(results)
    if plugins:
        parts += ["| Plugin | Version |\n|---|---|\n"
                  + "".join(f"| {escape(n)} | {escape(v)} |\n" for n, v in plugins)]
    return "\n".join(parts)


def _fairness_sections(results: Mapping[str, Any]) -> list[str]:
    """Default vs tuned, intervals and pairwise comparisons (when the run has them)."""
    parts: list[str] = []
    if fairness.tuned_pairs(results):
        parts += ["## Default vs tuned\n", table(fairness.tuned_table(results))]
    if fairness.has_intervals(results):
        parts += ["## Confidence intervals\n", table(fairness.ci_table(results))]
    if results.get("comparisons"):
        parts += ["## Pairwise comparisons\n", table(fairness.comparisons_table(results))]
    return parts
