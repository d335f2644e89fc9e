"""The main job's robustness table: the same detectors under the conditions of real video.

The easy set is the one condition the paper's networks were trained on. This runs the
same detectors on a fixed, small set of ``synthetic-controlled`` points (blur, noise, low
contrast, strong perspective) and on ``synthetic-medium``, each a normal run folder under
``OUT/robustness/``, and summarises them: per condition the common-subset RMSE, F1 and
localisation-recall area of every row, and one sentence naming the best detector, by how
much (the paired bootstrap interval against the runner-up, on the samples both matched)
and whether it differs from the easy-set winner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from markerbench.io import atomic_write_json, atomic_write_text
from markerbench.running.variants import display_name


@dataclass(frozen=True)
class Condition:
    """One robustness point: a label, a dataset and its options."""

    label: str
    dataset: str
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def slug(self) -> str:
        parts = [self.dataset] + [f"{k}-{v:g}" if isinstance(v, float) else f"{k}-{v}" for k, v in self.options.items()]
        return "_".join(parts)


#: The fixed set the main job runs (small on purpose: a few minutes in all on two cores).
CONDITIONS: tuple[Condition, ...] = (
    Condition("blur σ 1 px", "synthetic-controlled", {"blur": 1.0}),
    Condition("blur σ 2 px", "synthetic-controlled", {"blur": 2.0}),
    Condition("noise σ 10", "synthetic-controlled", {"noise": 10.0}),
    Condition("noise σ 20", "synthetic-controlled", {"noise": 20.0}),
    Condition("contrast 0.3", "synthetic-controlled", {"contrast": 0.3}),
    Condition("perspective 60°", "synthetic-controlled", {"perspective": 60.0}),
    Condition("synthetic-medium", "synthetic-medium", {}),
)
#: Test samples per condition (half positives) and tune samples: 250 positives put a
#: detector's RMSE within about 5 % and still separate the rows the table ranks; the main
#: job's time goes into the 32,000-sample easy set instead.
DEFAULT_N = 500
DEFAULT_TUNE_N = 250
DEFAULT_BOOTSTRAP = 300


def run_robustness(detectors: Sequence[Any], out: str | Path, easy: Mapping[str, Any] | None = None,
                   n: int = DEFAULT_N, tune_n: int = DEFAULT_TUNE_N, threads: int | None = None,
                   bootstrap: int = DEFAULT_BOOTSTRAP, progress: bool | None = None,
                   conditions: Sequence[Condition] = CONDITIONS,
                   run: Callable[..., Any] | None = None) -> dict[str, Any]:
    """Run ``detectors`` at every condition; write ``OUT/robustness.{json,md}`` and return the summary.

    ``easy``: the easy-set results document, whose winner each sentence is compared with.
    """
    if run is None:
        from markerbench.api import run as run  # the API layer above; imported here to keep layers one-way
    out = Path(out)
    summary: dict[str, Any] = {"n": n, "tune_n": tune_n, "bootstrap": bootstrap, "conditions": []}
    easy_best = best_row(easy) if easy else None
    for cond in conditions:
        res = run(detectors=list(detectors), dataset=cond.dataset, dataset_options=dict(cond.options), n=n,
                  tune_n=tune_n, fps=False, threads=threads, bootstrap=bootstrap, progress=progress,
                  out=out / "robustness" / cond.slug, command=f"robustness: {cond.label}",
                  all_figures=False)  # the summary is what is read: the full figure set cost most of a point
        summary["conditions"].append(summarise(cond, res.doc, easy_best))
    summary["easy_best"] = easy_best
    atomic_write_json(out / "robustness.json", summary)
    atomic_write_text(out / "robustness.md", to_markdown(summary))
    return summary


def _name(row: Mapping[str, Any]) -> str:
    return display_name(str(row["detector"]), row.get("variant"))


def _candidates(doc: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [r for r in doc.get("results") or [] if r.get("status") == "ok" and not r.get("oracle")
            and not r.get("low_recall") and not r.get("constant_score") and (r.get("f1") or 0) > 0]


def best_row(doc: Mapping[str, Any]) -> str | None:
    """The fair row with the lowest common-subset RMSE (its own RMSE where none), low-recall rows excluded."""
    rows = _candidates(doc)
    key = "rmse_axis_common_px" if all(r.get("rmse_axis_common_px") is not None for r in rows) else "rmse_axis_px"
    rows = [r for r in rows if r.get(key) is not None]
    return _name(min(rows, key=lambda r: r[key])) if rows else None


def summarise(cond: Condition, doc: Mapping[str, Any], easy_best: str | None) -> dict[str, Any]:
    """The condition's rows (common RMSE, F1, loc AUC) and its one-sentence verdict."""
    rows = [{"detector": _name(r), "status": r.get("status"), "rmse_axis_px": r.get("rmse_axis_px"),
             "rmse_axis_common_px": r.get("rmse_axis_common_px"), "n_common": r.get("n_common"),
             "f1": r.get("f1"), "recall": r.get("recall"), "loc_auc": r.get("loc_auc"),
             "efficiency": r.get("efficiency"), "low_recall": bool(r.get("low_recall")),
             "oracle": bool(r.get("oracle"))}
            for r in doc.get("results") or []]
    cov = next(iter((doc.get("coverage") or {}).get("datasets") or []), {})
    entry = {"label": cond.label, "dataset": cond.dataset, "options": dict(cond.options), "rows": rows,
             "crlb_axis_px": cov.get("crlb_axis_px"), "n_common": cov.get("n_common")}
    entry["sentence"] = sentence(cond.label, doc, easy_best)
    return entry


def sentence(label: str, doc: Mapping[str, Any], easy_best: str | None) -> str:
    """'At blur σ 2 px, X is most accurate (0.023 px on the 812 common positives), 0.21 px below Y [CI]; ...'."""
    rows = sorted((r for r in _candidates(doc) if r.get("rmse_axis_common_px") is not None),
                  key=lambda r: r["rmse_axis_common_px"])
    if not rows:
        return f"At {label}, no fair detector matched enough markers to compare."
    best = rows[0]
    text = (f"At {label}, {_name(best)} is the most accurate ({best['rmse_axis_common_px']:.4f} px per axis on "
            f"the {best.get('n_common') or 0:,} positives every fair row matched; F1 {best.get('f1') or 0:.3f})")
    if len(rows) > 1:
        second = rows[1]
        cmp_ = _pair(doc, _name(best), _name(second))
        if cmp_ is not None:
            # The pair's own comparison, on the samples both matched: rmse_px (Euclidean) -> per axis.
            sign = 1.0 if cmp_["a"] == _name(best) else -1.0  # delta and ci are A - B
            gap = -sign * cmp_["delta"] / math.sqrt(2)
            lo, hi = sorted(-sign * x / math.sqrt(2) for x in cmp_["ci"])
            verdict = "a real difference" if cmp_.get("winner") else "inside the noise"
            # On the pair's own samples the order can flip (the common subset is smaller): say which way.
            way = "lower" if gap >= 0 else "higher"
            text += (f"; against {_name(second)} on the {cmp_.get('n_both', 0):,} samples both matched it is "
                     f"{_px(abs(gap))} px per axis {way} (95 % CI of the lead {_px(lo)} to {_px(hi)} px, {verdict})")
        else:
            gap = second["rmse_axis_common_px"] - best["rmse_axis_common_px"]
            text += f", {_px(gap)} px below {_name(second)} on the common positives"
    if easy_best:
        text += ("; the same winner as on the easy set" if _name(best) == easy_best
                 else f"; the easy-set winner was {easy_best}")
    return text + "."


def _px(x: float) -> str:
    """A pixel difference with four decimals, or two significant digits when smaller than 0.001 px
    (two saddle fits that converge to the same point differ by 1e-6 px, not by "0.0000")."""
    return f"{x:.4f}" if x == 0 or abs(x) >= 1e-3 else f"{x:.1e}"


def _pair(doc: Mapping[str, Any], a: str, b: str) -> Mapping[str, Any] | None:
    for c in doc.get("comparisons") or []:
        if c.get("metric") == "rmse_px" and {c.get("a"), c.get("b")} == {a, b}:
            return c
    return None


def to_markdown(summary: Mapping[str, Any]) -> str:
    """The robustness table: one row per detector, per condition common RMSE / F1 / loc AUC; then the sentences."""
    conds = summary.get("conditions") or []
    names: list[str] = []
    for c in conds:
        for r in c["rows"]:
            if r["detector"] not in names:
                names.append(r["detector"])
    head = "| detector | " + " | ".join(c["label"] for c in conds) + " |"
    lines = ["# Robustness", "",
             f"Each condition: {summary.get('n')} test samples (half positives), thresholds chosen on "
             f"{summary.get('tune_n')} tune samples of the same condition. Cell: rmse_axis over the positives every "
             "fair row matched (px) / F1 / localisation-recall area; `*` low recall (never the best on error).", "",
             head, "|---|" + "---:|" * len(conds)]
    for name in names:
        cells = []
        for c in conds:
            r = next((x for x in c["rows"] if x["detector"] == name), None)
            cells.append(_cell(r))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Efficiency: the Cramér–Rao bound over the RMSE on the same samples (1 = at the physical limit).", "",
              head, "|---|" + "---:|" * len(conds)]
    for name in names:
        cells = []
        for c in conds:
            r = next((x for x in c["rows"] if x["detector"] == name), None)
            e = None if r is None else r.get("efficiency")
            cells.append("—" if e is None else f"{e:.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "| condition | Cramér–Rao bound px | positives in common |", "|---|---:|---:|"]
    for c in conds:
        b = c.get("crlb_axis_px")
        lines.append(f"| {c['label']} | {'—' if b is None else f'{b:.4f}'} | {c.get('n_common') or 0:,} |")
    lines += [""] + [f"- {c['sentence']}" for c in conds] + [""]
    return "\n".join(lines)


def _cell(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "—"
    if r["status"] != "ok":
        return "failed"

    def f(x: Any, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    mark = "*" if r.get("low_recall") else ""
    oracle = " (oracle)" if r.get("oracle") else ""
    return f"{f(r.get('rmse_axis_common_px'), '.4f')}{mark} / {f(r.get('f1'), '.3f')} / {f(r.get('loc_auc'), '.3f')}{oracle}"
