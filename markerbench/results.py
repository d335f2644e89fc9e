"""The results of a run: the results.json document, its table, and writing it out."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from markerbench.errors import UsageError
from markerbench.scoring import table
from markerbench.io import atomic_write_bytes, atomic_write_json, atomic_write_text

#: The results.json columns fixed by the design contract, metrics in the metric table's order.
DESIGN_COLUMNS = ("detector", "dataset", "split", *table.names(design=True), "threshold", "fps_single",
                  "fps_batch", "status", "error")
ERRORS_FILE = "errors.npz"
#: What presents a stored run folder (``fn(out_dir)``): the reporting package registers its report
#: writer here when it is imported, so storing never depends on presenting.
PRESENTERS: list[Callable[[Path], Any]] = []


def _clean(value: Any) -> Any:
    """JSON has no inf/NaN: they become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


class Results:
    """A run's results: ``doc`` is the results.json content; ``errors`` per row for plots."""

    def __init__(self, doc: dict[str, Any], errors: Mapping[str, np.ndarray] | None = None) -> None:
        self.doc = _clean(doc)
        self.errors = dict(errors or {})

    @property
    def rows(self) -> list[dict[str, Any]]:
        return self.doc["results"]

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] != "ok"]

    def to_pandas(self):  # -> pandas.DataFrame
        """One row per detector x dataset, the results.json columns first."""
        import pandas as pd

        df = pd.DataFrame(self.rows)
        first = [c for c in DESIGN_COLUMNS if c in df.columns]
        return df[first + [c for c in df.columns if c not in first]]

    def save(self, out: str | Path) -> Path:
        """Store the run: results.json, results.csv and errors.npz into ``out`` (nothing presented)."""
        out = Path(out)
        ensure_writable(out)
        atomic_write_json(out / "results.json", self.doc)
        write_results_csv(out / "results.csv", self.doc)
        buf = _npz_bytes({k: np.asarray(v, dtype=np.float64) for k, v in self.errors.items()})
        atomic_write_bytes(out / ERRORS_FILE, buf)
        return out

    def write(self, out: str | Path) -> Path:
        """Store the run (:meth:`save`), then present it: report.md, report.html and plots/ from the folder."""
        out = self.save(out)
        for present in PRESENTERS:
            present(out)
        return out

    @classmethod
    def load(cls, out: str | Path) -> "Results":
        out = Path(out)
        path = out / "results.json"
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise UsageError(f"{path}: no results.json here (is this a markerbench run folder?)") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{path}: not valid JSON ({exc})") from None
        errors: dict[str, np.ndarray] = {}
        if (out / ERRORS_FILE).exists():
            with np.load(out / ERRORS_FILE) as z:
                errors = {k: z[k] for k in z.files}
        return cls(doc, errors)


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def ensure_writable(out: Path) -> None:
    """Fail early, with one clear line, if ``out`` cannot be written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".markerbench-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"output folder {out} is not writable: {exc.strerror or exc}") from None


def results_frame(results: Mapping[str, Any]):  # -> pandas.DataFrame
    """One row per result with every results.json row key as a column.

    DESIGN columns come first, in DESIGN order, then the other keys in order of first
    appearance. Dicts and lists (``options``) become compact JSON strings.
    """
    import pandas as pd

    rows = [dict(r) for r in (results.get("results") or []) if isinstance(r, Mapping)]
    columns = list(DESIGN_COLUMNS)
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    flat = [{k: (_compact_json(v) if isinstance(v, (dict, list, tuple)) else v) for k, v in row.items()}
            for row in rows]
    frame = pd.DataFrame(flat, columns=columns)
    for col in columns:  # keep counts integral where some rows are null
        raw = [row[col] for row in rows if row.get(col) is not None]
        if raw and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in raw):
            frame[col] = pd.array([row.get(col) for row in rows], dtype="Int64")
    return frame


def write_results_csv(path: str | Path, results: Mapping[str, Any]) -> Path:
    """results.csv: :func:`results_frame` of ``results``, written atomically."""
    return atomic_write_text(path, results_frame(results).to_csv(index=False, lineterminator="\n"))


def _compact_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str, ensure_ascii=False)
