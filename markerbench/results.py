"""The results of a run: the results.json document, its table, and writing it out."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from markerbench.errors import UsageError
from markerbench.scoring import table
from markerbench.io import atomic_write_json, atomic_write_bytes

#: The results.json columns fixed by the design contract, metrics in the metric table's order.
DESIGN_COLUMNS = ("detector", "dataset", "split", *table.names(design=True), "threshold", "fps_single",
                  "fps_batch", "status", "error")
ERRORS_FILE = "errors.npz"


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

    def write(self, out: str | Path) -> Path:
        """Write results.json, results.csv, report.md, report.html and plots/ into ``out``."""
        from markerbench.reporting import write_reports

        out = Path(out)
        ensure_writable(out)
        write_reports(out, self.doc, self.errors)
        buf = _npz_bytes({k: np.asarray(v, dtype=np.float64) for k, v in self.errors.items()})
        atomic_write_bytes(out / ERRORS_FILE, buf)
        atomic_write_json(out / "results.json", self.doc)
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
