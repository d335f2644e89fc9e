"""``markerbench sweep``: metric-vs-nuisance curves on synthetic-controlled (the logic: workflows/sweep.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from markerbench.commands import common as c
from markerbench.commands.argtypes import positive_int
from markerbench.hookspecs import hookimpl

DEFAULT_OUT = Path("reports/sweep")


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``sweep``."""
    from markerbench.workflows.sweep import DEFAULT_CHUNK, DEFAULT_N, DEFAULT_TUNE_N

    p = c.add_command(
        subparsers, "sweep", help="robustness sweep: metric-vs-nuisance curves per detector",
        description="Evaluate detectors on synthetic-controlled while one nuisance moves (blur, noise, scale, angle, "
                    "contrast, perspective), the others nominal; or the full grid with --grid. Timing (--fps) is "
                    "interleaved per point, with ratios to --baseline.",
        examples=["markerbench sweep --vary blur=0:3:7 --detectors shi-tomasi,corner-subpix",
                  "markerbench sweep --vary noise=0:30:4 --vary angle=0:45:4 --grid --set blur=1 --n 2000",
                  "markerbench sweep --vary contrast=0.2:1:5 --fps --out reports/sweep-contrast --quiet"])
    c.add_detectors(p, "comma-separated, or 'all' (default: every patch detector)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI:STEPS", required=True,
                   help="a nuisance and its values, e.g. blur=0:3:7 (repeatable; one curve per variable)")
    p.add_argument("--grid", action="store_true", help="run the full product of the --vary values")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                   help="fix a nuisance that is not varied, e.g. --set noise=2 (repeatable)")
    c.add_n(p, DEFAULT_N, f"test samples per point (default {DEFAULT_N})")
    c.add_tune_n(p, DEFAULT_TUNE_N, f"tune samples per point, thresholds chosen per point (default {DEFAULT_TUNE_N})")
    c.add_seed(p)
    c.add_out(p, DEFAULT_OUT)
    p.add_argument("--fps", action="store_true", help="also run a timing pass per point (off by default)")
    c.add_threads(p)
    p.add_argument("--chunk-size", type=positive_int, default=DEFAULT_CHUNK, metavar="N",
                   help=f"samples per chunk (= per Dask shard) (default {DEFAULT_CHUNK})")
    c.add_baseline(p, "with --fps: the detector throughput ratios are taken against")
    c.add_quiet(p, "no progress bars and no headline")
    c.add_executor_arguments(p)
    p.set_defaults(handler=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the sweep, print the headline (unless ``--quiet``); exit 1 if a point failed."""
    from markerbench.errors import UsageError
    from markerbench.plugins import get_registry
    from markerbench.workflows.sweep import DATASET, parse_vary, run_sweep

    options = get_registry().dataset_entry(DATASET).cls.options
    vary = [parse_vary(v, options) for v in args.vary]
    fixed = {}
    for item in args.fixed:
        k, sep, v = item.partition("=")
        if not sep or k not in options:
            raise UsageError(f"bad --set {item!r}: expected NAME=VALUE with NAME one of {', '.join(options)}")
        fixed[k] = options[k].coerce(DATASET, k, v)
    res = run_sweep(detectors=args.detectors, vary=vary, grid=args.grid, fixed=fixed, n=args.n, tune_n=args.tune_n,
                    seed=args.seed, out=args.out, fps=args.fps, threads=args.threads, chunk_size=args.chunk_size,
                    executor=args.executor, address=args.address, progress=False if args.quiet else None,
                    command=c.command_line(args), baseline=args.baseline)
    if not args.quiet:
        for h in res.doc["headline"]:
            print(h["text"])
        print(f"\nWrote {args.out}/sweep.json, sweep.csv, report.md, plots/sweep_*.png")
    failed = [r for r in res.rows if r["status"] != "ok"]
    for r in failed:
        print(f"markerbench: detector {r['detector']} failed at {r['variable']}={r['value']}: {r['error']}",
              file=sys.stderr)
    return c.EXIT_FAILED if failed else c.EXIT_OK
