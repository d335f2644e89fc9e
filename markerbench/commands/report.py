"""``markerbench report RUN_DIR``: recompute a run folder's metrics and reports from its predictions cache."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from markerbench.commands.common import EXIT_FAILED, EXIT_OK, add_command
from markerbench.commands.table import print_results_table
from markerbench.hookspecs import hookimpl


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``report``."""
    p = add_command(
        subparsers, "report", help="recompute metrics and reports of a run folder from its predictions cache",
        description="Re-score every row of a `markerbench run` folder from the predictions it cached (no detector "
                    "runs; timing figures are kept) and rewrite its results and reports, optionally with another "
                    "matching radius. Every cache is checked first: one that is missing, truncated, damaged, of "
                    "another run or of another sample count is refused, naming the file (exit 2); the folder is "
                    "rewritten as a whole, so a failure leaves it as it was.",
        examples=["markerbench report reports/latest",
                  "markerbench report reports/latest --radius 2",
                  "markerbench report reports/latest/robustness/synthetic-medium --all-figures"])
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a folder written by `markerbench run`")
    p.add_argument("--radius", type=float, default=None, help="re-match with another radius in px")
    p.add_argument("--all-figures", action="store_true",
                   help="draw every figure, also for a run that drew only its summary's (a robustness point)")
    p.set_defaults(handler=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    """Re-score and print the table; exit 1 if a row failed (bad input is a UsageError: exit 2)."""
    from markerbench.api import rescore
    from markerbench.errors import UsageError

    if not args.run_dir.is_dir():
        raise UsageError(f"{args.run_dir}: no such run folder")
    results = rescore(args.run_dir, radius=args.radius, all_figures=args.all_figures)
    print_results_table(results.rows)
    return EXIT_FAILED if results.failed else EXIT_OK
