"""``markerbench sweep``: metric-vs-nuisance curves on synthetic-controlled (a built-in plugin)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from markerbench.hookspecs import hookimpl

DEFAULT_OUT = Path("reports/sweep")


@hookimpl
def register_commands(subparsers: Any) -> None:
    from markerbench.commands.cli import _positive_int, add_executor_arguments
    from markerbench.workflows.sweep import DEFAULT_CHUNK, DEFAULT_N, DEFAULT_TUNE_N

    p = subparsers.add_parser(
        "sweep", help="robustness sweep: metric-vs-nuisance curves per detector",
        description="Evaluate detectors on synthetic-controlled while one nuisance moves (blur, noise, scale, angle, "
                    "contrast, perspective), the others nominal; or the full grid with --grid.")
    p.add_argument("--detectors", default=None, help="comma-separated, or 'all' (default: every patch detector)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI:STEPS", required=True,
                   help="a nuisance and its values, e.g. blur=0:3:7 (repeatable; one curve per variable)")
    p.add_argument("--grid", action="store_true", help="run the full product of the --vary values")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                   help="fix a nuisance that is not varied, e.g. --set noise=2 (repeatable)")
    p.add_argument("--n", type=_positive_int, default=DEFAULT_N, help=f"test samples per point ({DEFAULT_N})")
    p.add_argument("--tune-n", type=_positive_int, default=DEFAULT_TUNE_N,
                   help=f"tune samples per point, thresholds chosen per point ({DEFAULT_TUNE_N})")
    p.add_argument("--seed", type=int, default=None, help="dataset seed (default: the standard seed)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--fps", action="store_true", help="also run a timing pass per point (off by default)")
    p.add_argument("--threads", type=_positive_int, default=None, help="thread budget")
    p.add_argument("--chunk-size", type=_positive_int, default=DEFAULT_CHUNK,
                   help=f"samples per chunk (= per Dask shard) ({DEFAULT_CHUNK})")
    p.add_argument("--quiet", action="store_true", help="no progress bars and no headline")
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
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
    argv = sys.argv[1:] if sys.argv and sys.argv[0].endswith("markerbench") else ["sweep"]
    res = run_sweep(detectors=args.detectors, vary=vary, grid=args.grid, fixed=fixed, n=args.n, tune_n=args.tune_n,
                    seed=args.seed, out=args.out, fps=args.fps, threads=args.threads, chunk_size=args.chunk_size,
                    executor=args.executor, address=args.address, progress=False if args.quiet else None,
                    command="markerbench " + " ".join(shlex.quote(a) for a in argv))
    if not args.quiet:
        for h in res.doc["headline"]:
            print(h["text"])
        print(f"\nWrote {args.out}/sweep.json, sweep.csv, report.md, plots/sweep_*.png")
    failed = [r for r in res.rows if r["status"] != "ok"]
    for r in failed:
        print(f"markerbench: detector {r['detector']} failed at {r['variable']}={r['value']}: {r['error']}",
              file=sys.stderr)
    return 1 if failed else 0
