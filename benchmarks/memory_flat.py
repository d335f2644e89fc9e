"""Peak memory of long runs: a 1,000,000-patch run must use about as much as a 10,000 one.

    python benchmarks/memory_flat.py [--detector shi-tomasi] [--big 1000000] [--small 10000]

Each run is `markerbench run --detectors DET --no-fps --n N` in its own process; the
peak resident set size (ru_maxrss of that child) is printed for both, with their ratio.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time


def peak_rss_mib(argv: list[str]) -> tuple[float, float]:
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"command failed: {' '.join(argv)}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t0  # Linux reports KiB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detector", default="shi-tomasi")
    ap.add_argument("--big", type=int, default=1_000_000)
    ap.add_argument("--small", type=int, default=10_000)
    args = ap.parse_args()
    out = {}
    for n in (args.small, args.big):
        with tempfile.TemporaryDirectory() as tmp:
            argv = [sys.executable, "-m", "markerbench", "run", "--detectors", args.detector, "--no-fps",
                    "--quiet", "--n", str(n), "--out", tmp]
            out[n] = peak_rss_mib(argv)
            print(f"n={n:>9,}: peak RSS {out[n][0]:7.1f} MiB, wall {out[n][1]:6.1f} s", flush=True)
    ratio = out[args.big][0] / out[args.small][0]
    print(f"peak RSS ratio {args.big:,} / {args.small:,} patches: {ratio:.3f}")


if __name__ == "__main__":
    main()
