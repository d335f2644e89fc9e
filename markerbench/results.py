"""The results of a run: the results.json document, its table, and writing it out.

A run folder is written as a whole (:class:`markerbench.io.RunFolder`): results.json,
results.csv and errors.npz are stored into a staging folder, the presenters (the report
writer the reporting package registers) draw report.md, report.html and plots/ from what
was stored there, and only then is the folder swapped into place. Reading a folder
(:meth:`Results.load`) checks the document's schema and structure first, so damaged or
foreign input is one line naming the file and the problem.
"""

from __future__ import annotations

import html
import json
import math
import os
import uuid
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from markerbench.errors import UsageError
from markerbench.io import (RunFolder, atomic_write_bytes, atomic_write_json, atomic_write_text, resolve_out,
                            temp_beside)
from markerbench.running.variants import display_name
from markerbench.scoring import table

#: The results.json columns fixed by the design contract, metrics in the metric table's order.
DESIGN_COLUMNS = ("detector", "dataset", "split", *table.names(design=True), "threshold", "fps_single",
                  "fps_batch", "status", "error")
#: The ``schema`` of every results.json this version writes (JSON Schema: markerbench/schemas/).
SCHEMA = "markerbench-results/1"
#: The ``schema`` of sweep.json (``kind: "sweep"`` documents).
SWEEP_SCHEMA = "markerbench-sweep/1"
ERRORS_FILE = "errors.npz"
#: What a stored run folder holds that :meth:`Results.write` regenerates (everything else of the
#: same run, e.g. predictions/ and robustness/, is carried over when a run is re-presented).
REGENERATED = frozenset({"results.json", "results.csv", ERRORS_FILE, "analysis.npz", "report.md", "report.html",
                         "plots"})
#: What presents a stored run folder (``fn(out_dir)``): the reporting package registers its report
#: writer here when it is imported, so storing never depends on presenting.
PRESENTERS: list[Callable[[Path], Any]] = []
#: Row fields that are file-name parts of the folder's caches and plots.
NAME_FIELDS = ("detector", "dataset", "split")
_COUNT_FIELDS = ("n_samples", "n_positive", "n_tp", "n_fp", "n_fn", "n_tn")


def new_run_id() -> str:
    """A fresh run identity (32 hex digits): written into results.json and every cache of the run."""
    return uuid.uuid4().hex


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


def _name_of(row: Mapping[str, Any]) -> str:
    return display_name(str(row.get("detector")), row.get("variant"))


class Results:
    """A run's results: ``doc`` is the results.json content; ``errors`` per row for plots.

    ``doc["schema"]`` is set when missing (``markerbench-sweep/1`` for a sweep document,
    else ``markerbench-results/1``), first among the keys.
    """

    def __init__(self, doc: dict[str, Any], errors: Mapping[str, np.ndarray] | None = None) -> None:
        doc = _clean(doc)
        schema = doc.get("schema") or (SWEEP_SCHEMA if doc.get("kind") == "sweep" else SCHEMA)
        self.doc: dict[str, Any] = {"schema": schema, **doc}
        self.errors = dict(errors or {})

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The results rows (one per detector x dataset)."""
        return self.doc["results"]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows whose detector failed."""
        return [r for r in self.rows if r["status"] != "ok"]

    @property
    def run_id(self) -> str | None:
        """The run's identity (None for a document written before run ids)."""
        return self.doc.get("run_id")

    def best(self, metric: str = "rmse_axis_px") -> dict[str, Any] | None:
        """The ok, non-oracle, not low-recall row with the lowest ``metric`` (None if no row has it)."""
        rows = [r for r in self.rows if r.get("status") == "ok" and not r.get("oracle") and not r.get("low_recall")
                and isinstance(r.get(metric), (int, float))]
        return min(rows, key=lambda r: r[metric]) if rows else None

    def _summary(self) -> tuple[str, str, int, int]:
        config = self.doc.get("config") or {}
        names = [str(d.get("name")) for d in self.doc.get("datasets") or [] if isinstance(d, Mapping)]
        dataset = config.get("dataset") or ", ".join(dict.fromkeys(names)) or "?"
        n = config.get("n")
        ok = sum(1 for r in self.rows if r.get("status") == "ok")
        return str(dataset), f"{n:,}" if isinstance(n, int) else "?", ok, len(self.rows) - ok

    def __repr__(self) -> str:
        dataset, n, ok, failed = self._summary()
        best = self.best()
        tail = (f"best rmse_axis {_name_of(best)} {best['rmse_axis_px']:.4f} px" if best is not None
                else "no rmse_axis")
        return f"<Results {dataset} n={n}: {ok} ok, {failed} failed; {tail}>"

    def _repr_html_(self) -> str:
        """A compact table of the main columns (notebooks)."""
        dataset, n, ok, failed = self._summary()
        cols = [("rmse_axis_px", "rmse_axis px", "{:.4f}"), ("f1", "F1", "{:.4f}"), ("accuracy", "acc", "{:.4f}"),
                ("fps_single", "fps single", "{:,.0f}"), ("fps_batch", "fps batch", "{:,.0f}")]
        best = self.best()
        head = "".join(f"<th>{h}</th>" for h in ("detector", "dataset", "n", *(c[1] for c in cols), "status"))
        body = []
        for r in self.rows:
            cells = [_name_of(r) + (" †oracle" if r.get("oracle") else ""), str(r.get("dataset")),
                     f"{r['n_samples']:,}" if isinstance(r.get("n_samples"), int) else "–"]
            cells += [fmt.format(r[key]) if isinstance(r.get(key), (int, float)) else "–" for key, _, fmt in cols]
            cells.append(str(r.get("status")) if r.get("status") == "ok" else f"{r.get('status')}: {r.get('error')}")
            style = ' style="font-weight:bold"' if r is best else ""
            body.append(f"<tr{style}>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
        caption = html.escape(f"markerbench results: {dataset}, n={n}, {ok} ok, {failed} failed")
        return (f"<table><caption>{caption}</caption><thead><tr>{head}</tr></thead>"
                f"<tbody>{''.join(body)}</tbody></table>")

    def to_pandas(self):  # -> pandas.DataFrame
        """One row per detector x dataset, the results.json columns first.

        Intervals are numeric ``<metric>_lo`` / ``<metric>_hi`` columns where results.json
        has ``<metric>_ci`` pairs.
        """
        import pandas as pd

        rows = [_split_intervals(r) for r in self.rows]
        columns = _columns(rows)
        return pd.DataFrame(rows, columns=columns)

    def save(self, out: str | Path) -> Path:
        """Store the run into the folder ``out`` as it is: results.json, then results.csv and errors.npz.

        Nothing is presented and nothing is staged: :meth:`write` is the whole-folder write.
        A document without a run id gets a new one.
        """
        out = Path(out)
        ensure_writable(out)
        self.doc.setdefault("run_id", new_run_id())
        atomic_write_json(out / "results.json", self.doc)
        write_results_csv(out / "results.csv", self.doc)
        buf = _npz_bytes({k: np.asarray(v, dtype=np.float64) for k, v in self.errors.items()})
        atomic_write_bytes(out / ERRORS_FILE, buf)
        return out

    def write(self, out: str | Path) -> Path:
        """Write the run folder ``out`` as a whole: stored (:meth:`save`) and presented (report.md,
        report.html, plots/) in a staging folder, then swapped into place.

        When ``out`` already holds this same run (same run id), what it has besides the
        regenerated files (predictions/, robustness/ ...) is carried over; otherwise the
        folder is replaced entirely. A failure leaves ``out`` as it was.
        """
        self.doc.setdefault("run_id", new_run_id())
        with RunFolder(out, carry=lambda target: carried_entries(target, self.run_id)) as folder:
            self.save(folder.path)
            present(folder.path)
            return folder.commit()

    @classmethod
    def load(cls, out: str | Path, errors: bool = True) -> "Results":
        """Read a run folder's results.json (and errors.npz unless ``errors`` is False).

        Raises UsageError, one line naming the file, for a missing, damaged or foreign file.
        """
        out = Path(out)
        path = out / "results.json"
        doc = check_doc(read_json(path, "no results.json here (is this a markerbench run folder?)"), path)
        arrays: dict[str, np.ndarray] = {}
        if errors and (out / ERRORS_FILE).exists():
            arrays = _load_npz(out / ERRORS_FILE)
        return cls(doc, arrays)


def present(out: str | Path) -> None:
    """Run every presenter on the stored folder ``out``."""
    for fn in PRESENTERS:
        fn(Path(out))


def carried_entries(folder: Path, run_id: str | None) -> list[str]:
    """The entries of ``folder`` a rewrite of run ``run_id`` keeps: all but the regenerated ones,
    and only if ``folder`` holds that same run (so nothing of another run is ever carried)."""
    try:
        existing = json.loads((Path(folder) / "results.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if run_id is None or not isinstance(existing, dict) or existing.get("run_id") != run_id:
        return []
    return kept_entries(folder)


def kept_entries(folder: Path) -> list[str]:
    """The entries of a run folder that re-presenting it does not regenerate (predictions/, robustness/ ...)."""
    return [n for n in os.listdir(folder) if n not in REGENERATED and not n.startswith(".")]


def read_json(path: Path, missing: str = "missing") -> Any:
    """The JSON value in ``path``; UsageError naming the file if it is missing or not JSON."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"{path}: {missing}") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a folder, not a file") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a markerbench results file (not UTF-8 text)") from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise UsageError(f"{path}: not valid JSON (nested too deeply)") from None


def _number(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def plain_name(value: Any) -> bool:
    """A non-empty string usable as part of a file name: no path separator, NUL, control character, '.' or '..'."""
    return (isinstance(value, str) and value not in ("", ".", "..") and "/" not in value and "\\" not in value
            and not any(ord(c) < 32 for c in value))


def check_doc(doc: Any, path: Path | str = "results.json") -> dict[str, Any]:
    """Check that ``doc`` is a results document this version reads; returns it.

    Checked: the schema (a document without one predates schema versions and is read as
    version 1), the types of the top-level blocks, and per row the names (file-name parts
    that must stay inside the run folder), the status and the metric types. UsageError,
    one line naming ``path``, otherwise.
    """
    def bad(problem: str) -> UsageError:
        return UsageError(f"{path}: {problem}")

    if not isinstance(doc, dict):
        raise bad(f"not a markerbench results file (a JSON {type(doc).__name__ if doc is not None else 'null'}, "
                  "expected an object)")
    schema = doc.get("schema")
    if schema is None and "markerbench_version" not in doc:
        raise bad("not a markerbench results file (no schema and no markerbench_version)")
    if schema is not None and schema != SCHEMA:
        if isinstance(schema, str) and schema.startswith("markerbench-results/"):
            raise bad(f"results schema {schema!r} is not one this markerbench reads ({SCHEMA}); update markerbench")
        raise bad(f"not a markerbench results file (schema {schema!r}, expected {SCHEMA!r})")
    for key, kind in (("config", dict), ("environment", dict), ("protocol", dict), ("datasets", list),
                      ("comparisons", list), ("bootstrap", dict)):
        if key in doc and not isinstance(doc[key], kind):
            raise bad(f"{key!r} is a {type(doc[key]).__name__}, expected a JSON {'object' if kind is dict else 'array'}")
    if "run_id" in doc and not isinstance(doc["run_id"], str):
        raise bad("'run_id' is not a string")
    rows = doc.get("results")
    if not isinstance(rows, list):
        raise bad("no 'results' list")
    config = doc.get("config") or {}
    for key in ("n", "tune_n"):
        if config.get(key) is not None and (not isinstance(config[key], int) or isinstance(config[key], bool)):
            raise bad(f"config.{key} is {config[key]!r}, not a whole number")
    if not _number(config.get("radius_px")):
        raise bad(f"config.radius_px is {config['radius_px']!r}, not a number")
    for key in ("resamples", "seed"):
        value = (doc.get("bootstrap") or {}).get(key)
        if value is not None and (not isinstance(value, int) or isinstance(value, bool)):
            raise bad(f"bootstrap.{key} is {value!r}, not a whole number")
    numeric = [c for c in DESIGN_COLUMNS if c not in ("detector", "dataset", "split", "status", "error")]
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise bad(f"results[{i}] is not an object")
        for key in NAME_FIELDS:
            if not plain_name(row.get(key)):
                raise bad(f"results[{i}].{key} is {row.get(key)!r}: not a name (file names in the run folder are "
                          "made of it, and it must not lead out of the folder)")
        if row.get("variant") is not None and not plain_name(row["variant"]):
            raise bad(f"results[{i}].variant is {row['variant']!r}: not a name")
        if not isinstance(row.get("status"), str):
            raise bad(f"results[{i}].status is {row.get('status')!r}, expected 'ok' or 'failed'")
        for key in numeric:
            if not _number(row.get(key)):
                raise bad(f"results[{i}].{key} is {row[key]!r}, not a number")
        for key in _COUNT_FIELDS:
            if row.get(key) is not None and not isinstance(row[key], int):
                raise bad(f"results[{i}].{key} is {row[key]!r}, not a whole number")
        for key, value in row.items():
            if key.endswith("_ci") and value is not None and not (
                    isinstance(value, list) and len(value) == 2 and all(_number(v) for v in value)):
                raise bad(f"results[{i}].{key} is {value!r}, expected [lo, hi]")
    return doc


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, AttributeError) as exc:
        raise UsageError(f"{path}: damaged ({type(exc).__name__}: {exc})") from None


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def ensure_writable(out: Path) -> None:
    """Fail early, with one clear line, if ``out`` cannot be written (or is empty, the current folder
    or one above it: :func:`markerbench.io.resolve_out`)."""
    resolve_out(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fh, probe = temp_beside(out / ".markerbench-write-test")  # unique: concurrent probes never collide
        fh.close()
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"output folder {out} is not writable: {exc.strerror or exc}") from None


def _split_intervals(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` with each ``<metric>_ci`` pair replaced, in place, by ``<metric>_lo`` and ``<metric>_hi``."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if key.endswith("_ci") and (value is None or isinstance(value, (list, tuple))):
            lo, hi = (value if value is not None and len(value) == 2 else (None, None))
            base = key[: -len("_ci")]
            out[f"{base}_lo"] = np.nan if lo is None else float(lo)
            out[f"{base}_hi"] = np.nan if hi is None else float(hi)
        else:
            out[key] = value
    return out


def _columns(rows: list[Mapping[str, Any]]) -> list[str]:
    """DESIGN columns first, in DESIGN order, then the other keys in order of first appearance."""
    columns = list(DESIGN_COLUMNS)
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    return columns


def results_frame(results: Mapping[str, Any]):  # -> pandas.DataFrame
    """One row per result with every results.json row key as a column (what results.csv holds).

    DESIGN columns come first, in DESIGN order, then the other keys in order of first
    appearance. ``<metric>_ci`` pairs become numeric ``<metric>_lo`` / ``<metric>_hi``
    columns; other dicts and lists (``options``) become compact JSON strings.
    """
    import pandas as pd

    rows = [_split_intervals(r) for r in (results.get("results") or []) if isinstance(r, Mapping)]
    columns = _columns(rows)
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
