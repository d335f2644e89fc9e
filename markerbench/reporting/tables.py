"""The report's tables, built from a results dict (the content of results.json).

``results_frame`` gives the raw rows for ``results.csv``; ``table_i``, ``extended_table``
and ``detectors_table`` give formatted tables that the Markdown and HTML renderers draw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from markerbench.reporting import fmt
from markerbench.reporting.paper import paper_row

from markerbench.results import DESIGN_COLUMNS, results_frame, write_results_csv  # noqa: F401 - re-exported

ORACLE_MARK = "†oracle"
POSITION_ONLY_MARK = "‡position-only"
ORACLE_NOTE = (
    f"{ORACLE_MARK}: seeded with the rounded true position (the paper's protocol) — "
    "not a fair detector; left out when choosing the best values."
)
POSITION_ONLY_NOTE = (
    f"{POSITION_ONLY_MARK}: the detector gives a constant score (position only), so F1, "
    "accuracy, precision, recall and the threshold are not meaningful; shown in parentheses "
    "and left out when choosing the best values."
)
LOW_RECALL_NOTE = ("Not marked best on an error metric: {rows} (recall far below the best recall here, so "
                   "their errors are over the markers they found; compare rmse_axis_common_px).")
BEST_NOTE = "Bold: the best value in its column among the ok rows that are not oracles."
FPS_NOTE = (
    "FPS: the higher of fps_single (one `detect` call per image) and fps_batch "
    "(`detect_batch`), as the paper timed classical detectors by single calls and its CNNs "
    "in batches."
)


@dataclass
class Cell:
    text: str
    bold: bool = False


@dataclass
class Table:
    """A formatted table: header, alignment ("l"/"r") and CSS class per column, rows of cells."""

    columns: list[str]
    align: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    row_classes: list[list[str]] = field(default_factory=list)
    col_classes: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_frame(self) -> pd.DataFrame:
        """The cell texts as a DataFrame (bold dropped)."""
        return pd.DataFrame([[c.text for c in row] for row in self.rows], columns=self.columns)


# ----------------------------------------------------------------------------- raw rows


def result_rows(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    return [dict(r) for r in (results.get("results") or []) if isinstance(r, Mapping)]


# ----------------------------------------------------------------------------- helpers


def is_ok(row: Mapping[str, Any]) -> bool:
    return row.get("status") == "ok"


def multi_dataset(rows: Sequence[Mapping[str, Any]]) -> bool:
    return len({(r.get("dataset"), r.get("split")) for r in rows}) > 1


def dataset_label(row: Mapping[str, Any]) -> str:
    split = row.get("split")
    return f"{row.get('dataset')}" + (f" ({split})" if split else "")


def detector_label(row: Mapping[str, Any]) -> str:
    """The detector's name (with its variant: ``harris (tuned)``) and flags (oracle, position-only)."""
    label = str(row.get("display_name") or row.get("detector"))
    if row.get("oracle"):
        label += f" {ORACLE_MARK}"
    if row.get("constant_score"):
        label += f" {POSITION_ONLY_MARK}"
    return label


def row_classes(row: Mapping[str, Any]) -> list[str]:
    classes = []
    if not is_ok(row):
        classes.append("failed")
    if row.get("oracle"):
        classes.append("oracle")
    if row.get("constant_score"):
        classes.append("position-only")
    return classes


def best_fps(row: Mapping[str, Any]) -> float | None:
    values = [v for v in (fmt.number(row.get("fps_single")), fmt.number(row.get("fps_batch"))) if v is not None]
    return max(values) if values else None


@dataclass(frozen=True)
class Column:
    """A table column: header, how to get and format the value, and which way is better."""

    header: str
    get: Callable[[Mapping[str, Any]], Any]
    format: Callable[[Any], str]
    better: str | None = None  # "lower", "higher" or None (never bold)
    decision: bool = False  # meaningless for position-only (constant score) detectors
    keep: bool = False  # shown on failed rows too (otherwise "failed" / a dash)
    css: str = ""
    align: str = "r"
    error: bool = False  # an error metric: a row with far lower recall than the best never wins it


def _build(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column], notes: list[str]) -> Table:
    multi = multi_dataset(rows)
    head = [Column("Detector", detector_label, str)]
    if multi:
        head.append(Column("Dataset", dataset_label, str))
    cols = head + list(columns)
    table = Table(
        columns=[c.header for c in cols],
        align=["l"] * len(head) + [c.align for c in columns],
        col_classes=[c.css for c in cols],
    )
    best = _best_texts(rows, cols)
    for row in rows:
        cells = []
        failed_shown = False
        for j, col in enumerate(cols):
            if j < len(head):
                cells.append(Cell(col.format(col.get(row))))
                continue
            if not is_ok(row) and not col.keep:
                cells.append(Cell(fmt.DASH if failed_shown else "failed"))
                failed_shown = True
                continue
            text = col.format(col.get(row))
            if col.decision and row.get("constant_score") and text != fmt.DASH:
                text = f"({text})"
            bold = _candidate(row, col) and best.get((dataset_label(row), j)) == text and text != fmt.DASH
            cells.append(Cell(text, bold))
        table.rows.append(cells)
        table.row_classes.append(row_classes(row))
    if any(r.get("oracle") for r in rows):
        notes.append(ORACLE_NOTE)
    low = [detector_label(r) for r in rows if r.get("low_recall") and is_ok(r)]
    if low and any(c.error for c in columns):
        notes.append(LOW_RECALL_NOTE.format(rows=", ".join(low)))
    if any(r.get("constant_score") for r in rows):
        notes.append(POSITION_ONLY_NOTE)
    table.notes = notes
    return table


def _candidate(row: Mapping[str, Any], col: Column) -> bool:
    """Whether ``row`` competes for the best value in ``col``."""
    if col.better is None or not is_ok(row) or row.get("oracle"):
        return False
    if col.error and row.get("low_recall"):
        return False  # its errors are over the few markers it found (scoring/coverage.py)
    return not (col.decision and row.get("constant_score"))


def _best_texts(rows: Sequence[Mapping[str, Any]], cols: Sequence[Column]) -> dict[tuple[str, int], str]:
    """(dataset, column index) -> the formatted best value; only where 2+ rows compete."""
    best: dict[tuple[str, int], str] = {}
    for j, col in enumerate(cols):
        groups: dict[str, list[float]] = {}
        for row in rows:
            x = fmt.number(col.get(row))
            if x is not None and _candidate(row, col):
                groups.setdefault(dataset_label(row), []).append(x)
        for ds, values in groups.items():
            if len(values) >= 2:
                best[(ds, j)] = col.format(min(values) if col.better == "lower" else max(values))
    return best


def _paper(attr: str, formatter: Callable[[float], str]) -> Callable[[Mapping[str, Any]], str]:
    def get(row: Mapping[str, Any]) -> str:
        p = paper_row(row.get("paper_row"))
        return fmt.DASH if p is None else formatter(getattr(p, attr))

    return get


def _get(key: str) -> Callable[[Mapping[str, Any]], Any]:
    return lambda row: row.get(key)


# ----------------------------------------------------------------------------- tables


def table_i(results: Mapping[str, Any]) -> Table:
    """The paper's Table I layout, with the paper's values beside ours for mapped detectors."""
    same = str
    columns = [
        Column("RMSE px (per-axis)", _get("rmse_axis_px"), fmt.rmse, "lower", error=True),
        Column("RMSE (paper)", _paper("rmse_axis_px", fmt.paper), same, keep=True, css="paper"),
        Column("F1", _get("f1"), fmt.ratio, "higher", decision=True),
        Column("F1 (paper)", _paper("f1", fmt.paper), same, keep=True, css="paper"),
        Column("Acc", _get("accuracy"), fmt.ratio, "higher", decision=True),
        Column("Acc (paper)", _paper("accuracy", fmt.paper), same, keep=True, css="paper"),
        Column("FPS", best_fps, fmt.fps, "higher"),
        Column("FPS (paper)", _paper("fps", fmt.paper_fps), same, keep=True, css="paper"),
    ]
    return _build(result_rows(results), columns, [BEST_NOTE, FPS_NOTE])


def is_frame_run(results: Mapping[str, Any]) -> bool:
    """Whether the run evaluated a frame-mode dataset (whole images, many markers)."""
    return any(d.get("mode") == "frame" for d in results.get("datasets") or []) or any(
        r.get("mode") == "frame" for r in result_rows(results))


def frame_table(results: Mapping[str, Any]) -> Table:
    """Frame mode: AP over all thresholds, P/R/F1 at the tuned threshold, RMSE, frames/s."""
    columns = [
        Column("Frames (points)", lambda r: (r.get("n_samples"), r.get("n_positive")), _n_pos, keep=True),
        Column("AP", _get("ap"), fmt.ratio, "higher"),
        Column("F1", _get("f1"), fmt.ratio, "higher"),
        Column("Precision", _get("precision"), fmt.ratio, "higher"),
        Column("Recall", _get("recall"), fmt.ratio, "higher"),
        Column("RMSE px (per-axis)", _get("rmse_axis_px"), fmt.rmse, "lower", error=True),
        Column("Median px", _get("median_err_px"), fmt.rmse, "lower", error=True),
        Column("Threshold", _get("threshold"), fmt.threshold),
        Column("Frames/s", best_fps, fmt.fps, "higher"),
        Column("Frame size", _get("frame_size"), fmt.text, keep=True),
        Column("By id", lambda r: "yes" if r.get("matched_by_id") else "no", str, keep=True, align="l"),
    ]
    if len({r.get("targets") for r in result_rows(results)}) > 1:  # e.g. chessboard vs ArUco corners
        columns.insert(0, Column("Truth", lambda r: r.get("targets") or fmt.DASH, str, keep=True, align="l"))
    return _build(result_rows(results), columns, [BEST_NOTE, FRAME_NOTE])


FRAME_NOTE = ("Frame mode: detections greedily matched to true points by descending score within the radius "
              "(by id where both sides carry ids); P/R/F1 and RMSE at the threshold chosen on the tune split; "
              "AP is the area under the precision envelope over all thresholds on the test split; Frames/s "
              "is the higher of single-call and batched throughput at the frame size shown.")


def extended_table(results: Mapping[str, Any]) -> Table:
    """Every metric, with timing spread and status (failed rows carry their message)."""
    columns = [
        Column("n (pos.)", lambda r: (r.get("n_samples"), r.get("n_positive")), _n_pos, keep=True),
        Column("RMSE px (Euclid.)", _get("rmse_px"), fmt.rmse, "lower", error=True),
        Column("Median px", _get("median_err_px"), fmt.rmse, "lower", error=True),
        Column("P95 px", _get("p95_err_px"), fmt.rmse, "lower", error=True),
        Column("Precision", _get("precision"), fmt.ratio, "higher", decision=True),
        Column("Recall", _get("recall"), fmt.ratio, "higher", decision=True),
        Column("Threshold", _get("threshold"), fmt.threshold, decision=True),
        Column("FPS single", lambda r: r, lambda r: fmt.fps_iqr(r.get("fps_single"), r.get("fps_single_iqr")),
               keep=True),
        Column("FPS batch", lambda r: r,
               lambda r: fmt.fps_iqr(r.get("fps_batch"), r.get("fps_batch_iqr"), r.get("batch_size")), keep=True),
        Column("Threads", _get("threads"), fmt.integer, keep=True),
        Column("Status", lambda r: r, _status, keep=True, align="l"),
    ]
    if any(r.get("gflops_effective") for r in result_rows(results)):
        columns.insert(-2, Column("GFLOP/s (peak)", lambda r: r, _gflops, keep=True))
    bases = sorted({str(r["fps_ratio_baseline"]) for r in result_rows(results)
                    if r.get("fps_batch_ratio") is not None and r.get("fps_ratio_baseline")})
    if bases:
        columns.insert(-2, Column("× baseline (batch)", lambda r: r, _paired_ratio, keep=True))
    table = _build(result_rows(results), columns, [BEST_NOTE])
    if bases:
        table.notes.append(f"× baseline (batch): fps_batch over {' / '.join(bases)}'s, the median over interleaved "
                           "timing rounds of the ratio within each round (a load burst moves both alike).")
    if any(r.get("gflops_effective") for r in result_rows(results)):
        table.notes.append(gflops_note(result_rows(results)))
    # The FPS columns format the whole row, so bold them by hand.
    _bold_fps(table, result_rows(results))
    return table


def _paired_ratio(row: Mapping[str, Any]) -> str:
    x = fmt.number(row.get("fps_batch_ratio"))
    return fmt.DASH if x is None else f"{x:.2f}× {row.get('fps_ratio_baseline')}"


def _bold_fps(table: Table, rows: Sequence[Mapping[str, Any]]) -> None:
    for key, header in (("fps_single", "FPS single"), ("fps_batch", "FPS batch")):
        j = table.columns.index(header)
        groups: dict[str, list[float]] = {}
        for row in rows:
            x = fmt.number(row.get(key))
            if x is not None and is_ok(row) and not row.get("oracle"):
                groups.setdefault(dataset_label(row), []).append(x)
        for i, row in enumerate(rows):
            values = groups.get(dataset_label(row), [])
            x = fmt.number(row.get(key))
            if (len(values) >= 2 and x is not None and is_ok(row) and not row.get("oracle")
                    and fmt.fps(x) == fmt.fps(max(values))):
                table.rows[i][j].bold = True


def gflops_note(rows: Sequence[Mapping[str, Any]]) -> str:
    """How the GFLOP/s column was made, with the peak its shares are of."""
    head = "GFLOP/s (peak): 2 x the network's multiply-adds per image x the best FPS"
    measured = [r for r in rows if fmt.number(r.get("peak_gflops")) and r.get("peak_how")]
    if measured:
        peaks = sorted({f"{fmt.number(r['peak_gflops']):.0f}" for r in measured}, key=float)
        return (f"{head}, and its share of this machine's fp32 peak for the row's threads, "
                f"{measured[0]['peak_how']} ({' / '.join(peaks)} GFLOP/s here); networks only.")
    if any(r.get("peak_gflops_assumed") for r in rows):  # results written before the peak was measured
        return f"{head}, and its share of an assumed fp32 peak of 224 GFLOP/s for both cores; networks only."
    return f"{head}; networks only (the peak could not be measured)."


def _gflops(row: Mapping[str, Any]) -> str:
    g = fmt.number(row.get("gflops_effective"))
    if g is None:
        return fmt.DASH
    share = fmt.number(row.get("peak_fraction"))
    return f"{g:.1f}" if share is None else f"{g:.1f} ({100 * share:.0f} %)"


def _n_pos(value: tuple[Any, Any]) -> str:
    n, pos = value
    if fmt.number(n) is None:
        return fmt.DASH
    return f"{fmt.integer(n)} ({fmt.integer(pos)})"


STATUS_LIMIT = 80


def _status(row: Mapping[str, Any]) -> str:
    if is_ok(row):
        return "ok"
    status = str(row.get("status") or "failed")
    err = row.get("error")
    return f"{status}: {fmt.one_line(err, STATUS_LIMIT)}" if err else status


def detectors_table(results: Mapping[str, Any]) -> Table:
    """Which plugin provided each detector, with its options and description."""
    columns = [
        Column("Plugin", lambda r: r, _plugin, keep=True),
        Column("Options", _get("options"), lambda v: fmt.compact_json(v) if v else fmt.DASH, keep=True, css="code"),
        Column("Description", _get("description"), lambda v: fmt.one_line(v) if v else fmt.DASH, keep=True),
    ]
    seen, rows = set(), []
    for row in result_rows(results):
        key = (row.get("detector"), fmt.compact_json(row.get("options") or {}))
        if key not in seen:
            seen.add(key)
            rows.append({**row, "dataset": None, "split": None, "status": "ok"})
    table = _build(rows, columns, [])
    for cells in table.rows:
        for c in cells:
            c.bold = False
    table.align = ["l"] * len(table.columns)
    return table


def _plugin(row: Mapping[str, Any]) -> str:
    name, version = row.get("plugin"), row.get("plugin_version")
    if not name:
        return fmt.DASH
    return f"{name} {version}" if version else str(name)


def failures(results: Mapping[str, Any]) -> list[tuple[str, str]]:
    """(label, full error message) of every failed row."""
    out = []
    for row in result_rows(results):
        if not is_ok(row):
            out.append((f"{detector_label(row)} on {dataset_label(row)}", str(row.get("error") or "(no message)")))
    return out


COVERAGE_NOTE = ("Common: rmse_axis over the positives every ok, non-oracle row matched (n common), the same "
                 "samples for every row. Loc. AUC: area under the localisation-recall curve (share of all true "
                 "markers matched within t px, t log-spaced 0.001..4 px), 1 = every marker found exactly. "
                 "Bias: mean signed error (prediction minus truth). Efficiency: the Cramér–Rao bound over the "
                 "row's rmse_axis on the same samples (1 = at the physical limit), where the dataset's renderer "
                 "and noise model are known.")


def coverage_table(results: Mapping[str, Any]) -> Table:
    """Common-subset RMSE, localisation-recall area, bias, efficiency and warnings per row."""
    columns = [
        Column("RMSE px (per-axis)", _get("rmse_axis_px"), fmt.rmse, "lower", error=True),
        Column("Recall", _get("recall"), fmt.ratio, "higher"),
        Column("Common px", _get("rmse_axis_common_px"), fmt.rmse, "lower"),
        Column("n common", _get("n_common"), fmt.integer),
        Column("Loc. AUC", _get("loc_auc"), fmt.ratio, "higher"),
        Column("Bias x px", _get("bias_x_px"), _signed),
        Column("Bias y px", _get("bias_y_px"), _signed),
        Column("Bound px", _get("crlb_axis_px"), fmt.rmse),
        Column("Efficiency", _get("efficiency"), fmt.ratio, "higher"),
        Column("Warnings", lambda r: "; ".join(r.get("warnings") or []) or fmt.DASH, str, keep=True, align="l"),
    ]
    return _build(result_rows(results), columns, [BEST_NOTE, COVERAGE_NOTE])


def _signed(x: Any) -> str:
    v = fmt.number(x)
    return fmt.DASH if v is None else f"{v + 0.0:+.4f}"


def has_coverage(results: Mapping[str, Any]) -> bool:
    return any(r.get("loc_auc") is not None or r.get("rmse_axis_common_px") is not None
               for r in result_rows(results))


def metric_definitions() -> Table:
    """The metric table (scoring/table.py) as a report table."""
    from markerbench.scoring import table as metric_table

    t = Table(columns=["Metric", "Unit", "Better", "Modes", "Definition"], align=["l"] * 5,
              col_classes=["code", "", "", "", ""])
    for row in metric_table.rows_for_docs():
        t.rows.append([Cell(v) for v in row])
        t.row_classes.append([])
    return t
