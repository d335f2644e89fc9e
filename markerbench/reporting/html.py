"""report.html: the report's sections (sections.py) drawn as one self-contained page (inline CSS, plots as data URIs)."""

from __future__ import annotations

import base64
import html
import re
from typing import Any, Mapping, Sequence

from markerbench.reporting import fmt, summary
from markerbench.reporting.markdown import FAILURE_LIMIT
from markerbench.reporting.plots import Plot
from markerbench.reporting.sections import Block, Bullets, Fenced, Figure, Items, Para, PluginTable, sections
from markerbench.reporting.tables import Table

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
    """report.html: the title, then every section of ``sections.sections`` drawn as HTML."""
    title = summary.title(results)
    parts = [f"<h1>{esc(title)}</h1>"]
    for sec in sections(results, plots, analysis):
        parts.append(f"<h{sec.level}>{esc(sec.title)}</h{sec.level}>")
        parts += [_block(b) for b in sec.blocks]
    body = "\n".join(parts)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")


def _block(b: Block) -> str:
    if isinstance(b, Table):
        return table(b)
    if isinstance(b, Para):
        return f"<p>{prose(b.text)}</p>"
    if isinstance(b, Bullets):
        return '<ul class="notes">' + "".join(f"<li>{prose(n)}</li>" for n in b.items) + "</ul>"
    if isinstance(b, Items):
        return _items(b.items)
    if isinstance(b, Fenced):
        text = b.text if len(b.text) <= FAILURE_LIMIT else b.text[:FAILURE_LIMIT] + "\n… (truncated)"
        return f"<p><strong>{esc(b.label)}</strong></p><pre>{esc(text.rstrip())}</pre>"
    if isinstance(b, Figure):
        return _figure(b.plot)
    if isinstance(b, PluginTable):
        return ("<table><thead><tr><th>Plugin</th><th>Version</th></tr></thead><tbody>"
                + "".join(f"<tr><td>{esc(n)}</td><td>{esc(v)}</td></tr>" for n, v in b.plugins) + "</tbody></table>")
    raise TypeError(f"unknown report block {type(b).__name__}")
