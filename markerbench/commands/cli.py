"""The ``markerbench`` command line: a thin layer over :mod:`markerbench.api`.

Exit codes: 0 success; 1 the run finished but a detector or check failed; 2 bad usage
or bad input.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Sequence

from markerbench import __version__
from markerbench.commands.argtypes import positive_int as _positive_int
from markerbench.api import DEFAULT_FRAME_N, DEFAULT_FRAME_TUNE_N, DEFAULT_N, DEFAULT_TUNE_N
from markerbench.errors import MarkerbenchError, UsageError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
DEFAULT_OUT = Path("reports/latest")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 already; keep it one line
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"markerbench: error: {message}\n")


def _parse_options(items: Sequence[str]) -> dict[str, dict[str, str]]:
    """``-O harris.k=0.05`` -> {"harris": {"k": "0.05"}} (values coerced by each detector)."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        det, dot, opt = key.partition(".")
        if not (sep and dot and det and opt):
            raise UsageError(f"bad option {item!r}: expected DETECTOR.OPTION=VALUE, e.g. harris.k=0.05")
        out.setdefault(det, {})[opt] = value
    return out


def _parse_dataset_options(items: Sequence[str], strict: bool = False) -> dict[str, str | bool]:
    """``-D tune_on_test=true`` -> {"tune_on_test": "true"} (values coerced by the dataset); ``--strict``."""
    out: dict[str, str | bool] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not (sep and key.strip()):
            raise UsageError(f"bad dataset option {item!r}: expected KEY=VALUE, e.g. -D tune_on_test=true")
        out[key.strip()] = value
    if strict:
        out["strict"] = True
    return out


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="markerbench", description="Compare detectors of fiducial-marker centres.")
    p.add_argument("--version", action="version", version=f"markerbench {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    ls = sub.add_parser("list", help="list detectors and datasets with the plugin providing each")
    ls.add_argument("--json", action="store_true", help="machine-readable output")

    r = sub.add_parser("run", help="run detectors on a dataset and write a report")
    r.add_argument("--detectors", default=None,
                   help="comma-separated names, or 'all' (default: every built-in patch detector)")
    r.add_argument("--dataset", default="synthetic-easy",
                   help="dataset name, or your own data as folder:DIR (images + annotations.csv or COCO "
                        "annotations.json) or video:FILE (+ a frame,x,y CSV beside it) (default: synthetic-easy)")
    r.add_argument("-D", "--dataset-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a dataset option, e.g. -D tune_on_test=true or -D origin=corner (repeatable)")
    r.add_argument("--strict", action="store_true",
                   help="user data (folder:, video:, real-*): stop at the first problem in the data instead of "
                        "skipping bad samples")
    r.add_argument("--split", default="test", choices=["train", "test"], help="split to evaluate (default: test)")
    r.add_argument("--n", type=_positive_int, default=None,
                   help=f"samples of the split: patch datasets, half with a marker (default {DEFAULT_N:,}: the paper's "
                        f"16,000 + 16,000); frame datasets, frames (default {DEFAULT_FRAME_N}, at most the split)")
    r.add_argument("--tune-n", type=_positive_int, default=None,
                   help=f"tune-split samples used to choose each threshold (default {DEFAULT_TUNE_N:,}; "
                        f"frames: {DEFAULT_FRAME_TUNE_N})")
    r.add_argument("--seed", type=int, default=None, help="dataset seed (default: the standard seed)")
    r.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    r.add_argument("--threads", type=_positive_int, default=None, help="thread budget for OpenCV and detectors")
    r.add_argument("--no-fps", dest="fps", action="store_false", help="skip the timing pass")
    r.add_argument("--radius", type=float, default=4.0, help="matching radius in px (default: 4, the paper's)")
    r.add_argument("--timing-n", type=_positive_int, default=512, help="images in the timing pass (512)")
    r.add_argument("--repeats", type=_positive_int, default=None,
                   help="timing rounds (interleaved, default 11) or repeats (sequential and frame datasets, "
                        "default 5); the median is reported")
    r.add_argument("--timing", choices=("interleaved", "sequential"), default="interleaved",
                   help="patch datasets: time every detector once per round, back to back, with throughput "
                        "ratios to --baseline taken within each round (interleaved, default), or one detector "
                        "after another (sequential)")
    r.add_argument("--baseline", default=None, metavar="DETECTOR",
                   help="the detector throughput ratios are taken against (default: corner-subpix when it "
                        "runs, else the first detector)")
    r.add_argument("-O", "--option", action="append", default=[], metavar="DET.KEY=VALUE",
                   help="a detector option, e.g. -O corner-subpix.win_size=4 (repeatable)")
    r.add_argument("--quiet", action="store_true", help="no progress bars and no table")
    r.add_argument("--options", dest="options_file", type=Path, default=None, metavar="FILE",
                   help="options file from `markerbench tune`: its detectors also run as tuned variants")
    r.add_argument("--tuned-only", action="store_true", help="with --options: skip the default variants")
    r.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap resamples for confidence intervals and paired comparisons (0: none; 1000)")
    r.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    add_executor_arguments(r)

    c = sub.add_parser("check-plugin", help="run the detector contract checks on a detector or a plugin's detectors")
    c.add_argument("name", help="a detector name, or a plugin distribution name (all its detectors)")

    rep = sub.add_parser("report", help="recompute metrics and reports of a run folder from its predictions cache")
    rep.add_argument("run_dir", type=Path)
    rep.add_argument("--radius", type=float, default=None, help="re-match with another radius")
    _plugin_commands(sub)
    return p


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """``--executor local|dask`` and ``--address HOST:PORT`` (run, sweep, reference)."""
    p.add_argument("--executor", choices=["local", "dask"], default=None,
                   help="where accuracy passes run: local (in-process, default) or dask; timing always in-process")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="Dask scheduler to use (with --executor dask; without it a LocalCluster is started)")


def _plugin_commands(sub: Any) -> None:
    """Subcommands contributed by plugins (``register_commands``): train, export, ..."""
    from markerbench.plugins import get_registry

    try:
        get_registry().pm.hook.register_commands(subparsers=sub)
    except Exception as exc:  # a plugin's broken command must not disable the CLI
        print(f"markerbench: warning: a plugin failed to add its commands: {exc}", file=sys.stderr)


def cmd_list(args: argparse.Namespace) -> int:
    from markerbench.plugins import get_registry

    reg = get_registry()
    detectors = [{"name": n, "plugin": e.plugin.name, "version": e.plugin.version, "modes": sorted(e.cls.modes),
                  "oracle": e.cls.oracle, "raw_input": e.cls.raw_input, "description": e.cls.description,
                  "options": {k: o.describe() for k, o in e.cls.options.items()}}
                 for n, e in sorted(reg.detectors.items())]
    datasets = [{"name": n, "plugin": e.plugin.name, "version": e.plugin.version, "dataset_version": e.cls.version,
                 "mode": e.cls.mode, "description": e.cls.description} for n, e in sorted(reg.datasets.items())]
    problems = [{"error": str(p), "traceback": getattr(p, "traceback_text", "")} for p in reg.problems]
    if args.json:
        print(json.dumps({"detectors": detectors, "datasets": datasets, "problems": problems}, indent=2))
    else:
        print("Detectors:")
        for d in detectors:
            flag = " [oracle]" if d["oracle"] else ""
            print(f"  {d['name']:<24} {','.join(d['modes']):<11} {d['plugin']} {d['version']}{flag}  {d['description']}")
        print("Datasets:")
        for d in datasets:
            print(f"  {d['name']:<24} {d['mode']:<11} {d['plugin']} {d['version']} (v{d['dataset_version']})  "
                  f"{d['description']}")
        for p in problems:
            print(f"Problem: {p['error']}", file=sys.stderr)
            if p["traceback"]:
                print(p["traceback"], file=sys.stderr)
    return EXIT_OK


def _print_table(rows: list[dict[str, Any]]) -> None:
    def f(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    # The paired ratio (interleaved timing) says more than two absolute rates taken apart.
    bases = {r.get("fps_ratio_baseline") for r in rows if r.get("fps_batch_ratio") is not None}
    ratio = len(bases) == 1
    print(f"{'detector':<30} {'rmse_axis':>9} {'rmse':>7} {'F1':>6} {'acc':>6} {'fps_single':>11} {'fps_batch':>10}"
          + (f" {'x base':>7}" if ratio else "") + "  status")
    for r in rows:
        name = str(r.get("display_name") or r["detector"]) + (" (oracle)" if r.get("oracle") else "")
        print(f"{name:<30} {f(r['rmse_axis_px'], '.4f'):>9} {f(r['rmse_px'], '.3f'):>7} {f(r['f1'], '.3f'):>6} "
              f"{f(r['accuracy'], '.3f'):>6} {f(r['fps_single'], ',.0f'):>11} {f(r['fps_batch'], ',.0f'):>10}"
              + (f" {f(r.get('fps_batch_ratio'), '.2f'):>7}" if ratio else "") + "  "
              f"{r['status']}{': ' + r['error'] if r['error'] else ''}")
    if ratio:
        print(f"x base: fps_batch / {bases.pop()}'s, median over interleaved rounds (the same round each time)")


def cmd_run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from markerbench.api import run

    results = run(detectors=args.detectors, dataset=args.dataset, split=args.split, n=args.n, tune_n=args.tune_n,
                  seed=args.seed, out=args.out, threads=args.threads, fps=args.fps, radius=args.radius,
                  options=_parse_options(args.option), progress=False if args.quiet else None,
                  timing_n=args.timing_n, repeats=args.repeats, executor=args.executor, address=args.address,
                  options_file=args.options_file, tuned_only=args.tuned_only, bootstrap=max(0, args.bootstrap),
                  bootstrap_seed=args.bootstrap_seed, timing=args.timing, baseline=args.baseline,
                  dataset_options=_parse_dataset_options(args.dataset_option, args.strict),
                  command="markerbench " + " ".join(shlex.quote(a) for a in argv))
    if not args.quiet:
        _print_table(results.rows)
        print(f"\nWrote {args.out}/results.json, results.csv, report.md, report.html, plots/")
    for r in results.failed:
        print(f"markerbench: detector {r['detector']} failed: {r['error']}", file=sys.stderr)
    return EXIT_FAILED if results.failed else EXIT_OK


def cmd_check_plugin(args: argparse.Namespace) -> int:
    from markerbench.plugins import get_registry
    from markerbench.testing.checks import run_checks

    reg = get_registry()
    names = [n for n, e in sorted(reg.detectors.items()) if e.plugin.name == args.name]
    if not names:
        reg.detector_entry(args.name)  # raises UsageError listing the known names
        names = [args.name]
    failed = 0
    for name in names:
        for res in run_checks(lambda name=name: reg.build_detector(name)):
            print(f"{'PASS' if res.passed else 'FAIL'}  {name:<24} {res.name:<22} {res.message}")
            failed += not res.passed
    print(f"{failed} failed" if failed else "all checks passed")
    return EXIT_FAILED if failed else EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from markerbench.api import rescore

    results = rescore(args.run_dir, radius=args.radius)
    _print_table(results.rows)
    return EXIT_FAILED if results.failed else EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            return cmd_list(args)
        if args.command == "run":
            return cmd_run(args, argv)
        if args.command == "check-plugin":
            return cmd_check_plugin(args)
        if args.command == "report":
            return cmd_report(args)
        if hasattr(args, "handler"):
            return int(args.handler(args))
    except UsageError as exc:
        print(f"markerbench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MarkerbenchError as exc:
        print(f"markerbench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("markerbench: interrupted", file=sys.stderr)
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
