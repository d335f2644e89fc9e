"""How fast the synthetic patch datasets are generated (24x24 patches per second).

Reproduce from the repository root:

    .venv/bin/python benchmarks/generation_rate.py [--n 100000] [--repeats 3]

Prints the median over repeats (after one warm-up) of: positives only (sample + exact
render + rounding), negatives only (photo crops and constants), and the full dataset
streams ``SyntheticEasy().iter_chunks("test", n)`` and the medium one (half negatives,
noise, rounding, metadata), then synthetic-bayer (24x24 raw RGGB mosaics) and
synthetic-hard (64x64 scenes, blur, noise, Bayer round trip; n/10 samples, at least
1000, as it is much slower per patch). Ratios are against the supersampled reference
renderer (ss=16, measured here on a small batch, same process) and against the authors'
cairosvg generator's ~525 patches/s (a quoted figure, not measured here; theirs are 24x24
easy patches, except for the hard line's 64x64).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from markerbench.datasets.synthetic.datasets import SyntheticEasy, SyntheticMedium
from markerbench.datasets.synthetic.distributions import sample_easy
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard
from markerbench.datasets.synthetic.negatives import crop_photos
from markerbench.datasets.synthetic.reference import render_reference
from markerbench.datasets.synthetic.render import render_batch

AUTHORS_RATE = 525.0  # patches/s, cairosvg, quoted
BLOCK = 1000


def rate(fn, n: int, repeats: int) -> float:
    fn(min(n, 2000))  # warm-up: imports, photo decoding, caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn(n)
        times.append(time.perf_counter() - t)
    return n / statistics.median(times)


def positives(n: int) -> None:
    rng = np.random.default_rng(0)
    for _ in range(0, n, BLOCK):
        params, _ = sample_easy(rng, BLOCK)
        np.rint(render_batch(params)).astype(np.uint8)


def negatives(n: int) -> None:
    rng = np.random.default_rng(0)
    for _ in range(0, n, BLOCK):
        np.rint(crop_photos(rng, BLOCK)[0]).astype(np.uint8)


def stream(cls):
    def run(n: int) -> None:
        for _ in cls().iter_chunks("test", n):
            pass
    return run


def reference(n: int) -> None:
    params, _ = sample_easy(np.random.default_rng(0), n)
    render_reference(params, (24, 24), ss=16)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"{platform.processor() or platform.machine()}")
    ref = rate(reference, 100, args.repeats)
    rows = [("positives only (easy)", rate(positives, args.n, args.repeats)),
            ("negatives only", rate(negatives, args.n, args.repeats)),
            ("synthetic-easy stream", rate(stream(SyntheticEasy), args.n, args.repeats)),
            ("synthetic-medium stream", rate(stream(SyntheticMedium), args.n, args.repeats)),
            ("synthetic-bayer stream", rate(stream(SyntheticBayer), args.n, args.repeats)),
            ("synthetic-hard (64x64)", rate(stream(SyntheticHard), max(args.n // 10, 1000), args.repeats))]
    print(f"{'what':26s} {'patches/s':>11s} {'x reference':>12s} {'x authors':>10s}")
    print(f"{'reference ss=16 (100)':26s} {ref:11,.0f} {1.0:12.1f} {ref / AUTHORS_RATE:10.2f}")
    for name, r in rows:
        print(f"{name:26s} {r:11,.0f} {r / ref:12.1f} {r / AUTHORS_RATE:10.1f}")
    print(f"(n={args.n}, median of {args.repeats}; authors' cairosvg ~{AUTHORS_RATE:.0f}/s quoted, not measured)")


if __name__ == "__main__":
    main()
