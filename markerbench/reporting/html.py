"""report.html: the same content as report.md, self-contained (inline CSS, plots as data URIs)."""

from __future__ import annotations

import base64
import html
import re
from typing import Any, Mapping, Sequence

from markerbench.reporting import fairness, fmt, summary
from markerbench.reporting.dataset_notes import dataset_notes
from markerbench.reporting.markdown import FAILURE_LIMIT
from markerbench.reporting.paper import NOTES as PAPER_NOTES
from markerbench.reporting.plots import Plot
from markerbench.reporting.tables import (Table, coverage_table, detectors_table, extended_table, failures,
                                          frame_table, has_coverage, is_frame_run, metric_definitions, table_i)

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1280px; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .55em; vertical-align: top; }
th { background: #f2f2f2; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
td.paper, th.paper { background: #f7f7fb; color: #555; }
tr.oracle td { background: #fff8e6; font-style: italic; }
tr.failed td { background: #fdecec; color: #8a1f1f; }
tr.position-only td { color: #666; }
ul.notes { font-size: .85em; color: #444; }
code, pre { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: .9em; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; white-space: pre-wrap; }
dl.items { display: grid; grid-template-columns: max-content auto; gap: .15em 1em; }
dl.items dt { font-weight: bold; } dl.items dd { margin: 0; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: .85em; color: #444; }
"""


def esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def prose(text: str) -> str:
    """Escape ``text``; `backticked` parts become <code>."""
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", esc(text))


def table(t: Table) -> str:
    def cls(*names: str) -> str:
        names = tuple(n for n in names if n)
        return f' class="{" ".join(names)}"' if names else ""

    head = "".join(f"<th{cls('r' if a == 'r' else '', c)}>{esc(h)}</th>"
                   for h, a, c in zip(t.columns, t.align, t.col_classes))
    body = []
    for row, row_cls in zip(t.rows, t.row_classes):
        cells = []
        for c, a, css in zip(row, t.align, t.col_classes):
            s = f"<code>{esc(c.text)}</code>" if css == "code" and c.text != fmt.DASH else esc(c.text)
            if c.bold:
                s = f"<strong>{s}</strong>"
            cells.append(f"<td{cls('r' if a == 'r' else '', css if css != 'code' else '')}>{s}</td>")
        body.append(f"<tr{cls(*row_cls)}>{''.join(cells)}</tr>")
    out = f'<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n' + "\n".join(body) + "\n</tbody>\n</table>\n"
    if t.notes:
        out += '<ul class="notes">' + "".join(f"<li>{prose(n)}</li>" for n in t.notes) + "</ul>\n"
    return out


def _items(items: Sequence[summary.Item]) -> str:
    rows = "".join(f"<dt>{esc(k)}</dt><dd>{f'<code>{esc(v)}</code>' if is_code else esc(v)}</dd>"
                   for k, v, is_code in items)
    return f'<dl class="items">{rows}</dl>\n'


def _figure(p: Plot) -> str:
    data = base64.b64encode(p.png).decode("ascii")
    notes = "".join(f"<br>{esc(n)}" for n in p.notes)
    return (f"<h3>{esc(p.title)}</h3>\n<figure><img alt=\"{esc(p.title)}\" src=\"data:image/png;base64,{data}\">"
            f"<figcaption>{esc(p.caption)}{notes}</figcaption></figure>\n")


def render(results: Mapping[str, Any], plots: Sequence[Plot], analysis: Sequence[Plot] = ()) -> str:
    title = summary.title(results)
    parts = [f"<h1>{esc(title)}</h1>", "<h2>Run</h2>", _items(summary.run_items(results))]
    notes = dataset_notes(results)  # skipped samples, reference method, tune-on-test (user data)
    if notes:
        parts += ["<h3>Dataset notes</h3>", '<ul class="notes">' + "".join(f"<li>{prose(n)}</li>" for n in notes)
                  + "</ul>"]

    if is_frame_run(results):
        parts += ["<h2>Frame-mode results</h2>", table(frame_table(results))]
    else:
        parts += ["<h2>Table I layout</h2>",
                  "<p>Per-axis RMSE as in the paper's Table I, with the paper's values beside ours "
                  "where a detector reproduces a paper row.</p>", table(table_i(results))]
        parts += ["<h3>Paper comparison notes</h3>",
                  '<ul class="notes">' + "".join(f"<li>{prose(n)}</li>" for n in PAPER_NOTES) + "</ul>"]

    parts += ["<h2>All metrics</h2>",
              "<p>RMSE here is Euclidean (rmse_px = √2 × per-axis); FPS are the median of repeats "
              "with their interquartile range.</p>", table(extended_table(results))]
    fails = failures(results)
    if fails:
        parts.append("<h3>Failures</h3>")
        for label, message in fails:
            if len(message) > FAILURE_LIMIT:
                message = message[:FAILURE_LIMIT] + "\n… (truncated)"
            parts.append(f"<p><strong>{esc(label)}</strong></p><pre>{esc(message.rstrip())}</pre>")

    if has_coverage(results):
        parts += ["<h2>Coverage and the physical limit</h2>", f"<p>{prose(summary.coverage_text(results))}</p>",
                  table(coverage_table(results))]
    if fairness.tuned_pairs(results):
        parts += ["<h2>Default vs tuned</h2>", table(fairness.tuned_table(results))]
    if fairness.has_intervals(results):
        parts += ["<h2>Confidence intervals</h2>", table(fairness.ci_table(results))]
    if results.get("comparisons"):
        parts += ["<h2>Pairwise comparisons</h2>", table(fairness.comparisons_table(results))]
    parts += ["<h2>Detectors</h2>", table(detectors_table(results))]
    parts += ["<h2>Plots</h2>"] + [_figure(p) for p in plots]
    if analysis:
        parts += ["<h2>Error analysis</h2>"] + [_figure(p) for p in analysis]

    parts.append("<h2>Protocol notes</h2>")
    parts.append(_items(summary.protocol_items(results)) if results.get("protocol") else "<p>No protocol recorded.</p>")
    diffs = fairness.paper_differences(results)
    if diffs:
        parts += ["<h3>Differences from the paper's protocol</h3>",
                  '<ul class="notes">' + "".join(f"<li>{prose(d)}</li>" for d in diffs) + "</ul>"]
    parts += ["<h2>Metric definitions</h2>", table(metric_definitions())]
    parts += ["<h2>Environment</h2>", _items(summary.environment_items(results))]
    plugins = summary.plugin_items(results)
    if plugins:
        parts.append("<table><thead><tr><th>Plugin</th><th>Version</th></tr></thead><tbody>"
                     + "".join(f"<tr><td>{esc(n)}</td><td>{esc(v)}</td></tr>" for n, v in plugins)
                     + "</tbody></table>")
    body = "\n".join(parts)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")
