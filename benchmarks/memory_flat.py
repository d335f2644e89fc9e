"""Peak memory of long runs: a 1,000,000-patch run must use about as much as a 10,000 one.

    python benchmarks/memory_flat.py [--detector shi-tomasi] [--small 10000] [--big 1000000]
                                     [--max-ratio 1.25] [--bootstrap 1000]

Each run is `markerbench run --detectors DET --no-fps --n N --out TMP` in its own process,
as a user runs it: the bootstrap (``--bootstrap`` resamples), the coverage fields and the
error analysis are on. The peak resident set size (ru_maxrss of that child) and wall time
are printed for both, then the ratio big / small.

Exit status: 0 when the ratio is at most ``--max-ratio``, 1 above it (so CI can gate on
it), 2 when a run failed. A CI-sized check: ``--small 10000 --big 200000``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from typing import Sequence

DEFAULT_MAX_RATIO = 1.25


class RunFailed(RuntimeError):
    """A benchmarked `markerbench run` exited with an error."""


def peak_rss_mib(argv: list[str]) -> tuple[float, float]:
    """(peak RSS in MiB, wall time in s) of the command ``argv`` run as a child process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RunFailed(f"command failed: {' '.join(argv)}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t0  # Linux reports KiB


def run_argv(detector: str, n: int, out: str, bootstrap: int) -> list[str]:
    """The `markerbench run` command line measured for ``n`` patches."""
    return [sys.executable, "-m", "markerbench", "run", "--detectors", detector, "--no-fps", "--quiet",
            "--n", str(n), "--bootstrap", str(bootstrap), "--out", out]


def gate(small_mib: float, big_mib: float, max_ratio: float) -> tuple[float, int]:
    """(big / small, exit status: 0 within ``max_ratio``, 1 above it)."""
    ratio = big_mib / small_mib
    return ratio, int(ratio > max_ratio)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detector", default="shi-tomasi")
    ap.add_argument("--small", type=int, default=10_000, help="patches of the reference run (default 10,000)")
    ap.add_argument("--big", type=int, default=1_000_000, help="patches of the long run (default 1,000,000)")
    ap.add_argument("--max-ratio", type=float, default=DEFAULT_MAX_RATIO,
                    help=f"exit 1 when big/small peak RSS exceeds this (default {DEFAULT_MAX_RATIO})")
    ap.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples of both runs (default 1000)")
    args = ap.parse_args(argv)
    peaks: list[float] = []
    for n in (args.small, args.big):
        with tempfile.TemporaryDirectory() as tmp:
            try:
                peak, wall = peak_rss_mib(run_argv(args.detector, n, tmp, args.bootstrap))
            except RunFailed as exc:
                print(exc, file=sys.stderr)
                return 2
        peaks.append(peak)
        print(f"n={n:>9,}: peak RSS {peak:7.1f} MiB, wall {wall:6.1f} s", flush=True)
    ratio, status = gate(peaks[0], peaks[1], args.max_ratio)
    verdict = "ok" if status == 0 else "FAIL"
    print(f"peak RSS ratio {args.big:,} / {args.small:,} patches: {ratio:.3f} (max {args.max_ratio:.2f}: {verdict})")
    return status


if __name__ == "__main__":
    sys.exit(main())
