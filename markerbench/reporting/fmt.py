"""Number and text formatting shared by the Markdown and HTML reports."""

from __future__ import annotations

import json
import math
from typing import Any

DASH = "—"


def number(value: Any) -> float | None:
    """``value`` as a finite float, or None (null, NaN, inf, bool, text)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def rmse(value: Any) -> str:
    """Pixel errors: 3 decimals, 4 below 0.1."""
    x = number(value)
    if x is None:
        return DASH
    return f"{x:.4f}" if abs(x) < 0.1 else f"{x:.3f}"


def ratio(value: Any) -> str:
    """F1, accuracy, precision, recall: 3 decimals."""
    x = number(value)
    return DASH if x is None else f"{x:.3f}"


def fps(value: Any) -> str:
    """Throughput with thousands separators."""
    x = number(value)
    return DASH if x is None else f"{x:,.0f}"


def fps_iqr(value: Any, iqr: Any = None, batch_size: Any = None) -> str:
    """Throughput with its IQR (and batch size) when known."""
    text = fps(value)
    if text == DASH:
        return text
    extra = []
    if number(iqr) is not None:
        extra.append(f"IQR {fps(iqr)}")
    if number(batch_size) is not None:
        extra.append(f"B={int(number(batch_size))}")
    return f"{text} ({', '.join(extra)})" if extra else text


def threshold(value: Any) -> str:
    x = number(value)
    return DASH if x is None else "%.4g" % x


def integer(value: Any) -> str:
    x = number(value)
    return DASH if x is None else f"{int(round(x)):,}"


def paper(value: float) -> str:
    """A paper value with the digits the paper printed."""
    return f"{value:g}"


def paper_fps(value: float) -> str:
    return f"{value:,.0f}"


def text(value: Any) -> str:
    """Any value as one line of text (dicts and lists as compact JSON)."""
    if value is None:
        return DASH
    if isinstance(value, (dict, list, tuple)):
        return compact_json(value)
    return str(value)


def compact_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str, ensure_ascii=False)


def one_line(value: Any, limit: int | None = None) -> str:
    """Collapse whitespace to single spaces; cut to ``limit`` characters with an ellipsis."""
    s = " ".join(str(value).split())
    if limit is not None and len(s) > limit:
        s = s[: max(limit - 1, 0)] + "…"
    return s
