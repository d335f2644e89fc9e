"""``markerbench compare BASE_DIR NEW_DIR``: metric deltas and the regression gate (exit 1).

The logic is in :mod:`markerbench.workflows.compare`. Throughput is gated as a ratio to
``--baseline``, chosen by the same rule as ``markerbench run`` (applied to BASE's
detectors), so that a run's own paired ratios are the ones compared.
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
                    "results.json). Exit 0: no regression; 1: a regression past tolerance; 2: bad input.",
        examples=["markerbench compare reports/reference reports/ci --retime --markdown reports/ci/compare.md",
                  "markerbench compare reports/before reports/after --rmse-rel 0.05 --baseline harris"])
    p.add_argument("base_dir", type=Path, metavar="BASE_DIR", help="the reference run folder (e.g. reports/reference)")
    p.add_argument("new_dir", type=Path, metavar="NEW_DIR", help="the run folder to check")
    p.add_argument("--rmse-rel", type=non_negative_float, default=d.rmse_rel,
                   help=f"allowed relative increase of rmse_px (default {d.rmse_rel:g}, i.e. +{d.rmse_rel * 100:g} "
                        "per cent)")
    p.add_argument("--f1-abs", type=non_negative_float, default=d.f1_abs,
                   help=f"allowed absolute drop of f1 (default {d.f1_abs:g})")
    p.add_argument("--fps-rel", type=non_negative_float, default=d.fps_rel,
                   help=f"allowed relative drop of fps / fps(baseline detector), same run (default {d.fps_rel:g})")
    c.add_baseline(p, "the detector throughput is measured against, in BASE's detectors")
    c.add_deprecated(p, "--baseline-detector", "--baseline", dest="baseline")
    p.add_argument("--allow-missing", action="store_true",
                   help="rows of BASE missing from NEW are a warning, not a regression")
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
    """``run``'s rule over a results document's detectors, in their order (None: no rows)."""
    from markerbench.running.throughput import choose_baseline

    rows = doc.get("results") or []
    names = dict.fromkeys(str(r.get("detector")) for r in rows)
    declared = {str(r.get("detector")) for r in rows if r.get("default_baseline")}
    return choose_baseline([_Named(n, n in declared) for n in names])  # type: ignore[list-item]


def cmd_compare(args: argparse.Namespace) -> int:
    """Compare, print the summary, write the optional files; exit 1 on a regression."""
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
              "allow_missing": args.allow_missing}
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
    print(to_text(result))
    for w in result.warnings:
        print(f"markerbench compare: warning: {w}", file=sys.stderr)
    if args.markdown:
        atomic_write_text(args.markdown, to_markdown(result))
    if args.json:
        atomic_write_json(args.json, result.to_dict())
    return c.EXIT_OK if result.ok else EXIT_REGRESSION
