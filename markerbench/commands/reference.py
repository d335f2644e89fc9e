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
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from markerbench.commands import common as c
from markerbench.commands.argtypes import positive_int
from markerbench.commands.table import print_results_table
from markerbench.hookspecs import hookimpl

if TYPE_CHECKING:
    from markerbench.results import Results

#: The standard datasets, in order; those not registered (yet) are skipped.
STANDARD_DATASETS = ("synthetic-easy", "synthetic-medium", "synthetic-hard")
DEFAULT_OUT = Path("reports/reference")
# Sized for CI: about two minutes on two cores. Timing: 1024 images, 11 interleaved rounds, so
# that the throughput ratios the gate compares are stable (see README "Regression gate").
N, TUNE_N, TIMING_N, REPEATS = 4000, 2000, 1024, 11
# One thread: a multi-threaded detector loses more than a single-threaded baseline when
# other jobs take cores, so ratios measured with free threads move with the machine's load.
THREADS = 1


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``reference``."""
    p = c.add_command(
        subparsers, "reference", help="regenerate the CI-sized reference report (reports/reference)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
        examples=["markerbench reference",
                  "markerbench reference --out reports/ci --quiet",
                  "markerbench reference --datasets synthetic-easy --detectors harris,corner-subpix --n 1000 --no-fps"])
    c.add_out(p, DEFAULT_OUT)
    p.add_argument("--datasets", default=None, metavar="NAME[,NAME...]",
                   help=f"comma-separated (default: the standard ones registered: {', '.join(STANDARD_DATASETS)})")
    c.add_detectors(p, "comma-separated (default: every patch detector)")
    c.add_n(p, N, f"test samples per dataset (default {N})")
    c.add_tune_n(p, TUNE_N, f"tune samples per dataset (default {TUNE_N})")
    p.add_argument("--timing-n", type=positive_int, default=TIMING_N, metavar="N",
                   help=f"timing images (default {TIMING_N})")
    p.add_argument("--repeats", type=positive_int, default=REPEATS, metavar="N",
                   help=f"interleaved timing rounds (default {REPEATS})")
    c.add_threads(p, THREADS, f"thread budget (default {THREADS}: one thread per detector, so throughput ratios do "
                              "not depend on how many cores other jobs leave free)")
    p.add_argument("--no-fps", dest="fps", action="store_false", help="skip the timing passes")
    c.add_baseline(p)
    c.add_quiet(p, "no progress bars and no table")
    c.add_executor_arguments(p)
    p.set_defaults(handler=cmd_reference)


def standard_datasets(registry: Any) -> list[str]:
    """The standard datasets that are registered, in order."""
    return [d for d in STANDARD_DATASETS if d in registry.datasets]


def make_reference(out: Path | None, datasets: Sequence[str] | None = None, detectors: Any = None, n: int = N,
                   tune_n: int = TUNE_N, timing_n: int = TIMING_N, repeats: int = REPEATS, threads: int | None = THREADS,
                   fps: bool = True, executor: Any = None, address: str | None = None, progress: bool | None = None,
                   command: str | None = None, baseline: str | None = None) -> Results:
    """Run every dataset and merge the runs into one results document (written to ``out``).

    ``baseline``: the detector throughput ratios are taken against; None: ``run``'s rule
    (corner-subpix when it runs, else the first detector)."""
    from markerbench.api import run
    from markerbench.plugins import get_registry
    from markerbench.results import Results
    from markerbench.running.executors import make_executor
    from markerbench.running.runner import TIMING_WHERE, RunSettings
    from markerbench.running.throughput import WORKLOAD_NOTE, choose_baseline, interleaved_timing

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
                baseline = choose_baseline(dets, baseline)  # the same detectors on every dataset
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
    doc["config"].update(fps=fps, timing_n=timing_n, repeats=repeats, baseline_detector=baseline if fps else None)
    doc["protocol"] = {**docs[0]["protocol"],
                       "negatives": "half of each split: random crops of real photos without markers plus constant "
                                    "images (manifests in datasets/)",
                       "timing": (f"separate pass after accuracy, interleaved: {repeats} rounds, each timing every "
                                  f"detector once back to back on the same {timing_n} test images after one warm-up "
                                  f"({WORKLOAD_NOTE}); "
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
    """Make the reference, print its table (unless ``--quiet``); exit 1 if a row failed."""
    results = make_reference(args.out, datasets=c.split_names(args.datasets), detectors=args.detectors, n=args.n,
                             tune_n=args.tune_n, timing_n=args.timing_n, repeats=args.repeats, threads=args.threads,
                             fps=args.fps, executor=args.executor, address=args.address,
                             progress=False if args.quiet else None, command=c.command_line(args),
                             baseline=args.baseline)
    if not args.quiet:
        print_results_table(results.rows)
        print(f"\nWrote {args.out}/results.json, results.csv, report.md, report.html, plots/")
    for r in results.failed:
        print(f"markerbench: detector {r['detector']} failed on {r['dataset']}: {r['error']}", file=sys.stderr)
    return c.EXIT_FAILED if results.failed else c.EXIT_OK
