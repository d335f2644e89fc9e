"""Detector variants: a tuned instance runs beside the default one and gets its own row.

The ``detector`` column stays the registry name (DESIGN.md); ``variant`` says which
configuration ("default", or "tuned" for options from ``markerbench tune``), and
``display_name`` is what tables show (``harris (tuned)``). Cache files and error keys use
``row_key``: ``harris`` for the default variant, ``harris@tuned`` otherwise.
"""

from __future__ import annotations

from typing import Any, Mapping

DEFAULT = "default"
TUNED = "tuned"


def variant_of(det: Any) -> str:
    return str(getattr(det, "variant", None) or DEFAULT)


def result_key(detector: str, variant: str | None) -> str:
    return detector if not variant or variant == DEFAULT else f"{detector}@{variant}"


def row_key(row: Mapping[str, Any]) -> str:
    return result_key(str(row.get("detector")), row.get("variant"))


def display_name(detector: str, variant: str | None) -> str:
    return detector if not variant or variant == DEFAULT else f"{detector} ({variant})"


def variant_fields(det: Any) -> dict[str, Any]:
    """The row keys that say which variant of a detector a row is."""
    v = variant_of(det)
    out: dict[str, Any] = {"variant": v, "display_name": display_name(det.name, v)}
    if getattr(det, "tuned_options", None) is not None:
        out["tuned_options"] = dict(det.tuned_options)
    return out
