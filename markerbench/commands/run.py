"""``markerbench run``: run detectors on a dataset and write the report (a thin layer over ``api.run``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from markerbench.commands import common as c
from markerbench.commands.argtypes import positive_int
from markerbench.commands.table import print_results_table
from markerbench.hookspecs import hookimpl
from markerbench.running.isolation import add_isolation_arguments, isolation_from_args

DEFAULT_OUT = Path("reports/latest")


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``run``."""
    from markerbench.api import DEFAULT_FRAME_N, DEFAULT_FRAME_TUNE_N, DEFAULT_N, DEFAULT_TUNE_N

    p = c.add_command(
        subparsers, "run", help="run detectors on a dataset and write a report",
        description="Choose each detector's threshold on the tune split, score it on the evaluated split, time it "
                    "(unless --no-fps), and write results.json, results.csv, report.md, report.html and plots/ "
                    "to --out. Exit 0: every detector ran; 1: one failed (its row says why); 2: bad usage.",
        examples=["markerbench run --detectors harris,corner-subpix --dataset synthetic-medium --n 4000",
                  "markerbench run --dataset folder:photos --strict --no-fps -O shi-tomasi-subpix.win_size=4",
                  "markerbench run --options reports/tuned/synthetic-easy.json --baseline harris --quiet"])
    c.add_detectors(p, "comma-separated names, or 'all' (default: every built-in patch detector)")
    p.add_argument("--dataset", default="synthetic-easy",
                   help="dataset name, or your own data as folder:DIR (images + annotations.csv or COCO "
                        "annotations.json) or video:FILE (+ a frame,x,y CSV beside it) (default: synthetic-easy)")
    c.add_dataset_options(p)
    p.add_argument("--split", default="test", choices=["train", "test"], help="split to evaluate (default: test)")
    c.add_n(p, None, f"samples of the split: patch datasets, half with a marker (default {DEFAULT_N:,}: the paper's "
                     f"16,000 + 16,000); frame datasets, frames (default {DEFAULT_FRAME_N}, at most the split)")
    c.add_tune_n(p, None, f"tune-split samples used to choose each threshold (default {DEFAULT_TUNE_N:,}; "
                          f"frames: {DEFAULT_FRAME_TUNE_N})")
    c.add_seed(p)
    c.add_out(p, DEFAULT_OUT)
    c.add_threads(p)
    p.add_argument("--no-fps", dest="fps", action="store_false", help="skip the timing pass")
    p.add_argument("--radius", type=float, default=4.0, help="matching radius in px (default: 4, the paper's)")
    p.add_argument("--timing-n", type=positive_int, default=512, metavar="N",
                   help="images in the timing pass (default 512)")
    p.add_argument("--repeats", type=positive_int, default=None, metavar="N",
                   help="timing rounds (interleaved, default 11) or repeats (sequential and frame datasets, "
                        "default 5); the median is reported")
    p.add_argument("--timing", choices=("interleaved", "sequential"), default="interleaved",
                   help="patch datasets: time every detector once per round, back to back, with throughput "
                        "ratios to --baseline taken within each round (interleaved, default), or one detector "
                        "after another (sequential)")
    c.add_baseline(p)
    c.add_detector_options(p)
    c.add_quiet(p, "no progress bars and no table")
    p.add_argument("--options", dest="options_file", type=Path, default=None, metavar="FILE",
                   help="options file from `markerbench tune`: its detectors also run as tuned variants")
    p.add_argument("--tuned-only", action="store_true", help="with --options: skip the default variants")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap resamples for confidence intervals and paired comparisons (0: none; 1000)")
    p.add_argument("--bootstrap-seed", type=int, default=0, metavar="N", help="seed of the bootstrap (default 0)")
    p.add_argument("--robustness", choices=("auto", "on", "off"), default="auto",
                   help="also run the same detectors on the fixed robustness conditions (blur, noise, low contrast, "
                        "perspective, synthetic-medium) and write robustness.md/json: auto (default) = only for a "
                        "plain `markerbench run` with no arguments, the main job")
    p.add_argument("--robustness-n", type=positive_int, default=None, metavar="N",
                   help="test samples per robustness condition (default 500; tune: half of it)")
    c.add_executor_arguments(p)
    add_isolation_arguments(p)
    p.set_defaults(handler=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    """Run, print the table (unless ``--quiet``) and name each failed detector on stderr."""
    from markerbench.api import run

    results = run(detectors=args.detectors, dataset=args.dataset, split=args.split, n=args.n, tune_n=args.tune_n,
                  seed=args.seed, out=args.out, threads=args.threads, fps=args.fps, radius=args.radius,
                  options=c.parse_options(args.option), progress=False if args.quiet else None,
                  timing_n=args.timing_n, repeats=args.repeats, executor=args.executor, address=args.address,
                  options_file=args.options_file, tuned_only=args.tuned_only, bootstrap=max(0, args.bootstrap),
                  bootstrap_seed=args.bootstrap_seed, timing=args.timing, baseline=args.baseline,
                  dataset_options=c.parse_dataset_options(args.dataset_option, args.strict),
                  command=c.command_line(args), **_isolation(args))
    if not args.quiet:
        print_results_table(results.rows)
        print(f"\nWrote {args.out}/results.json, results.csv, report.md, report.html, plots/")
    if any(r["status"] == "interrupted" for r in results.rows):
        return 130  # Ctrl-C: the finished rows are written, the rest say "interrupted"
    if args.robustness == "on" or (args.robustness == "auto" and not (getattr(args, "cli_argv", None) or [])[1:]):
        failed = _robustness(args, results)
        if failed:
            return c.EXIT_FAILED
    for r in results.failed:
        print(f"markerbench: detector {r['detector']} failed: {r['error']}", file=sys.stderr)
    return c.EXIT_FAILED if results.failed else c.EXIT_OK


def _isolation(args: argparse.Namespace) -> dict[str, Any]:
    """``api.run``'s isolation keywords from ``--in-process``, ``--time-limit`` and ``--memory-limit``."""
    iso = isolation_from_args(args)
    return {"in_process": not iso.enabled, "time_limit": iso.time_limit, "memory_limit": iso.memory_limit}


def _robustness(args: argparse.Namespace, results: Any) -> bool:
    """Run the robustness conditions with the run's detectors; print the table; True if a row failed."""
    from markerbench.workflows import robustness as rb

    n = args.robustness_n or rb.DEFAULT_N
    names = [r["detector"] for r in results.rows if r.get("variant") in (None, "default")]
    if not args.quiet:
        print(f"\nRobustness: {len(names)} detectors at {len(rb.CONDITIONS)} conditions, {n:,} samples each",
              file=sys.stderr)
    summary = rb.run_robustness(names, args.out, easy=results.doc, n=n, tune_n=max(1, n // 2),
                                threads=args.threads, progress=False if args.quiet else None)
    if not args.quiet:
        print()
        print(rb.to_markdown(summary))
        print(f"Wrote {args.out}/robustness.md, robustness.json, robustness/")
    return any(r["status"] != "ok" for cond in summary["conditions"] for r in cond["rows"])
