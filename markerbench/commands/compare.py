"""``markerbench compare BASE_DIR NEW_DIR``: metric deltas and the regression gate (exit 1).

The logic is in :mod:`markerbench.workflows.compare`. Throughput is gated as a ratio to
``--baseline``: by default the detector BASE's rows were timed against (else the rule of
``markerbench run`` over BASE's detectors), so that a run's own paired ratios are the
ones compared. The summary (stdout) says what was gated, throughput included; each
warning is printed once, on stderr; ``--strict`` makes configuration differences exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from markerbench.commands import common as c
from markerbench.commands.argtypes import non_negative_float
from markerbench.hookspecs import hookimpl

EXIT_REGRESSION = c.EXIT_FAILED


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``compare``."""
    from markerbench.workflows.compare import Tolerances

    d = Tolerances()
    p = c.add_command(
        subparsers, "compare", help="compare two run folders; exit 1 on a regression past tolerance",
        description="Per detector and dataset, the deltas of every metric between two run folders (each holding "
                    "results.json); rows present in both runs are gated, rows in one run only are listed. "
                    "Differences of configuration (n, seeds, radius, dataset versions and options, detector options, "
                    "markerbench and plugin versions) and of environment are warnings. Exit 0: no regression; "
                    "1: a regression past tolerance; 2: bad input, or with --strict configurations that differ.",
        examples=["markerbench compare reports/reference reports/quick",
                  "markerbench compare reports/reference reports/ci --retime --require-same-rows "
                  "--markdown reports/ci/compare.md",
                  "markerbench compare reports/before reports/after --strict --rmse-rel 0.05 --baseline harris"])
    p.add_argument("base_dir", type=Path, metavar="BASE_DIR", help="the reference run folder (e.g. reports/reference)")
    p.add_argument("new_dir", type=Path, metavar="NEW_DIR", help="the run folder to check")
    p.add_argument("--rmse-rel", type=non_negative_float, default=d.rmse_rel,
                   help=f"allowed relative increase of rmse_px (default {d.rmse_rel:g}, i.e. +{d.rmse_rel * 100:g} "
                        "per cent)")
    p.add_argument("--f1-abs", type=non_negative_float, default=d.f1_abs,
                   help=f"allowed absolute drop of f1 (default {d.f1_abs:g})")
    p.add_argument("--fps-rel", type=non_negative_float, default=d.fps_rel,
                   help=f"allowed relative drop of fps / fps(baseline detector), same run (default {d.fps_rel:g})")
    c.add_baseline(p, "the detector throughput is measured against, among BASE's detectors; unset: the one BASE's "
                      "rows were timed against, or where they record none, run's rule")
    c.add_deprecated(p, "--baseline-detector", "--baseline", dest="baseline")
    p.add_argument("--require-same-rows", action="store_true",
                   help="a row (detector and dataset) in one run only is a regression (default: listed, not gated)")
    # The former opt-out of gating missing rows, now the default: still accepted.
    p.add_argument("--allow-missing", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--strict", action="store_true",
                   help="configuration differences (n, tune_n, seeds, radius, dataset versions and options, detector "
                        "options, markerbench and plugin versions) are an error (exit 2) instead of warnings")
    p.add_argument("--retime", action="store_true",
                   help="re-time rows whose only regression is throughput (with the baseline, in this process); "
                        "such a regression stands only if the fresh ratio is past tolerance too")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE", help="also write the comparison as Markdown")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the comparison as JSON")
    c.add_quiet(p, "no progress line while re-timing (the comparison is still printed)")
    p.set_defaults(handler=cmd_compare)


class _Named(NamedTuple):
    """A detector as ``choose_baseline`` sees one: its name and whether it is the declared baseline."""

    name: str
    default_baseline: bool


def default_baseline(doc: Mapping[str, Any]) -> str | None:
    """The detector BASE's paired ratios were timed against, else ``run``'s rule over its detectors
    in their order (None: no rows)."""
    from markerbench.running.throughput import choose_baseline
    from markerbench.workflows.compare import measured_baseline

    measured = measured_baseline(doc)
    if measured is not None:
        return measured
    rows = doc.get("results") or []
    names = dict.fromkeys(str(r.get("detector")) for r in rows)
    declared = {str(r.get("detector")) for r in rows if r.get("default_baseline")}
    return choose_baseline([_Named(n, n in declared) for n in names])  # type: ignore[list-item]


def cmd_compare(args: argparse.Namespace) -> int:
    """Compare, print the warnings (stderr) and the summary (stdout), write the optional files;
    exit 1 on a regression, 2 with ``--strict`` when the configurations differ."""
    from markerbench.errors import UsageError
    from markerbench.io import atomic_write_json, atomic_write_text
    from markerbench.results import Results
    from markerbench.workflows.compare import Tolerances, compare, to_markdown, to_text

    for d in (args.base_dir, args.new_dir):
        if not d.is_dir():
            raise UsageError(f"{d}: no such run folder")
    base, new = Results.load(args.base_dir), Results.load(args.new_dir)
    baseline = args.baseline or default_baseline(base.doc)
    limits = {"rmse_rel": args.rmse_rel, "f1_abs": args.f1_abs, "fps_rel": args.fps_rel,
              "require_same_rows": args.require_same_rows and not args.allow_missing}
    tol = Tolerances(**limits, **({"baseline_detector": baseline} if baseline else {}))
    result = compare(base.doc, new.doc, tol)
    if args.retime:
        from markerbench.running.retime import fps_only_rows, retime
        from markerbench.workflows.compare import confirm_fps

        keys = fps_only_rows(result)
        if keys:
            if not args.quiet:
                print(f"markerbench compare: re-timing {len(keys)} row(s) whose only regression is throughput: "
                      + ", ".join(f"{k[0]} on {k[1]}" for k in keys), file=sys.stderr)
            confirm_fps(result, retime(new.doc, keys, tol.baseline_detector))
    refused = args.strict and bool(result.config_differences)
    # Each warning once, on stderr; the summary on stdout carries none of them. Under --strict
    # the configuration warnings are the error below instead.
    for w in result.warnings:
        if not (refused and w in result.config_warnings):
            print(f"markerbench compare: warning: {w}", file=sys.stderr, flush=True)
    print(to_text(result, warnings=False), flush=True)
    if args.markdown:
        atomic_write_text(args.markdown, to_markdown(result))
    if args.json:
        atomic_write_json(args.json, {**result.to_dict(), "strict": bool(args.strict), "refused": refused})
    if refused:
        print("markerbench compare: error: --strict: the runs' configurations differ, so their numbers are not "
              "comparable:\n" + "\n".join(f"  - {d}" for d in result.config_differences), file=sys.stderr)
        return c.EXIT_USAGE
    return c.EXIT_OK if result.ok else EXIT_REGRESSION
