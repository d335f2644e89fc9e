"""What every run adds after its detectors ran: intervals, comparisons, error analysis, protocol notes.

``finish`` is called by :func:`markerbench.api.run` and :func:`markerbench.api.rescore`
on the results document before it is written. These phases take seconds on a large run
(the bootstrap most), so ``finish`` names each one through an optional ``progress``
callback; :func:`stderr_progress` is the one the CLI uses.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from markerbench.scoring import analysis, coverage, frame_uncertainty, uncertainty
from markerbench.running.variants import display_name


#: Called with one line at the start of each finishing phase (None: silent).
Progress = Callable[[str], None]


def stderr_progress(enabled: bool | None = None) -> Progress | None:
    """A ``progress`` callback printing ``markerbench: LINE`` on stderr; None when ``enabled`` is False.

    ``enabled`` follows :func:`markerbench.api.run`'s ``progress`` (None: on, False: --quiet).
    """
    if enabled is False:
        return None

    def report(line: str) -> None:
        print(f"markerbench: {line}", file=sys.stderr, flush=True)

    return report


class _Phases:
    """Names each phase through ``progress`` as it starts, and their times in one line at the end."""

    def __init__(self, progress: Progress | None) -> None:
        self.progress = progress
        self.times: list[tuple[str, float]] = []  # (phase, seconds); the last one still running
        self._since = time.perf_counter()

    def _close(self) -> None:
        now = time.perf_counter()
        if self.times:
            self.times[-1] = (self.times[-1][0], now - self._since)
        self._since = now

    def start(self, name: str, detail: str) -> None:
        self._close()
        self.times.append((name, 0.0))
        if self.progress is not None:
            self.progress(f"{name}: {detail} ...")

    def done(self) -> None:
        self._close()
        if self.progress is not None and self.times:
            total = sum(t for _, t in self.times)
            self.progress(f"finishing took {total:.1f} s ("
                          + ", ".join(f"{name} {t:.1f} s" for name, t in self.times) + ")")


def finish(doc: dict[str, Any], out: str | Path | None, dataset: Any = None,
           bootstrap: int = uncertainty.DEFAULT_RESAMPLES, bootstrap_seed: int = uncertainty.DEFAULT_SEED,
           analysis_samples: int = analysis.MAX_SAMPLES, progress: Progress | None = None) -> dict[str, Any]:
    """Add ``*_ci``, ``comparisons``, ``bootstrap``, ``error_analysis`` and protocol notes to ``doc``.

    ``progress`` (e.g. :func:`stderr_progress`) gets one line as each phase starts and one
    with their times at the end; None says nothing.
    """
    phases = _Phases(progress)
    if out is not None:
        pred_dir = Path(out) / "predictions"
        rows = sum(1 for r in doc.get("results") or [] if isinstance(r, Mapping) and r.get("status") == "ok")
        if dataset is None:
            dataset = _dataset_of(doc)
        phases.start("coverage", f"common-subset RMSE, Cramér–Rao bound and efficiency over {rows} ok row(s)")
        coverage.add_coverage(doc, pred_dir, dataset)
        if bootstrap > 0:
            phases.start("bootstrap", f"95 % intervals, {bootstrap} resamples over {rows} ok row(s)")
        uncertainty.add_uncertainty(doc, pred_dir, bootstrap, bootstrap_seed)
        # Frame rows: the same weights, drawn per frame (a test image) rather than per patch.
        frame_uncertainty.add_frame_uncertainty(doc, pred_dir, bootstrap, bootstrap_seed)
        if dataset is not None and analysis_samples > 0:
            phases.start("error analysis", f"worst failures and error vs conditions, up to {analysis_samples:,} "
                         "samples per row")
            analysis.write(out, doc, dataset, analysis_samples)
    else:
        coverage.add_coverage(doc, None)
        doc["bootstrap"] = {"resamples": 0, "skipped": "no output folder, so no predictions cache to resample"}
    doc.setdefault("protocol", {}).update(extra_protocol_notes(doc))
    phases.done()
    return doc


def _dataset_of(doc: Mapping[str, Any]) -> Any:
    from markerbench.plugins import get_registry

    try:
        d = (doc.get("datasets") or [])[0]
        return get_registry().build_dataset(d["name"], seed=d.get("seed"), **(d.get("options") or {}))
    except Exception:
        return None


def extra_protocol_notes(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Protocol notes that depend on the rows: oracles, threads, tuning, intervals, paper differences."""
    rows = [r for r in doc.get("results") or [] if isinstance(r, Mapping)]
    config = doc.get("config") or {}
    env = doc.get("environment") or {}
    notes: dict[str, Any] = {}
    oracles = sorted({display_name(str(r["detector"]), r.get("variant")) for r in rows if r.get("oracle")})
    notes["oracle_rows"] = (", ".join(oracles) + ": seeded with the rounded true position; not fair detectors, "
                            "left out of the best values and the pairwise comparisons") if oracles else "none"
    threads = config.get("threads")
    notes["threads"] = (f"--threads {threads} (OpenCV and detectors)" if threads is not None else
                        f"not set: libraries' defaults on {env.get('threads', 'the machine')} hardware threads")
    opt = config.get("options_file")
    if opt:
        s = opt.get("search") or {}
        notes["tuning"] = (f"rows marked (tuned) use options from {opt.get('path') or 'an options doc'} "
                           f"(tuned on {opt.get('dataset')} v{opt.get('dataset_version')}, tune split only, first "
                           f"{s.get('tune_n')} samples, budget {s.get('budget')} configurations per detector, search "
                           f"seed {s.get('seed')}); objective: {s.get('objective')}; default rows use the declared "
                           "defaults" + ("" if not opt.get("warnings") else "; WARNING: " + "; ".join(opt["warnings"])))
    else:
        notes["tuning"] = "none: every row uses its declared default options (and any -O options)"
    b = doc.get("bootstrap") or {}
    if b.get("resamples") and not b.get("skipped"):
        notes["uncertainty"] = (f"95 % intervals: {b['resamples']} bootstrap resamples (seed {b['seed']}), "
                                f"{b['method']}; a pairwise difference whose interval contains 0 is reported as "
                                "inside the noise; no multiple-comparison correction; throughput: median over "
                                "repeats with its IQR" + (f"; {b['note']}" if b.get("note") else ""))
    else:
        notes["uncertainty"] = f"no bootstrap intervals ({b.get('skipped', 'disabled')})"
    mapped = [r for r in rows if r.get("paper_row")]
    notes["paper_differences"] = paper_differences(mapped, rows, config) if mapped else []
    return notes


def paper_differences(mapped: list[Mapping[str, Any]], rows: list[Mapping[str, Any]],
                      config: Mapping[str, Any]) -> list[str]:
    """How this run's protocol differs from the paper's, for the rows that declare a Table I row."""
    out = [
        "RMSE: the paper's Table I RMSE is per axis (sqrt of the mean of dx² and dy² pooled) = markerbench's "
        "rmse_axis_px = rmse_px/√2; the Table I layout shows rmse_axis_px, the other tables the Euclidean rmse_px.",
        "Thresholds: the authors' notebook used fixed hand-set thresholds (harris 0.001, shi-tomasi 0.02, "
        "cornerSubPix quality 96.8, SIFT 0.5 matches) validated on its training data; here each detector's "
        "F1-maximising threshold is chosen on the tune split (its own seed stream) and applied unchanged on "
        f"the {config.get('split', 'test')} split.",
        "Coordinates: the authors' ground truth counts pixel edges at integers (SVG) and their code adds 0.5 px; "
        "markerbench uses pixel centres throughout, so no shift is applied anywhere.",
        "Negatives: the authors' negatives are crops of real background photos and constant images, with noise "
        "on positives only; here negatives get the same noise, so noise is no cue.",
        f"Test set: the paper used 16,000 positives and as many negatives; this run {config.get('n')} samples "
        "(half positives).",
    ]
    # What each detector declares about its own departure from the paper (once each, in row order).
    out += list(dict.fromkeys(str(r["paper_difference"]) for r in mapped if r.get("paper_difference")))
    if any(r.get("variant") == "tuned" for r in rows):
        out.append("Options: the paper used the notebook's options; rows marked (tuned) use options searched on "
                   "the tune split (never the test split).")
    return out
