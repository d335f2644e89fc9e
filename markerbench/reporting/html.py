"""report.html: the report's sections (sections.py) drawn as one self-contained page.

Inline CSS, plots as data URIs, and a few lines of inline JavaScript (nothing fetched): a
table of contents built from the section list, tables that sort on a header click
(numerically on each cell's first number in right-aligned columns), and <details> blocks
that open when a link points inside them.
"""

from __future__ import annotations

import base64
import html
import re
from typing import Any, Mapping, Sequence

from markerbench.reporting import fmt, summary
from markerbench.reporting.markdown import FAILURE_LIMIT
from markerbench.reporting.plots import Plot
from markerbench.reporting.sections import (Block, Bullets, Collapsed, Fenced, Figure, Items, Para, PluginTable,
                                            Section, sections)
from markerbench.reporting.tables import Table

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 1.5em auto;
       max-width: 1400px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: .3em; }
h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin: 1.4em 0 .5em; }
h3 { margin: 1em 0 .4em; }
table { border-collapse: collapse; margin: .5em 0; font-size: .85em; }
th, td { border: 1px solid #ccc; padding: .2em .5em; vertical-align: top; }
th { background: #f2f2f2; }
table.sortable th { cursor: pointer; user-select: none; white-space: nowrap; }
table.sortable th::after { content: " \\2195"; color: #aaa; font-size: .8em; }
table.sortable th[aria-sort="ascending"]::after { content: " \\25B2"; color: #333; }
table.sortable th[aria-sort="descending"]::after { content: " \\25BC"; color: #333; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
td.r, td:first-child { white-space: nowrap; }  /* one line per row: numbers and names never wrap */
td.paper, th.paper { background: #f7f7fb; color: #555; }
tr.oracle td { background: #fff8e6; font-style: italic; }
tr.failed td { background: #fdecec; color: #8a1f1f; }
tr.position-only td { color: #666; }
ul.notes { font-size: .85em; color: #444; margin: .3em 0; }
td code { overflow-wrap: anywhere; }  /* option JSON wraps instead of squeezing the prose beside it */
code, pre { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: .9em; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; white-space: pre-wrap; }
dl.items { display: grid; grid-template-columns: max-content auto; gap: .1em 1em; margin: .4em 0; }
dl.items dt { font-weight: bold; } dl.items dd { margin: 0; }
figure { margin: .6em 0 1.2em; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .85em; color: #444; }
details { margin: .5em 0; } details > summary { cursor: pointer; color: #1a4f8b; font-weight: 600; }
nav.toc { background: #fafafa; border: 1px solid #e4e4e4; padding: .4em 1em; font-size: .9em; }
nav.toc > ol { columns: 3 16em; margin: .3em 0; padding-left: 1.4em; }
nav.toc li { break-inside: avoid; } nav.toc ol ol { font-size: .92em; padding-left: 1.1em; }
.wide { overflow-x: auto; }
"""

#: Table sorting and <details> opening; inline so that the page stays one file that fetches nothing.
SCRIPT = """
(function () {
  function num(cell) {
    var s = cell.textContent.replace(/[,\\u202f\\u2009]/g, "").replace(/\\u2212/g, "-");
    var m = s.match(/[-+]?(?:\\d+\\.?\\d*|\\.\\d+)(?:e[-+]?\\d+)?/i);
    return m ? parseFloat(m[0]) : null;
  }
  function sortBy(table, col, th) {
    var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
    var numeric = th.classList.contains("r");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows).map(function (r, i) {
      var c = r.cells[col], text = c ? c.textContent.trim() : "";
      return {row: r, i: i, text: text, n: c && numeric ? num(c) : null};
    });
    rows.sort(function (a, b) {
      var ka = numeric ? a.n : a.text, kb = numeric ? b.n : b.text;
      var ea = ka === null || ka === "" || ka === "\\u2014", eb = kb === null || kb === "" || kb === "\\u2014";
      if (ea !== eb) return ea ? 1 : -1;  /* no value: last, whichever the direction */
      if (!ea && ka !== kb) return dir * (numeric ? ka - kb : String(ka).localeCompare(String(kb)));
      return a.i - b.i;
    });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (h) { h.removeAttribute("aria-sort"); });
    th.setAttribute("aria-sort", dir > 0 ? "ascending" : "descending");
    rows.forEach(function (r) { body.appendChild(r.row); });
  }
  document.querySelectorAll("table.sortable").forEach(function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
      th.tabIndex = 0;
      th.title = "sort by this column";
      th.addEventListener("click", function () { sortBy(table, col, th); });
      th.addEventListener("keydown", function (e) {
        if (e.key === "Enter" || e.key === " ") { e.preventDefault(); sortBy(table, col, th); }
      });
    });
  });
  function reveal() {
    var id = decodeURIComponent(location.hash.slice(1)), el = id && document.getElementById(id);
    for (var p = el; p; p = p.parentElement) { if (p.tagName === "DETAILS") p.open = true; }
    if (el) el.scrollIntoView();
  }
  window.addEventListener("hashchange", reveal);
  if (location.hash) reveal();
})();
"""


def esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def prose(text: str) -> str:
    """Escape ``text``; `backticked` parts become <code>."""
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", esc(text))


class Anchors:
    """Unique, readable element ids from titles (``Error vs scale`` -> ``error-vs-scale``)."""

    def __init__(self) -> None:
        self._used: set[str] = set()

    def new(self, title: str, prefix: str = "") -> str:
        base = prefix + (re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-") or "part")
        slug, i = base, 2
        while slug in self._used:
            slug, i = f"{base}-{i}", i + 1
        self._used.add(slug)
        return slug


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
    out = (f'<div class="wide"><table class="sortable">\n<thead><tr>{head}</tr></thead>\n<tbody>\n'
           + "\n".join(body) + "\n</tbody>\n</table></div>\n")
    if t.notes:
        out += '<ul class="notes">' + "".join(f"<li>{prose(n)}</li>" for n in t.notes) + "</ul>\n"
    return out


def _items(items: Sequence[summary.Item]) -> str:
    rows = "".join(f"<dt>{esc(k)}</dt><dd>{f'<code>{esc(v)}</code>' if is_code else esc(v)}</dd>"
                   for k, v, is_code in items)
    return f'<dl class="items">{rows}</dl>\n'


def png_size(png: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, or None if ``png`` is not one."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or len(png) < 24:
        return None
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def _figure(p: Plot, anchor: str) -> str:
    data = base64.b64encode(p.png).decode("ascii")
    notes = "".join(f"<br>{prose(n)}" for n in p.notes)
    size = png_size(p.png)
    # The size lets the browser lay the page out before decoding the images (no jumps while reading).
    dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
    return (f"<figure id=\"{anchor}\"><h3>{esc(p.title)}</h3>"
            f"<img alt=\"{esc(p.title)}\"{dims} src=\"data:image/png;base64,{data}\">"
            f"<figcaption>{prose(p.caption)}{notes}</figcaption></figure>\n")


def _plan(secs: Sequence[Section]) -> tuple[list[str], dict[int, str]]:
    """An id per section and per figure or collapsed block (keyed by ``id()``), in page order."""
    anchors = Anchors()
    anchors.new("contents")
    sec_ids = [anchors.new(s.title) for s in secs]
    block_ids: dict[int, str] = {}

    def walk(blocks: Sequence[Block]) -> None:
        for b in blocks:
            if isinstance(b, Figure):
                block_ids[id(b)] = anchors.new(b.plot.title, "fig-")
            elif isinstance(b, Collapsed):
                block_ids[id(b)] = anchors.new(b.summary, "more-")
                walk(b.blocks)

    for s in secs:
        walk(s.blocks)
    return sec_ids, block_ids


def toc(secs: Sequence[Section], sec_ids: Sequence[str], block_ids: Mapping[int, str]) -> str:
    """The table of contents: level-2 sections, their level-3 sections and open figures nested."""
    items: list[tuple[str, list[str]]] = []
    for sec, sid in zip(secs, sec_ids):
        link = f'<a href="#{sid}">{esc(sec.title)}</a>'
        if sec.level <= 2 or not items:
            items.append((link, []))
        else:
            items[-1][1].append(link)
        for b in sec.blocks:  # open figures (those in a collapsed block are reached through it)
            if isinstance(b, Figure):
                items[-1][1].append(f'<a href="#{block_ids[id(b)]}">{esc(b.plot.title)}</a>')
            elif isinstance(b, Collapsed) and any(isinstance(x, Figure) for x in b.blocks):
                items[-1][1].append(f'<a href="#{block_ids[id(b)]}">{esc(b.summary)}</a>')
    lis = "".join(f"<li>{link}" + (f"<ol>{''.join(f'<li>{s}</li>' for s in sub)}</ol>" if sub else "") + "</li>"
                  for link, sub in items)
    return f'<nav class="toc" id="contents" aria-label="Contents"><strong>Contents</strong><ol>{lis}</ol></nav>'


def render(results: Mapping[str, Any], plots: Sequence[Plot], analysis: Sequence[Plot] = ()) -> str:
    """report.html: the title, the contents, then every section of ``sections.sections`` drawn as HTML."""
    title = summary.title(results)
    secs = sections(results, plots, analysis)
    sec_ids, block_ids = _plan(secs)
    parts = [f"<h1>{esc(title)}</h1>", toc(secs, sec_ids, block_ids)]
    for sec, sid in zip(secs, sec_ids):
        parts.append(f'<section id="{sid}">\n<h{sec.level}>{esc(sec.title)}</h{sec.level}>')
        parts += [_block(b, block_ids) for b in sec.blocks]
        parts.append("</section>")
    body = "\n".join(parts)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n{body}\n"
            f"<script>{SCRIPT}</script>\n</body>\n</html>\n")


def _block(b: Block, ids: Mapping[int, str]) -> str:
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
        return _figure(b.plot, ids[id(b)])
    if isinstance(b, Collapsed):
        inner = "\n".join(_block(x, ids) for x in b.blocks)
        return f'<details id="{ids[id(b)]}"><summary>{esc(b.summary)}</summary>\n{inner}\n</details>'
    if isinstance(b, PluginTable):
        return ("<table><thead><tr><th>Plugin</th><th>Version</th></tr></thead><tbody>"
                + "".join(f"<tr><td>{esc(n)}</td><td>{esc(v)}</td></tr>" for n, v in b.plugins) + "</tbody></table>")
    raise TypeError(f"unknown report block {type(b).__name__}")
