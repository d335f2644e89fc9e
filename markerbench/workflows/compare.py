"""Comparing two runs: per detector and dataset the delta of every metric, and the gate.

Pure functions over two results dicts (the content of results.json); nothing here runs a
detector or reads a file. The gate (``Comparison.regressions``) fails when, for a row
present in both runs:

* accuracy regresses past a tolerance: ``rmse_px`` up by more than ``rmse_rel`` of the
  base value (relative), or ``f1`` down by more than ``f1_abs`` (absolute);
* throughput regresses: the ratio ``fps(detector) / fps(baseline detector)`` *within one
  run* falls by more than ``fps_rel`` of the base run's ratio (``fps_keys``: fps_batch,
  the rate whose ratio ``markerbench run`` reports). Absolute FPS is never compared:
  machines differ and drift, and a baseline measured in the same run cancels that out.
  The baseline's own ratio is 1 by definition;
* a row that is ok in BASE failed in NEW, or is missing from NEW (``allow_missing``
  turns missing rows into warnings).

Rows only in NEW (a new detector or dataset, e.g. the CNN rows) are listed, never a
regression. Oracle rows are compared and gated like the others, and flagged. Runs whose
environments differ (python, numpy, opencv, onnxruntime, torch, cpu, threads, plugin
versions) or whose configurations differ (dataset versions, seeds, n) get a warning
naming each difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from markerbench.scoring import table

#: Every numeric metric whose delta is shown: the metric table's compared metrics, the threshold and FPS.
METRICS = (*table.compared(), "threshold", "fps_single", "fps_batch")
FPS_KEYS = ("fps_single", "fps_batch")
#: The throughput the gate compares by default: the one run's table gives as "x base".
GATED_FPS_KEYS = ("fps_batch",)
ENV_KEYS = ("markerbench", "python", "numpy", "opencv", "onnxruntime", "torch", "cpu", "cpu_count", "threads")
CONFIG_KEYS = ("n", "tune_n", "seed", "radius_px", "split", "timing_n", "repeats")


@dataclass(frozen=True)
class Tolerances:
    """The gate's tolerances (``markerbench compare`` options of the same names)."""

    rmse_rel: float = 0.10  # rmse_px may grow by 10 % of the base value
    f1_abs: float = 0.01  # f1 may drop by 0.01
    fps_rel: float = 0.30  # fps / fps(baseline) may drop by 30 % of the base ratio
    #: None: BASE's declared default baseline (a row flagged default_baseline), else its first detector
    baseline_detector: str | None = None
    fps_keys: tuple[str, ...] = GATED_FPS_KEYS  # FPS_KEYS: also gate fps_single
    allow_missing: bool = False


@dataclass
class RowComparison:
    detector: str
    dataset: str
    split: str
    oracle: bool
    base_status: str | None
    new_status: str | None
    #: metric -> (base, new, new - base); None where either side has no value.
    deltas: dict[str, tuple[Any, Any, Any]] = field(default_factory=dict)
    #: fps key -> (base ratio, new ratio, new/base - 1).
    fps_ratios: dict[str, tuple[Any, Any, Any]] = field(default_factory=dict)
    regressions: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def key(self) -> str:
        return f"{self.detector} on {self.dataset} ({self.split})"


@dataclass
class Comparison:
    rows: list[RowComparison]
    warnings: list[str]
    added: list[str]
    missing: list[str]
    tolerances: Tolerances

    @property
    def regressions(self) -> list[str]:
        out = [f"{r.key}: {msg}" for r in self.rows for msg in r.regressions]
        if not self.tolerances.allow_missing:
            out += [f"{k}: in BASE but missing from NEW" for k in self.missing]
        return out

    @property
    def ok(self) -> bool:
        return not self.regressions

    @property
    def retimed(self) -> list[str]:
        """What ``--retime`` decided, per row (empty without it)."""
        return [f"{r.key}: {n}" for r in self.rows for n in r.notes if "re-timing" in n] + \
            [f"{r.key}: {m}" for r in self.rows for m in r.regressions if "re-timing" in m]

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "tolerances": self.tolerances.__dict__,
            "regressions": self.regressions,
            "warnings": self.warnings,
            "added": self.added,
            "missing": self.missing,
            "rows": [{"detector": r.detector, "dataset": r.dataset, "split": r.split, "oracle": r.oracle,
                      "base_status": r.base_status, "new_status": r.new_status,
                      "deltas": {k: list(v) for k, v in r.deltas.items()},
                      "fps_ratios": {k: list(v) for k, v in r.fps_ratios.items()},
                      "regressions": r.regressions, "notes": r.notes} for r in self.rows],
        }


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _key(row: Mapping[str, Any]) -> tuple[str, str, str]:
    """(detector, dataset, split); a non-default variant is ``detector@variant`` (e.g. harris@tuned)."""
    variant = row.get("variant")
    det = str(row.get("detector")) + (f"@{variant}" if variant and variant != "default" else "")
    return (det, str(row.get("dataset")), str(row.get("split", "test")))


def _label(key: tuple[str, str, str]) -> str:
    return f"{key[0]} on {key[1]} ({key[2]})"


def fps_ratios(doc: Mapping[str, Any], baseline: str) -> dict[tuple[str, str, str], dict[str, float | None]]:
    """Per row, fps / fps(baseline detector on the same dataset and split) in this run."""
    rows = [r for r in doc.get("results", []) if r.get("status") == "ok"]
    base = {(_key(r)[1], _key(r)[2]): r for r in rows if _key(r)[0] == baseline}
    out: dict[tuple[str, str, str], dict[str, float | None]] = {}
    for r in rows:
        b = base.get((_key(r)[1], _key(r)[2]))
        ratios: dict[str, float | None] = {}
        for k in FPS_KEYS:
            paired = _num(r.get(f"{k}_ratio")) if r.get("fps_ratio_baseline") == baseline else None
            num, den = _num(r.get(k)), _num(b.get(k)) if b else None
            # Prefer the ratio measured round by round (throughput.py); else the ratio of medians.
            ratios[k] = paired if paired is not None else (num / den if num is not None and den else None)
        out[_key(r)] = ratios
    return out


def environment_diff(base: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """'opencv 4.9.0 -> 5.1.0' for each environment key (and plugin version) that differs."""
    out = []
    for k in ENV_KEYS:
        if base.get(k) != new.get(k):
            out.append(f"{k} {base.get(k)!r} -> {new.get(k)!r}")
    bp = {p.get("name"): p.get("version") for p in base.get("plugins") or [] if isinstance(p, Mapping)}
    np_ = {p.get("name"): p.get("version") for p in new.get("plugins") or [] if isinstance(p, Mapping)}
    for name in sorted(set(bp) | set(np_)):
        if bp.get(name) != np_.get(name):
            out.append(f"plugin {name} {bp.get(name, 'absent')} -> {np_.get(name, 'absent')}")
    return out


def _datasets(doc: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    return {str(d.get("name")): d for d in doc.get("datasets") or [] if isinstance(d, Mapping)}


def config_diff(base: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Differences that make numbers incomparable: dataset versions/seeds/options, n, radius..."""
    out = []
    bc, nc = base.get("config") or {}, new.get("config") or {}
    for k in CONFIG_KEYS:
        if k in bc or k in nc:
            if bc.get(k) != nc.get(k):
                out.append(f"config {k} {bc.get(k)!r} -> {nc.get(k)!r}")
    bd, nd = _datasets(base), _datasets(new)
    for name in sorted(set(bd) & set(nd)):
        for k in ("version", "seed", "options"):
            if bd[name].get(k) != nd[name].get(k):
                out.append(f"dataset {name} {k} {bd[name].get(k)!r} -> {nd[name].get(k)!r}")
    return out


def declared_baseline(doc: Mapping[str, Any]) -> str | None:
    """The first row's detector that declares itself the default baseline, else the first detector."""
    rows = [r for r in doc.get("results") or [] if isinstance(r, Mapping)]
    for r in rows:
        if r.get("default_baseline"):
            return str(r["detector"])
    return str(rows[0]["detector"]) if rows else None


def compare(base: Mapping[str, Any], new: Mapping[str, Any], tol: Tolerances | None = None) -> Comparison:
    """Compare two results dicts; see the module docstring for the gate."""
    tol = tol or Tolerances()
    if tol.baseline_detector is None:
        tol = replace(tol, baseline_detector=declared_baseline(base))
    brows = {_key(r): r for r in base.get("results", [])}
    nrows = {_key(r): r for r in new.get("results", [])}
    bratio, nratio = fps_ratios(base, tol.baseline_detector), fps_ratios(new, tol.baseline_detector)
    warnings: list[str] = []
    env = environment_diff(base.get("environment") or {}, new.get("environment") or {})
    if env:
        warnings.append("environments differ: " + "; ".join(env))
    cfg = config_diff(base, new)
    if cfg:
        warnings.append("configurations differ (numbers may not be comparable): " + "; ".join(cfg))
    for name, doc in (("BASE", base), ("NEW", new)):
        datasets = {_key(r)[1:] for r in doc.get("results", [])}
        have = {_key(r)[1:] for r in doc.get("results", []) if r.get("detector") == tol.baseline_detector
                and r.get("status") == "ok"}
        for ds in sorted(datasets - have):
            warnings.append(f"{name}: no ok {tol.baseline_detector!r} row on {ds[0]} ({ds[1]}); throughput on it "
                            "is not gated (choose another with --baseline)")

    rows = []
    for key in [k for k in brows if k in nrows]:
        b, n = brows[key], nrows[key]
        rc = RowComparison(*key, oracle=bool(n.get("oracle") or b.get("oracle")),
                           base_status=b.get("status"), new_status=n.get("status"))
        for m in METRICS:
            bv, nv = _num(b.get(m)), _num(n.get(m))
            rc.deltas[m] = (bv, nv, nv - bv if bv is not None and nv is not None else None)
        if b.get("status") == "ok" and n.get("status") != "ok":
            rc.regressions.append(f"failed in NEW (ok in BASE): {n.get('error')}")
        elif b.get("status") != "ok" and n.get("status") != "ok":
            rc.notes.append("failed in both runs")
            warnings.append(f"{rc.key}: failed in both runs ({n.get('error')})")
        elif b.get("status") != "ok":
            rc.notes.append("fixed: failed in BASE, ok in NEW")
        else:
            _gate_accuracy(rc, tol)
            for k in tol.fps_keys:
                br, nr = (bratio.get(key) or {}).get(k), (nratio.get(key) or {}).get(k)
                rel = nr / br - 1 if br and nr is not None else None
                rc.fps_ratios[k] = (br, nr, rel)
                if rel is not None and rel < -tol.fps_rel and key[0] != tol.baseline_detector:
                    rc.regressions.append(f"{k} / {tol.baseline_detector} ratio {br:.3f} -> {nr:.3f} "
                                          f"({rel:+.1%}, tolerance -{tol.fps_rel:.0%})")
        if rc.oracle:
            rc.notes.append("oracle: seeded with the true position, not a fair detector")
        rows.append(rc)
    added = [_label(k) for k in nrows if k not in brows]
    missing = [_label(k) for k in brows if k not in nrows]
    if missing and tol.allow_missing:
        warnings.append("rows in BASE missing from NEW: " + ", ".join(missing))
    return Comparison(rows, warnings, added, missing, tol)


def confirm_fps(comparison: Comparison, retimed: Mapping[tuple[str, str, str], Mapping[str, Any]]) -> None:
    """Keep a throughput regression only if the re-timed ratio (``retime.py``) is past tolerance too.

    ``retimed`` maps row keys to fresh ``{fps_single, fps_batch}`` ratios to the baseline
    detector. Rows not in it keep their verdict. Each decision is written in the row's notes.
    """
    tol = comparison.tolerances
    for rc in comparison.rows:
        fresh = retimed.get((rc.detector, rc.dataset, rc.split))
        if fresh is None:
            continue
        kept = []
        for msg in rc.regressions:
            k = next((k for k in FPS_KEYS if msg.startswith(f"{k} / ")), None)
            if k is None:
                kept.append(msg)
                continue
            br = rc.fps_ratios.get(k, (None, None, None))[0]
            nr = _num(fresh.get(k))
            rel = nr / br - 1 if br and nr is not None else None
            if rel is None or rel < -tol.fps_rel:
                kept.append(msg + (f"; confirmed on re-timing: ratio {nr:.3f} ({rel:+.1%})" if rel is not None
                                   else "; re-timing gave no ratio"))
            else:
                rc.notes.append(f"{k} ratio not reproduced on re-timing: {nr:.3f} ({rel:+.1%} vs BASE), "
                                "the first figure was timing noise")
                rc.fps_ratios[k] = (br, nr, rel)
        rc.regressions = kept


def _gate_accuracy(rc: RowComparison, tol: Tolerances) -> None:
    b, n, _ = rc.deltas["rmse_px"]
    if b is not None and n is not None and n > b * (1 + tol.rmse_rel) + 1e-12:
        rc.regressions.append(f"rmse_px {b:.4f} -> {n:.4f} ({n / b - 1 if b else math.inf:+.1%}, "
                              f"tolerance +{tol.rmse_rel:.0%})")
    elif b is not None and n is None:
        rc.regressions.append("rmse_px lost (no true positive in NEW)")
    b, n, _ = rc.deltas["f1"]
    if b is not None and n is not None and n < b - tol.f1_abs - 1e-12:
        rc.regressions.append(f"f1 {b:.4f} -> {n:.4f} ({n - b:+.4f}, tolerance -{tol.f1_abs:g})")
    elif b is not None and n is None:
        rc.regressions.append("f1 lost in NEW")


def _f(v: Any, spec: str = ".4g") -> str:
    return "–" if v is None else format(v, spec)


def to_markdown(c: Comparison) -> str:
    """The comparison as Markdown (for a CI job summary)."""
    t = c.tolerances
    lines = ["# markerbench compare", "",
             f"**{'PASS' if c.ok else 'FAIL'}** — tolerances: rmse_px +{t.rmse_rel:.0%} (relative), "
             f"f1 −{t.f1_abs:g} (absolute), fps ratio to `{t.baseline_detector}` −{t.fps_rel:.0%} (relative).", ""]
    if c.regressions:
        lines += ["## Regressions", ""] + [f"- {r}" for r in c.regressions] + [""]
    if c.retimed:
        lines += ["## Re-timed (throughput regressions checked again)", ""] + [f"- {n}" for n in c.retimed] + [""]
    if c.warnings:
        lines += ["## Warnings", ""] + [f"- {w}" for w in c.warnings] + [""]
    if c.added:
        lines += ["## New rows (not in BASE; not a regression)", ""] + [f"- {a}" for a in c.added] + [""]
    lines += ["## Deltas (NEW − BASE)", "",
              "| detector | dataset | rmse_axis_px | Δ rmse % | f1 | Δ f1 | accuracy | Δ acc | "
              f"fps_batch/{t.baseline_detector} | Δ ratio % | status |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in c.rows:
        rm, f1, acc = r.deltas.get("rmse_axis_px"), r.deltas.get("f1"), r.deltas.get("accuracy")
        rel_rmse = rm[2] / rm[0] * 100 if rm and rm[2] is not None and rm[0] else None
        fr = r.fps_ratios.get("fps_batch", (None, None, None))
        status = "REGRESSION" if r.regressions else (r.new_status or "–")
        name = r.detector + (" †oracle" if r.oracle else "")
        lines.append(f"| {name} | {r.dataset} | {_f(rm[1] if rm else None)} | {_f(rel_rmse, '+.1f')} | "
                     f"{_f(f1[1] if f1 else None)} | {_f(f1[2] if f1 else None, '+.4f')} | "
                     f"{_f(acc[1] if acc else None)} | {_f(acc[2] if acc else None, '+.4f')} | "
                     f"{_f(fr[1], '.3f')} | {_f(None if fr[2] is None else fr[2] * 100, '+.1f')} | {status} |")
    lines.append("")
    return "\n".join(lines)


def to_text(c: Comparison) -> str:
    """A short plain-text summary for the terminal."""
    out = []
    for w in c.warnings:
        out.append(f"warning: {w}")
    for a in c.added:
        out.append(f"new row: {a}")
    t = c.tolerances
    out.append(f"{'detector':<28} {'dataset':<18} {'Δrmse%':>8} {'Δf1':>8} {'Δacc':>8} "
               f"{'Δfps_ratio%':>12}  status")
    for r in c.rows:
        rm, f1, acc = r.deltas["rmse_px"], r.deltas["f1"], r.deltas["accuracy"]
        rel = rm[2] / rm[0] * 100 if rm[2] is not None and rm[0] else None
        fr = r.fps_ratios.get("fps_batch", (None, None, None))[2]
        name = r.detector + (" (oracle)" if r.oracle else "")
        out.append(f"{name:<28} {r.dataset:<18} {_f(rel, '+.2f'):>8} {_f(f1[2], '+.4f'):>8} {_f(acc[2], '+.4f'):>8} "
                   f"{_f(None if fr is None else fr * 100, '+.1f'):>12}  "
                   f"{'REGRESSION' if r.regressions else r.new_status}")
    for note in c.retimed:
        out.append(f"re-timed: {note}")
    for reg in c.regressions:
        out.append(f"REGRESSION: {reg}")
    out.append(f"{'PASS' if c.ok else 'FAIL'}: {len(c.regressions)} regression(s) past tolerance "
               f"(rmse_px +{t.rmse_rel:.0%}, f1 -{t.f1_abs:g}, fps ratio to {t.baseline_detector} -{t.fps_rel:.0%})")
    return "\n".join(out)
