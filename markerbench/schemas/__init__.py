"""JSON Schemas (draft 2020-12) of the documents markerbench writes: ``results.schema.json``
(results.json, ``markerbench-results/1``) and ``sweep.schema.json`` (sweep.json,
``markerbench-sweep/1``). Shipped as package data; markerbench itself checks what it reads
with :func:`markerbench.results.check_doc` and needs no schema library."""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

#: schema name -> file in this package
FILES = {"results": "results.schema.json", "sweep": "sweep.schema.json"}


def load(name: str = "results") -> dict[str, Any]:
    """The JSON Schema ``name`` ("results" or "sweep") as a dict."""
    if name not in FILES:
        raise KeyError(f"unknown schema {name!r}; known: {', '.join(FILES)}")
    return json.loads(resources.files(__name__).joinpath(FILES[name]).read_text(encoding="utf-8"))
