"""This machine's fp32 matrix-multiply rate: the yardstick for a network's effective GFLOP/s.

A nominal peak (cores x FMA units x lanes x clock) needs the clock and the vector width,
which a shared or virtual machine does not state reliably (an earlier assumed 224 GFLOP/s
for two AVX2 cores was below what one AVX-512 core of this machine sustains). So the
runner measures instead: a single-threaded float32 matrix product in numpy's BLAS, in a
child process so that the BLAS thread count can be pinned to 1 before it loads, times
the thread budget of the run. It is an attainable peak, a little below the nominal one.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

#: How the peak is obtained, for the results document and the report's note.
PEAK_HOW = "measured: single-thread float32 numpy matmul ({n}x{n}, best of {repeats}) x threads used"

_SNIPPET = """
import time, numpy as np
n, repeats = {n}, {repeats}
a = np.random.default_rng(0).random((n, n), dtype=np.float32)
a @ a
best = float("inf")
for _ in range(repeats):
    t = time.perf_counter()
    a @ a
    best = min(best, time.perf_counter() - t)
print(2.0 * n ** 3 / best / 1e9)
"""

_ONE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")}


#: Best of this many products (~1 s). On this shared machine other tenants' bursts last up to
#: about half a second: six measurements each read 85-145 GFLOP/s at best of 5 or 20, and
#: 143-149 at best of 50, so a short measurement could put a network above "100 % of peak".
REPEATS = 50


@functools.lru_cache(maxsize=None)
def gflops_per_thread(n: int = 1024, repeats: int = REPEATS) -> float | None:
    """Single-thread float32 matmul GFLOP/s (best of ``repeats``); None if it cannot be measured."""
    env = {**os.environ, **_ONE_THREAD}
    try:
        out = subprocess.run([sys.executable, "-c", _SNIPPET.format(n=int(n), repeats=int(repeats))],
                             env=env, capture_output=True, text=True, timeout=60, check=True)
        value = float(out.stdout.strip().splitlines()[-1])
    except (OSError, subprocess.SubprocessError, ValueError, IndexError):
        return None
    return value if value > 0 else None


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def peak_gflops(threads: int | None) -> float | None:
    """The measured single-thread rate times ``threads`` (None: every usable CPU)."""
    per_thread = gflops_per_thread()
    if per_thread is None:
        return None
    used = min(int(threads), usable_cpus()) if threads else usable_cpus()
    return per_thread * max(1, used)


def peak_how() -> str:
    defaults = gflops_per_thread.__wrapped__.__defaults__  # (n, repeats)
    return PEAK_HOW.format(n=defaults[0], repeats=defaults[1])
