"""``markerbench tune``: search each detector's declared options on the tune split.

A built-in plugin (``register_commands``); the logic is in :mod:`markerbench.tuning`.
Then ``markerbench run --options FILE`` runs the tuned variants beside the defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from markerbench.commands.argtypes import positive_int as _positive_int
from markerbench.hookspecs import hookimpl


@hookimpl
def register_commands(subparsers: Any) -> None:
    from markerbench.workflows.tuning import DEFAULT_BUDGET, DEFAULT_F1_TOLERANCE, DEFAULT_TUNE_N

    p = subparsers.add_parser(
        "tune", help="search detector options on the tune split; write an options file for `run --options`",
        description="Grid or seeded random search over each detector's declared option ranges (Option.search), "
                    "on the tune split only: half A of the first --tune-n samples picks the threshold, half B "
                    "scores (max F1, ties within --f1-tolerance broken by lower RMSE). The test split is never "
                    "read. Writes the best options per detector to --out.")
    p.add_argument("--detectors", default=None,
                   help="comma-separated names (default: every non-oracle detector with declared search ranges)")
    p.add_argument("--dataset", default="synthetic-easy", help="dataset name (default: synthetic-easy)")
    p.add_argument("--seed", type=int, default=None, help="dataset seed (default: the standard seed)")
    p.add_argument("--budget", type=_positive_int, default=DEFAULT_BUDGET,
                   help=f"configurations tried per detector, the defaults included (default {DEFAULT_BUDGET}); "
                        "the whole grid when it is no larger")
    p.add_argument("--tune-n", type=_positive_int, default=DEFAULT_TUNE_N,
                   help=f"tune-split samples used, split into halves A and B (default {DEFAULT_TUNE_N:,})")
    p.add_argument("--search-seed", type=int, default=0, help="seed of the random search (default 0)")
    p.add_argument("--f1-tolerance", type=float, default=DEFAULT_F1_TOLERANCE,
                   help=f"F1 within this of the best counts as tied; lower RMSE wins (default {DEFAULT_F1_TOLERANCE})")
    p.add_argument("--radius", type=float, default=4.0, help="matching radius in px (default 4)")
    p.add_argument("--threads", type=_positive_int, default=None, help="thread budget for OpenCV and detectors")
    p.add_argument("--out", type=Path, default=None,
                   help="options file to write (default: reports/tuned/<dataset>.json)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(handler=cmd_tune)


def cmd_tune(args: argparse.Namespace) -> int:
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
    return 0
