"""report.md: the report's sections (sections.py) drawn as Markdown."""

from __future__ import annotations

import re
from typing import Any, Mapping, Sequence

from markerbench.reporting import fmt, summary
from markerbench.reporting.plots import Plot
from markerbench.reporting.sections import Block, Bullets, Collapsed, Fenced, Figure, Items, Para, PluginTable, sections
from markerbench.reporting.tables import Table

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
    """report.md: the title, then every section of ``sections.sections`` drawn as Markdown."""
    parts = [f"# {escape(summary.title(results))}\n"]
    for sec in sections(results, plots, analysis):
        parts.append(f"{'#' * sec.level} {escape(sec.title)}\n")
        parts += [_block(b) for b in sec.blocks]
    return "\n".join(parts)


def _block(b: Block) -> str:
    if isinstance(b, Table):
        return table(b)
    if isinstance(b, Para):
        return escape_prose(b.text) + "\n"
    if isinstance(b, Bullets):
        return "\n".join(f"- {escape_prose(n)}" for n in b.items) + "\n"
    if isinstance(b, Items):
        return _items(b.items)
    if isinstance(b, Fenced):
        return f"**{escape(b.label)}**\n\n" + _fenced(b.text)
    if isinstance(b, Figure):
        p = b.plot
        return "\n".join([f"### {escape(p.title)}\n", f"![{escape(p.title)}]({p.filename})\n",
                          escape(p.caption) + "\n", *(escape(n) + "\n" for n in p.notes)])
    if isinstance(b, Collapsed):
        # GitHub-flavoured Markdown renders <details>; other viewers show its content as it is.
        inner = "\n".join(_block(x) for x in b.blocks)
        return f"<details><summary>{escape(b.summary)}</summary>\n\n{inner}\n</details>\n"
    if isinstance(b, PluginTable):
        return "| Plugin | Version |\n|---|---|\n" + "".join(f"| {escape(n)} | {escape(v)} |\n" for n, v in b.plugins)
    raise TypeError(f"unknown report block {type(b).__name__}")
