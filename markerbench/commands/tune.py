"""``markerbench tune``: search each detector's declared options on the tune split.

The logic is in :mod:`markerbench.workflows.tuning`. Then ``markerbench run --options
FILE`` runs the tuned variants beside the defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from markerbench.commands import common as c
from markerbench.commands.argtypes import positive_int
from markerbench.hookspecs import hookimpl


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``tune``."""
    from markerbench.workflows.tuning import DEFAULT_BUDGET, DEFAULT_F1_TOLERANCE, DEFAULT_TUNE_N

    p = c.add_command(
        subparsers, "tune", help="search detector options on the tune split; write an options file for `run --options`",
        description="Grid or seeded random search over each detector's declared option ranges (Option.search), "
                    "on the tune split only: half A of the first --tune-n samples picks the threshold, half B "
                    "scores (max F1, ties within --f1-tolerance broken by lower RMSE). The test split is never "
                    "read. Writes the best options per detector to --out.",
        examples=["markerbench tune --detectors harris,corner-subpix --dataset synthetic-medium",
                  "markerbench tune --budget 16 --tune-n 2000 --out reports/tuned/quick.json --quiet",
                  "markerbench run --options reports/tuned/synthetic-medium.json --dataset synthetic-medium"])
    c.add_detectors(p, "comma-separated names (default: every non-oracle detector with declared search ranges)")
    p.add_argument("--dataset", default="synthetic-easy", help="dataset name (default: synthetic-easy)")
    c.add_seed(p)
    p.add_argument("--budget", type=positive_int, metavar="N", default=DEFAULT_BUDGET,
                   help=f"configurations tried per detector, the defaults included (default {DEFAULT_BUDGET}); "
                        "the whole grid when it is no larger")
    c.add_tune_n(p, DEFAULT_TUNE_N, f"tune-split samples used, split into halves A and B (default {DEFAULT_TUNE_N:,})")
    p.add_argument("--search-seed", type=int, default=0, metavar="N", help="seed of the random search (default 0)")
    p.add_argument("--f1-tolerance", type=float, default=DEFAULT_F1_TOLERANCE,
                   help=f"F1 within this of the best counts as tied; lower RMSE wins (default {DEFAULT_F1_TOLERANCE})")
    p.add_argument("--radius", type=float, default=4.0, help="matching radius in px (default 4)")
    c.add_threads(p)
    c.add_out(p, None, "options file to write", shown_default="reports/tuned/<dataset>.json")
    c.add_quiet(p, "no progress lines")
    p.set_defaults(handler=cmd_tune)


def cmd_tune(args: argparse.Namespace) -> int:
    """Search, write the options file and print the default-vs-best table."""
    from markerbench.workflows.tuning import tune

    out = args.out or Path("reports/tuned") / f"{args.dataset}.json"
    say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    doc = tune(detectors=args.detectors, dataset=args.dataset, seed=args.seed, budget=args.budget,
               tune_n=args.tune_n, search_seed=args.search_seed, radius=args.radius,
               f1_tolerance=args.f1_tolerance, out=out, progress=say, threads=args.threads)
    scores = doc["search"]["scores"]
    print(f"{'detector':<24} {'configs':>7} {'F1 def':>7} {'F1 best':>7} {'RMSE def':>9} {'RMSE best':>9}  options")

    def f(x: Any, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    for name, s in scores.items():
        d, b = s["default"], s["best"]
        print(f"{name:<24} {s['evaluated']:>7} {f(d.get('f1'), '.4f'):>7} {f(b.get('f1'), '.4f'):>7} "
              f"{f(d.get('rmse_px'), '.4f'):>9} {f(b.get('rmse_px'), '.4f'):>9}  {doc['detectors'][name] or '(defaults)'}")
    print(f"\nScores are on half B of the tune split. Wrote {out}; apply it with "
          f"`markerbench run --options {out} --dataset {doc['dataset']}`")
    return c.EXIT_OK
