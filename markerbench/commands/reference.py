"""``markerbench reference``: the CI-sized reference report, in one command.

Every built-in patch detector on each standard dataset, merged into one run folder
(results.json, results.csv, report.md, report.html, plots/). ``reports/reference/`` is
this command's output with the defaults, committed; CI reruns it into a temporary
folder and gates with ``markerbench compare reports/reference NEW``. A detector or
dataset added later just adds rows (new rows are never a regression); regenerate the
committed folder when that is meant to be the new reference.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any, Sequence

from markerbench.hookspecs import hookimpl

#: The standard datasets, in order; those not registered (yet) are skipped.
STANDARD_DATASETS = ("synthetic-easy", "synthetic-medium", "synthetic-hard")
DEFAULT_OUT = Path("reports/reference")
# Sized for CI: about two minutes on two cores. Timing: 1024 images, 11 interleaved rounds, so
# that the throughput ratios the gate compares are stable (see README "Regression gate").
N, TUNE_N, TIMING_N, REPEATS = 4000, 2000, 1024, 11
BASELINE = "shi-tomasi"  # the detector every throughput ratio is taken against
# One thread: a multi-threaded detector loses more than a single-threaded baseline when
# other jobs take cores, so ratios measured with free threads move with the machine's load.
THREADS = 1


@hookimpl
def register_commands(subparsers: Any) -> None:
    from markerbench.commands.cli import _positive_int, add_executor_arguments

    p = subparsers.add_parser("reference", help="regenerate the CI-sized reference report (reports/reference)",
                              description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--datasets", default=None,
                   help=f"comma-separated (default: the standard ones registered: {', '.join(STANDARD_DATASETS)})")
    p.add_argument("--detectors", default=None, help="comma-separated (default: every patch detector)")
    p.add_argument("--n", type=_positive_int, default=N, help=f"test samples per dataset (default {N})")
    p.add_argument("--tune-n", type=_positive_int, default=TUNE_N, help=f"tune samples (default {TUNE_N})")
    p.add_argument("--timing-n", type=_positive_int, default=TIMING_N, help=f"timing images (default {TIMING_N})")
    p.add_argument("--repeats", type=_positive_int, default=REPEATS, help=f"timing repeats (default {REPEATS})")
    p.add_argument("--threads", type=_positive_int, default=THREADS,
                   help=f"thread budget (default {THREADS}: one thread per detector, so throughput ratios do not "
                        "depend on how many cores other jobs leave free)")
    p.add_argument("--no-fps", dest="fps", action="store_false", help="skip the timing passes")
    p.add_argument("--quiet", action="store_true", help="no progress bars and no table")
    add_executor_arguments(p)
    p.set_defaults(handler=cmd_reference, argv0=None)


def standard_datasets(registry: Any) -> list[str]:
    return [d for d in STANDARD_DATASETS if d in registry.datasets]


def make_reference(out: Path | None, datasets: Sequence[str] | None = None, detectors: Any = None, n: int = N,
                   tune_n: int = TUNE_N, timing_n: int = TIMING_N, repeats: int = REPEATS, threads: int | None = THREADS,
                   fps: bool = True, executor: Any = None, address: str | None = None, progress: bool | None = None,
                   command: str | None = None, baseline: str = BASELINE):
    """Run every dataset and merge the runs into one results document (written to ``out``)."""
    from markerbench.api import run
    from markerbench.running.executors import make_executor
    from markerbench.plugins import get_registry
    from markerbench.results import Results
    from markerbench.running.runner import TIMING_WHERE, RunSettings
    from markerbench.running.throughput import interleaved_timing

    registry = get_registry()
    names = list(datasets) if datasets else standard_datasets(registry)
    docs, errors = [], {}
    ex = make_executor(executor, address)
    try:
        for name in names:
            # Accuracy first (on the executor), then interleaved timing here (throughput.py).
            res = run(detectors=detectors, dataset=name, n=n, tune_n=tune_n, threads=threads, fps=False,
                      progress=progress, executor=ex, command=command, bootstrap=0)
            if fps:
                dets = [registry.build_detector(r["detector"], **(r.get("options") or {})) for r in res.rows]
                settings = RunSettings(split="test", timing_n=timing_n, repeats=repeats, threads=threads)
                interleaved_timing(dets, res.rows, registry.build_dataset(name), settings, baseline, rounds=repeats)
            docs.append(res.doc)
            errors.update(res.errors)
    finally:
        if ex is not executor:
            ex.close()
    doc = dict(docs[0])
    doc["config"] = {**docs[0]["config"], "kind": "reference", "dataset": None, "datasets": names,
                     "detectors": sorted({d for x in docs for d in x["config"]["detectors"]})}
    doc["datasets"] = [d for x in docs for d in x["datasets"]]
    doc["results"] = [r for x in docs for r in x["results"]]
    doc["config"].update(fps=fps, timing_n=timing_n, repeats=repeats, baseline_detector=baseline)
    doc["protocol"] = {**docs[0]["protocol"],
                       "negatives": "half of each split: random crops of real photos without markers plus constant "
                                    "images (manifests in datasets/)",
                       "timing": (f"separate pass after accuracy, interleaved: {repeats} rounds, each timing every "
                                  f"detector once back to back on the same {timing_n} test images after one warm-up; "
                                  "fps_single/fps_batch are medians over rounds; fps_single_ratio/fps_batch_ratio the "
                                  f"median over rounds of the ratio to {baseline} timed in the same round (what "
                                  "`markerbench compare` gates)") if fps else "no timing pass (--no-fps)",
                       "where_measured": docs[0]["protocol"].get("where_measured", "").split("; timing")[0]
                       + f"; timing: {TIMING_WHERE} (after the accuracy passes)"}
    results = Results(doc, errors)
    if out is not None:
        results.write(out)
    return results


def cmd_reference(args: argparse.Namespace) -> int:
    from markerbench.commands.cli import _print_table

    argv = sys.argv[1:] if sys.argv and sys.argv[0].endswith("markerbench") else ["reference"]
    results = make_reference(args.out, datasets=[s.strip() for s in args.datasets.split(",")] if args.datasets
                             else None, detectors=args.detectors, n=args.n, tune_n=args.tune_n,
                             timing_n=args.timing_n, repeats=args.repeats, threads=args.threads, fps=args.fps,
                             executor=args.executor, address=args.address,
                             progress=False if args.quiet else None,
                             command="markerbench " + " ".join(shlex.quote(a) for a in argv))
    if not args.quiet:
        _print_table(results.rows)
        print(f"\nWrote {args.out}/results.json, results.csv, report.md, report.html, plots/")
    for r in results.failed:
        print(f"markerbench: detector {r['detector']} failed on {r['dataset']}: {r['error']}", file=sys.stderr)
    return 1 if results.failed else 0
