"""``markerbench compare BASE_DIR NEW_DIR``: metric deltas and the regression gate (exit 1).

A built-in plugin (``register_commands``); the logic is in :mod:`markerbench.compare`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from markerbench.hookspecs import hookimpl

EXIT_OK, EXIT_REGRESSION = 0, 1


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


@hookimpl
def register_commands(subparsers: Any) -> None:
    from markerbench.workflows.compare import Tolerances

    d = Tolerances()
    p = subparsers.add_parser(
        "compare", help="compare two run folders; exit 1 on a regression past tolerance",
        description="Per detector and dataset, the deltas of every metric between two run folders (each holding "
                    "results.json). Exit 0: no regression; 1: a regression past tolerance; 2: bad input.")
    p.add_argument("base_dir", type=Path, help="the reference run folder (e.g. reports/reference)")
    p.add_argument("new_dir", type=Path, help="the run folder to check")
    p.add_argument("--rmse-rel", type=_fraction, default=d.rmse_rel,
                   help=f"allowed relative increase of rmse_px (default {d.rmse_rel:g}, i.e. +{d.rmse_rel * 100:g} per cent)")
    p.add_argument("--f1-abs", type=_fraction, default=d.f1_abs,
                   help=f"allowed absolute drop of f1 (default {d.f1_abs:g})")
    p.add_argument("--fps-rel", type=_fraction, default=d.fps_rel,
                   help=f"allowed relative drop of fps / fps(baseline detector), same run (default {d.fps_rel:g})")
    p.add_argument("--baseline-detector", default=d.baseline_detector,
                   help=f"the detector throughput is measured against (default {d.baseline_detector})")
    p.add_argument("--allow-missing", action="store_true",
                   help="rows of BASE missing from NEW are a warning, not a regression")
    p.add_argument("--retime", action="store_true",
                   help="re-time rows whose only regression is throughput (with the baseline, in this process); "
                        "such a regression stands only if the fresh ratio is past tolerance too")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE", help="also write the comparison as Markdown")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the comparison as JSON")
    p.set_defaults(handler=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from markerbench.workflows.compare import Tolerances, compare, to_markdown, to_text
    from markerbench.errors import UsageError
    from markerbench.io import atomic_write_json, atomic_write_text
    from markerbench.results import Results

    for d in (args.base_dir, args.new_dir):
        if not d.is_dir():
            raise UsageError(f"{d}: no such run folder")
    base, new = Results.load(args.base_dir), Results.load(args.new_dir)
    tol = Tolerances(rmse_rel=args.rmse_rel, f1_abs=args.f1_abs, fps_rel=args.fps_rel,
                     baseline_detector=args.baseline_detector, allow_missing=args.allow_missing)
    result = compare(base.doc, new.doc, tol)
    if args.retime:
        from markerbench.workflows.compare import confirm_fps
        from markerbench.running.retime import fps_only_rows, retime

        keys = fps_only_rows(result)
        if keys:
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
    return EXIT_OK if result.ok else EXIT_REGRESSION
