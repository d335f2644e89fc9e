"""Comparing two runs: per detector and dataset the delta of every metric, and the gate.

Pure functions over two results dicts (the content of results.json); nothing here runs a
detector or reads a file. The gate (``Comparison.regressions``) fails when, for a row
present in both runs:

* accuracy regresses past a tolerance: ``rmse_px`` up by more than ``rmse_rel`` of the
  base value (relative), or ``f1`` down by more than ``f1_abs`` (absolute). An rmse_px
  regression that rests on a few outliers (the worst 0.1 % of NEW's matches carry more
  than ``table.FRAGILE_MSE_SHARE`` of its squared error) still fails, and says so beside
  the 99 % trimmed RMSE of both runs;
* throughput regresses: the ratio ``fps(detector) / fps(baseline detector)`` *within one
  run* falls by more than ``fps_rel`` of the base run's ratio (``fps_keys``: fps_batch,
  the rate whose ratio ``markerbench run`` reports). Absolute FPS is never compared:
  machines differ and drift, and a baseline measured in the same run cancels that out.
  The baseline is the one BASE's rows were timed against (``default_baseline``), so the
  ratios compared are the run's own paired ones; the baseline's own ratio is 1 by
  definition. Rows whose throughput cannot be compared (no timing, no ok baseline row on
  the dataset, no rate) are counted in ``Comparison.throughput``, never skipped silently;
* a row that is ok in BASE failed in NEW.

Rows (and datasets) present in one run only are listed; with ``require_same_rows`` they
are regressions too. Oracle rows are compared and gated like the others, and flagged.

What changed between the runs is said once each: configuration differences (n, tune_n,
seeds, radius, split, dataset versions and options, the markerbench version, the versions
of the plugins whose rows are compared: ``Comparison.config_differences``, what
``--strict`` refuses), per-row detector options, and environment differences (python,
numpy, opencv, onnxruntime, torch, cpu, threads, other plugins), which are warnings only.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from markerbench.scoring import table

#: Every numeric metric whose delta is shown: the metric table's compared metrics, the threshold and FPS.
METRICS = (*table.compared(), "threshold", "fps_single", "fps_batch")


def compared_metrics() -> tuple[str, ...]:
    """The metrics whose deltas are shown, read from the table at call time (so a metric added later counts)."""
    return (*table.compared(), "threshold", "fps_single", "fps_batch")
FPS_KEYS = ("fps_single", "fps_batch")
#: The throughput the gate compares by default: the one run's table gives as "x base".
GATED_FPS_KEYS = ("fps_batch",)
ENV_KEYS = ("python", "numpy", "opencv", "onnxruntime", "torch", "cpu", "cpu_count", "threads")
#: Run settings that change the accuracy figures (timing settings are said in the throughput summary).
CONFIG_KEYS = ("n", "tune_n", "seed", "radius_px", "split", "dataset_options", "dataset_detector_options")
TIMING_KEYS = ("timing", "timing_n", "repeats")
#: Per-dataset fields of ``doc["datasets"]`` that change the samples.
DATASET_KEYS = ("version", "seed", "options")

Key = tuple[str, str, str]


@dataclass(frozen=True)
class Tolerances:
    """The gate's tolerances (``markerbench compare`` options of the same names)."""

    rmse_rel: float = 0.10  # rmse_px may grow by 10 % of the base value
    f1_abs: float = 0.01  # f1 may drop by 0.01
    fps_rel: float = 0.30  # fps / fps(baseline) may drop by 30 % of the base ratio
    #: None: the baseline BASE's rows were timed against, else its declared default baseline
    baseline_detector: str | None = None
    fps_keys: tuple[str, ...] = GATED_FPS_KEYS  # FPS_KEYS: also gate fps_single
    #: a row or dataset in one run only is a regression (default: listed, not gated)
    require_same_rows: bool = False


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
    #: this row's configuration differences (detector options), e.g. "win_size 5 -> 3".
    config: list[str] = field(default_factory=list)

    @property
    def key(self) -> str:
        return f"{self.detector} on {self.dataset} ({self.split})"


@dataclass
class Comparison:
    rows: list[RowComparison]
    #: every warning, once each (configuration ones included: ``config_warnings``)
    warnings: list[str]
    added: list[str]
    missing: list[str]
    tolerances: Tolerances
    #: the warnings about configuration (a subset of ``warnings``)
    config_warnings: list[str] = field(default_factory=list)
    #: every configuration difference, one item each: what ``--strict`` refuses
    config_differences: list[str] = field(default_factory=list)
    #: what was and was not gated on throughput, and why (the summary prints it)
    throughput: list[str] = field(default_factory=list)
    #: datasets (``"name (split)"``) with rows in one run only
    datasets_only_base: list[str] = field(default_factory=list)
    datasets_only_new: list[str] = field(default_factory=list)

    @property
    def regressions(self) -> list[str]:
        out = [f"{r.key}: {msg}" for r in self.rows for msg in r.regressions]
        if self.tolerances.require_same_rows:
            out += [f"{k}: in BASE but missing from NEW" for k in self.missing]
            out += [f"{k}: in NEW but not in BASE" for k in self.added]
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
            "config_differences": self.config_differences,
            "throughput": self.throughput,
            "added": self.added,
            "missing": self.missing,
            "datasets_only_base": self.datasets_only_base,
            "datasets_only_new": self.datasets_only_new,
            "rows": [{"detector": r.detector, "dataset": r.dataset, "split": r.split, "oracle": r.oracle,
                      "base_status": r.base_status, "new_status": r.new_status,
                      "deltas": {k: list(v) for k, v in r.deltas.items()},
                      "fps_ratios": {k: list(v) for k, v in r.fps_ratios.items()},
                      "regressions": r.regressions, "notes": r.notes, "config": r.config} for r in self.rows],
        }


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _key(row: Mapping[str, Any]) -> Key:
    """(detector, dataset, split); a non-default variant is ``detector@variant`` (e.g. harris@tuned)."""
    variant = row.get("variant")
    det = str(row.get("detector")) + (f"@{variant}" if variant and variant != "default" else "")
    return (det, str(row.get("dataset")), str(row.get("split", "test")))


def _label(key: Key) -> str:
    return f"{key[0]} on {key[1]} ({key[2]})"


def _rows(doc: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [r for r in doc.get("results") or [] if isinstance(r, Mapping)]


def fps_ratios(doc: Mapping[str, Any], baseline: str) -> dict[Key, dict[str, float | None]]:
    """Per row, fps / fps(baseline detector on the same dataset and split) in this run."""
    rows = [r for r in _rows(doc) if r.get("status") == "ok"]
    base = {(_key(r)[1], _key(r)[2]): r for r in rows if _key(r)[0] == baseline}
    out: dict[Key, dict[str, float | None]] = {}
    for r in rows:
        b = base.get((_key(r)[1], _key(r)[2]))
        ratios: dict[str, float | None] = {}
        for k in FPS_KEYS:
            own = _num(r.get(f"{k}_ratio"))
            paired = own if r.get("fps_ratio_baseline") == baseline else None
            if paired is None and own is not None and b is not None and r.get("fps_ratio_baseline") \
                    and b.get("fps_ratio_baseline") == r.get("fps_ratio_baseline") and _num(b.get(f"{k}_ratio")):
                # Both timed against another detector in the same rounds: the quotient is still paired.
                paired = own / _num(b.get(f"{k}_ratio"))  # type: ignore[operator]
            num, den = _num(r.get(k)), _num(b.get(k)) if b else None
            # Prefer the ratio measured round by round (throughput.py); else the ratio of medians.
            ratios[k] = paired if paired is not None else (num / den if num is not None and den else None)
        out[_key(r)] = ratios
    return out


def measured_baseline(doc: Mapping[str, Any]) -> str | None:
    """The detector a run's paired throughput ratios were timed against (None: no paired ratios).

    What the rows declare (``fps_ratio_baseline``, the most common if they disagree), else
    the run's ``config.baseline_detector``.
    """
    declared = Counter(str(r["fps_ratio_baseline"]) for r in _rows(doc)
                       if r.get("status") == "ok" and r.get("fps_ratio_baseline"))
    if declared:
        return declared.most_common(1)[0][0]
    cfg = doc.get("config") or {}
    return str(cfg["baseline_detector"]) if cfg.get("baseline_detector") else None


def declared_baseline(doc: Mapping[str, Any]) -> str | None:
    """The first row's detector that declares itself the default baseline, else the first detector."""
    rows = _rows(doc)
    for r in rows:
        if r.get("default_baseline"):
            return str(r["detector"])
    return str(rows[0]["detector"]) if rows else None


def default_baseline(doc: Mapping[str, Any]) -> str | None:
    """The baseline ``compare`` measures throughput against: the one BASE was timed against, so
    its own paired ratios are compared, else ``markerbench run``'s rule over its detectors."""
    return measured_baseline(doc) or declared_baseline(doc)


def _plugin_versions(doc: Mapping[str, Any]) -> dict[str, str | None]:
    """Plugin name -> version: the environment's list, overridden by what the rows record."""
    env = doc.get("environment") or {}
    out = {str(p.get("name")): p.get("version") for p in env.get("plugins") or [] if isinstance(p, Mapping)}
    out.update({str(r["plugin"]): r.get("plugin_version") for r in _rows(doc) if r.get("plugin")})
    return out


def _version(doc: Mapping[str, Any]) -> Any:
    return doc.get("markerbench_version") or (doc.get("environment") or {}).get("markerbench")


def environment_diff(base: Mapping[str, Any], new: Mapping[str, Any],
                     skip_plugins: frozenset[str] | set[str] = frozenset()) -> list[str]:
    """'opencv 4.9.0 -> 5.1.0' for each environment key (and plugin version) that differs.

    ``skip_plugins``: plugins whose version difference is already said elsewhere (as a
    configuration difference, because rows of theirs are compared).
    """
    out = []
    for k in ENV_KEYS:
        if base.get(k) != new.get(k):
            out.append(f"{k} {base.get(k)!r} -> {new.get(k)!r}")
    bp = {p.get("name"): p.get("version") for p in base.get("plugins") or [] if isinstance(p, Mapping)}
    np_ = {p.get("name"): p.get("version") for p in new.get("plugins") or [] if isinstance(p, Mapping)}
    for name in sorted(set(bp) | set(np_), key=str):
        if name not in skip_plugins and bp.get(name) != np_.get(name):
            out.append(f"plugin {name} {bp.get(name, 'absent')} -> {np_.get(name, 'absent')}")
    return out


def _datasets(doc: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    return {str(d.get("name")): d for d in doc.get("datasets") or [] if isinstance(d, Mapping)}


def config_diff(base: Mapping[str, Any], new: Mapping[str, Any], plugins: set[str] | None = None) -> list[str]:
    """Run-level differences that make numbers incomparable, one item each.

    Settings recorded on both sides (n, tune_n, seed, radius, split, dataset options), each
    dataset's version/seed/options where both ran it (a dataset seed that only repeats the
    run's seed change is not said twice), the markerbench version, and the versions of
    ``plugins`` (default: every plugin either run records).
    """
    out: list[str] = []
    said: set[tuple[str, str, str]] = set()
    bc, nc = base.get("config") or {}, new.get("config") or {}
    for k in CONFIG_KEYS:
        # A setting one run does not record (an older results.json) is not a difference.
        if k in bc and k in nc and bc[k] != nc[k]:
            out.append(f"{k} {bc[k]!r} -> {nc[k]!r}")
            said.add((k, repr(bc[k]), repr(nc[k])))
    said |= {("options", b, n) for k, b, n in said if k == "dataset_options"}
    bd, nd = _datasets(base), _datasets(new)
    for name in sorted(set(bd) & set(nd)):
        for k in DATASET_KEYS:
            b, n = bd[name].get(k), nd[name].get(k)
            if b != n and (k, repr(b), repr(n)) not in said:
                out.append(f"dataset {name} {k} {b!r} -> {n!r}")
    bv, nv = _version(base), _version(new)
    if bv and nv and bv != nv:
        out.append(f"markerbench {bv} -> {nv}")
    return out + list(plugin_diff(base, new, plugins).values())


def plugin_diff(base: Mapping[str, Any], new: Mapping[str, Any], plugins: set[str] | None = None) -> dict[str, str]:
    """Plugin name -> 'plugin NAME 0.1.0 -> 0.2.0' for ``plugins`` (default: all) whose version differs."""
    bp, np_ = _plugin_versions(base), _plugin_versions(new)
    names = plugins if plugins is not None else set(bp) | set(np_)
    return {name: f"plugin {name} {bp.get(name) or 'absent'} -> {np_.get(name) or 'absent'}"
            for name in sorted(names) if bp.get(name) != np_.get(name)}


_UNSET = object()  # an option one row does not record (None is a value)


def options_diff(base: Mapping[str, Any] | None, new: Mapping[str, Any] | None) -> list[str]:
    """'win_size 5 -> 3' for each detector option whose value differs (absent: 'unset')."""
    base, new = dict(base or {}), dict(new or {})
    out = []
    for k in sorted(set(base) | set(new)):
        if base.get(k, _UNSET) != new.get(k, _UNSET):
            b = repr(base[k]) if k in base else "unset"
            n = repr(new[k]) if k in new else "unset"
            out.append(f"{k} {b} -> {n}")
    return out


def _row_config(b: Mapping[str, Any], n: Mapping[str, Any]) -> list[str]:
    # Rows of older runs may not record their options: nothing to compare then.
    if "options" not in b or "options" not in n:
        return []
    return options_diff(b.get("options"), n.get("options"))


def _no_throughput(doc: Mapping[str, Any], k: str) -> str | None:
    """Why a whole run has no ``k`` to compare (None: it has some)."""
    cfg = doc.get("config") or {}
    if cfg.get("fps") is False:
        return "was run without timing (--no-fps)"
    if not any(_num(r.get(k)) is not None for r in _rows(doc) if r.get("status") == "ok"):
        return f"has no {k} on any row"
    return None


def _throughput(rows: list[RowComparison], brows: Mapping[Key, Mapping[str, Any]],
                nrows: Mapping[Key, Mapping[str, Any]], base: Mapping[str, Any], new: Mapping[str, Any],
                tol: Tolerances) -> list[str]:
    """The throughput summary: what was gated against what, and every reason something was not."""
    bl = tol.baseline_detector
    # The baseline's own ratio is 1 by definition: it is neither gated nor skipped.
    judged = [r for r in rows if r.base_status == "ok" and r.new_status == "ok" and r.detector != bl]
    out: list[str] = []
    for k in tol.fps_keys:
        gated = [r for r in judged if r.fps_ratios.get(k, (None, None, None))[2] is not None]
        reasons = [f"{side} {why}" for side, doc in (("BASE", base), ("NEW", new)) if (why := _no_throughput(doc, k))]
        if not reasons:
            reasons = _skip_reasons([r for r in judged if r not in gated], brows, nrows, bl, k)
        how = f"{k} / {bl} in the same run, the ratio `markerbench run` reports"
        if not gated:
            out.append(f"throughput not gated ({how}): " + ("; ".join(reasons) or "no row ok in both runs"))
        elif reasons:
            out.append(f"throughput gated on {len(gated)} of {len(judged)} row(s) ({how}); throughput not gated on "
                       f"the other {len(judged) - len(gated)}: " + "; ".join(reasons))
        else:
            out.append(f"throughput gated on {len(gated)} of {len(judged)} row(s) ({how})")
    return out + _timing_notes(base, new, bl)


def _skip_reasons(skipped: list[RowComparison], brows: Mapping[Key, Mapping[str, Any]],
                  nrows: Mapping[Key, Mapping[str, Any]], bl: str | None, k: str) -> list[str]:
    """Why each of these rows has no ratio: no ok baseline row on its dataset (said once per
    dataset), or no rate on the row itself."""
    sides = (("BASE", brows), ("NEW", nrows))
    no_baseline: dict[str, list[str]] = {}
    out = []
    for r in skipped:
        where = f"{r.dataset} ({r.split})"
        lacking_bl = [s for s, rows in sides if (rows.get((str(bl), r.dataset, r.split)) or {}).get("status") != "ok"]
        if lacking_bl:
            no_baseline.setdefault(where, lacking_bl)
            continue
        key = (r.detector, r.dataset, r.split)
        lacking = [s for s, rows in sides if _num(rows[key].get(k)) is None]
        out.append(f"{r.key}: no {k} in {' and '.join(lacking) or 'either run'}")
    return [f"{where}: no ok {bl} row in {' and '.join(s)} (choose another with --baseline)"
            for where, s in no_baseline.items()] + out


def _timing_notes(base: Mapping[str, Any], new: Mapping[str, Any], bl: str | None) -> list[str]:
    """How the two runs' ratios were timed, where that differs from comparing paired ratios."""
    out = []
    for side, doc in (("BASE", base), ("NEW", new)):
        m = measured_baseline(doc)
        if m is not None and m != bl:
            out.append(f"{side}'s ratios were timed against {m}, not {bl}: its ratio to {bl} here is the quotient "
                       f"of the two rows' ratios to {m} (still paired), or of their median fps where {bl}'s row "
                       "has no ratio")
        elif m is None and _no_throughput(doc, "fps_batch") is None:
            out.append(f"{side} has no paired ratios (timed one detector after another): its ratio here is "
                       f"fps / fps({bl}) of the medians (noisier)")
    bc, nc = base.get("config") or {}, new.get("config") or {}
    diffs = [f"{k} {bc[k]!r} -> {nc[k]!r}" for k in TIMING_KEYS if k in bc and k in nc and bc[k] != nc[k]]
    if diffs:
        out.append("timing settings differ: " + "; ".join(diffs))
    return out


def compare(base: Mapping[str, Any], new: Mapping[str, Any], tol: Tolerances | None = None) -> Comparison:
    """Compare two results dicts; see the module docstring for the gate."""
    tol = tol or Tolerances()
    if tol.baseline_detector is None:
        tol = replace(tol, baseline_detector=default_baseline(base))
    brows = {_key(r): r for r in _rows(base)}
    nrows = {_key(r): r for r in _rows(new)}
    common = [k for k in brows if k in nrows]
    bratio, nratio = fps_ratios(base, tol.baseline_detector), fps_ratios(new, tol.baseline_detector)

    rows: list[RowComparison] = []
    failed_both: list[str] = []
    for key in common:
        b, n = brows[key], nrows[key]
        rc = RowComparison(*key, oracle=bool(n.get("oracle") or b.get("oracle")),
                           base_status=b.get("status"), new_status=n.get("status"))
        rc.config = _row_config(b, n)
        for m in compared_metrics():
            bv, nv = _num(b.get(m)), _num(n.get(m))
            rc.deltas[m] = (bv, nv, nv - bv if bv is not None and nv is not None else None)
        if b.get("status") == "ok" and n.get("status") != "ok":
            rc.regressions.append(f"failed in NEW (ok in BASE): {n.get('error')}")
        elif b.get("status") != "ok" and n.get("status") != "ok":
            rc.notes.append("failed in both runs")
            failed_both.append(f"{rc.key}: failed in both runs ({n.get('error')})")
        elif b.get("status") != "ok":
            rc.notes.append("fixed: failed in BASE, ok in NEW")
        else:
            _gate_accuracy(rc, tol, n.get("n_tp"))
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

    # Configuration: once per run, then per row (options), grouped by detector and change.
    compared_plugins = {str(r["plugin"]) for k in common for r in (brows[k], nrows[k]) if r.get("plugin")}
    run_cfg = config_diff(base, new, compared_plugins)
    config_warnings: list[str] = []
    if run_cfg:
        config_warnings.append("configurations differ (numbers may not be comparable): " + "; ".join(run_cfg))
    by_change: dict[tuple[str, tuple[str, ...]], list[str]] = {}
    for rc in rows:
        if rc.config:
            by_change.setdefault((rc.detector, tuple(rc.config)), []).append(f"{rc.dataset} ({rc.split})")
    for (det, change), where in by_change.items():
        config_warnings.append(f"detector options differ for {det} on {', '.join(where)}: " + "; ".join(change))
    differences = run_cfg + [f"{rc.key}: options {c}" for rc in rows for c in rc.config]

    env = environment_diff(base.get("environment") or {}, new.get("environment") or {},
                           skip_plugins=set(plugin_diff(base, new, compared_plugins)))
    warnings = list(config_warnings)
    if env:
        warnings.append("environments differ: " + "; ".join(env))
    warnings += failed_both

    added = [k for k in nrows if k not in brows]
    missing = [k for k in brows if k not in nrows]
    bsets, nsets = {k[1:] for k in brows}, {k[1:] for k in nrows}
    return Comparison(rows, warnings, [_label(k) for k in added], [_label(k) for k in missing], tol,
                      config_warnings=config_warnings, config_differences=differences,
                      throughput=_throughput(rows, brows, nrows, base, new, tol),
                      datasets_only_base=[f"{d} ({s})" for d, s in sorted(bsets - nsets)],
                      datasets_only_new=[f"{d} ({s})" for d, s in sorted(nsets - bsets)])


def confirm_fps(comparison: Comparison, retimed: Mapping[Key, Mapping[str, Any]]) -> None:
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


def outlier_note(rc: RowComparison, tol: Tolerances, n_tp: int | None = None) -> str | None:
    """Why an rmse_px regression rests on a few outliers (None when it does not).

    NEW's worst 0.1 % of matches carry more than ``table.FRAGILE_MSE_SHARE`` of its squared
    error; the 99 % trimmed RMSE of both runs says whether the bulk moved too.
    """
    share = rc.deltas.get("mse_share_worst_0p1pct", (None, None, None))[1]
    if share is None or share <= table.FRAGILE_MSE_SHARE:
        return None
    n = table.n_worst(n_tp)
    who = f"{n} outlier{'s' if n != 1 else ''}" if n else "a few outliers"
    bt, nt, _ = rc.deltas.get("rmse_trimmed_px", (None, None, None))
    head = f"rests on {who}: the worst 0.1 % of NEW's matches carry {share * 100:.0f} % of its squared error"
    if bt is None or nt is None:
        return head + (f"; NEW's 99 % trimmed RMSE is {nt:.4f}" if nt is not None else "")
    moved = nt / bt - 1 if bt else math.inf
    verdict = ("within tolerance: the regression is driven by outliers" if nt <= bt * (1 + tol.rmse_rel) + 1e-12
               else "past tolerance too: not only outliers")
    return f"{head}; the 99 % trimmed RMSE {bt:.4f} -> {nt:.4f} ({moved:+.1%}) is {verdict}"


def _gate_accuracy(rc: RowComparison, tol: Tolerances, n_tp: int | None = None) -> None:
    b, n, _ = rc.deltas["rmse_px"]
    if b is not None and n is not None and n > b * (1 + tol.rmse_rel) + 1e-12:
        note = outlier_note(rc, tol, n_tp)
        rc.regressions.append(f"rmse_px {b:.4f} -> {n:.4f} ({n / b - 1 if b else math.inf:+.1%}, "
                              f"tolerance +{tol.rmse_rel:.0%})" + (f"; {note}" if note else ""))
    elif b is not None and n is None:
        rc.regressions.append("rmse_px lost (no true positive in NEW)")
    b, n, _ = rc.deltas["f1"]
    if b is not None and n is not None and n < b - tol.f1_abs - 1e-12:
        rc.regressions.append(f"f1 {b:.4f} -> {n:.4f} ({n - b:+.4f}, tolerance -{tol.f1_abs:g})")
    elif b is not None and n is None:
        rc.regressions.append("f1 lost in NEW")


def _f(v: Any, spec: str = ".4g") -> str:
    return "–" if v is None else format(v, spec)


def one_side_lines(c: Comparison) -> list[str]:
    """Rows and datasets in one run only, grouped by dataset (a dataset in one run only in one line)."""
    gated = c.tolerances.require_same_rows
    out = []
    for side, labels, only in (("BASE", c.missing, c.datasets_only_base), ("NEW", c.added, c.datasets_only_new)):
        if not labels:
            continue
        groups: dict[str, list[str]] = {}
        for label in labels:
            det, _, where = label.partition(" on ")
            groups.setdefault(where, []).append(det)
        parts = [f"{where}: every row ({len(dets)})" if where in only else f"{where}: {', '.join(dets)}"
                 for where, dets in groups.items()]
        how = "regressions: --require-same-rows" if gated else "not gated; --require-same-rows gates them"
        out.append(f"only in {side} ({len(labels)} row(s), {how}): " + "; ".join(parts))
    return out


def scope_line(c: Comparison) -> str:
    """What the gate covered: rows in both runs, and rows in one only."""
    return (f"compared: {len(c.rows)} row(s) in both runs; {len(c.missing)} only in BASE, {len(c.added)} only in NEW "
            + ("(gated: --require-same-rows)" if c.tolerances.require_same_rows else "(listed, not gated)"))


def to_markdown(c: Comparison) -> str:
    """The comparison as Markdown (for a CI job summary)."""
    t = c.tolerances
    lines = ["# markerbench compare", "",
             f"**{'PASS' if c.ok else 'FAIL'}** — tolerances: rmse_px +{t.rmse_rel:.0%} (relative), "
             f"f1 −{t.f1_abs:g} (absolute), fps ratio to `{t.baseline_detector}` −{t.fps_rel:.0%} (relative). "
             f"{scope_line(c)}.", ""]
    if c.regressions:
        lines += ["## Regressions", ""] + [f"- {r}" for r in c.regressions] + [""]
    if c.retimed:
        lines += ["## Re-timed (throughput regressions checked again)", ""] + [f"- {n}" for n in c.retimed] + [""]
    lines += ["## Throughput", ""] + [f"- {n}" for n in c.throughput] + [""]
    if c.warnings:
        lines += ["## Warnings", ""] + [f"- {w}" for w in c.warnings] + [""]
    sides = one_side_lines(c)
    if sides:
        lines += ["## Rows in one run only", ""] + [f"- {s}" for s in sides] + [""]
    lines += ["## Deltas (NEW − BASE)", "",
              "| detector | dataset | rmse_axis_px | Δ rmse % | f1 | Δ f1 | accuracy | Δ acc | "
              f"fps_batch/{t.baseline_detector} | Δ ratio % | status |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in c.rows:
        rm, f1, acc = r.deltas.get("rmse_axis_px"), r.deltas.get("f1"), r.deltas.get("accuracy")
        rel_rmse = rm[2] / rm[0] * 100 if rm and rm[2] is not None and rm[0] else None
        fr = r.fps_ratios.get("fps_batch", (None, None, None))
        status = ("REGRESSION" if r.regressions else (r.new_status or "–")) + (" (options differ)" if r.config else "")
        name = r.detector + (" †oracle" if r.oracle else "")
        lines.append(f"| {name} | {r.dataset} | {_f(rm[1] if rm else None)} | {_f(rel_rmse, '+.1f')} | "
                     f"{_f(f1[1] if f1 else None)} | {_f(f1[2] if f1 else None, '+.4f')} | "
                     f"{_f(acc[1] if acc else None)} | {_f(acc[2] if acc else None, '+.4f')} | "
                     f"{_f(fr[1], '.3f')} | {_f(None if fr[2] is None else fr[2] * 100, '+.1f')} | {status} |")
    lines.append("")
    return "\n".join(lines)


def to_text(c: Comparison, warnings: bool = True) -> str:
    """A short plain-text summary for the terminal (``warnings=False``: without the warning lines,
    for a caller that prints them elsewhere, so that none is shown twice)."""
    out = [f"warning: {w}" for w in c.warnings] if warnings else []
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
                   f"{'REGRESSION' if r.regressions else r.new_status}{' (options differ)' if r.config else ''}")
    out.append(scope_line(c))
    out += one_side_lines(c)
    out += c.throughput
    for note in c.retimed:
        out.append(f"re-timed: {note}")
    for reg in c.regressions:
        out.append(f"REGRESSION: {reg}")
    out.append(f"{'PASS' if c.ok else 'FAIL'}: {len(c.regressions)} regression(s) past tolerance "
               f"(rmse_px +{t.rmse_rel:.0%}, f1 -{t.f1_abs:g}, fps ratio to {t.baseline_detector} -{t.fps_rel:.0%})")
    return "\n".join(out)
