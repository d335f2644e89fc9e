"""ONNX Runtime threading for the patch CNNs: intra-op threads vs data-parallel workers.

Run from the repository root, on a quiet machine:

    python plugins/markerbench-hsmt4ft/benchmarks/onnx_threading.py [--detectors hsmt4ft,hsmt4ft-tta2,...]
        [--threads 2] [--n 512] [--repeats 21]

For each detector, in one process: ``detect_batch`` images/s on the first ``--n``
synthetic-easy test patches (the runner's timing chunk) with

* ``intra-op``: one session with ``--threads`` intra-op threads, one run at a time;
* ``data-parallel``: one 1-thread session run concurrently by ``--threads`` workers on
  shares of the batch (the plugin's default, ``data_parallel = True``);

for the ``NAME-subpix`` hybrids also ``dp unfused``: the network over all workers, then the
cornerSubPix refinement over all workers (two fan-outs per batch) instead of each worker
taking its share through both (``fused``, the default);

and ``corner-subpix`` (its Python loop on one core) as the yardstick, also run on a
``--threads`` thread pool over shares of the batch to show what a second core gives it
(the per-patch Python holds the GIL). Configurations are
interleaved round by round and the median of ``--repeats`` rounds is printed, so drift on
a shared machine hits all of them alike; read the ratios, not the absolute rates.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from markerbench.plugins import get_registry

DEFAULT = "hsmt4ft,hsmt4ft-tta2,hsmt4ft-tta,hsmt4ft-s2,hsmt4ft-wider,mixed-centroid-tta"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detectors", default=DEFAULT)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--n", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=21)
    args = ap.parse_args()

    reg = get_registry()
    chunk = next(reg.build_dataset("synthetic-easy").iter_chunks("test", args.n, args.n))
    images = np.asarray(chunk.images)

    runs: dict[tuple[str, str], object] = {}
    for name in args.detectors.split(","):
        for mode in ("intra-op", "data-parallel"):
            det = reg.build_detector(name)
            det.data_parallel = mode == "data-parallel"  # instance override of the class default
            det.set_threads(args.threads)
            det.detect_batch(images)  # warm-up: session, pool, first-run allocations
            runs[(name, mode)] = det
        if hasattr(runs[(name, "data-parallel")], "fused"):
            det = reg.build_detector(name)
            det.fused = False
            det.set_threads(args.threads)
            det.detect_batch(images)
            runs[(name, "dp unfused")] = det
    yardstick = reg.build_detector("corner-subpix")
    yardstick.set_threads(args.threads)
    runs[("corner-subpix", "opencv")] = yardstick
    pool = ThreadPoolExecutor(args.threads)
    shares = np.array_split(images, args.threads)

    class Pooled:  # corner-subpix over a thread pool, one share of the batch per thread
        @staticmethod
        def detect_batch(ims: np.ndarray) -> None:
            list(pool.map(yardstick.detect_batch, shares))

    runs[("corner-subpix", "pool")] = Pooled()

    rates: dict[tuple[str, str], list[float]] = {k: [] for k in runs}
    for _ in range(args.repeats):
        for key, det in runs.items():
            t0 = time.perf_counter()
            det.detect_batch(images)
            rates[key].append(len(images) / (time.perf_counter() - t0))
    med = {k: float(np.median(v)) for k, v in rates.items()}
    base = med[("corner-subpix", "opencv")]

    print(f"{len(images)} synthetic-easy test patches, --threads {args.threads}, median of {args.repeats} rounds")
    print(f"corner-subpix: {base:,.0f}/s; on a {args.threads}-thread pool: {med[('corner-subpix', 'pool')]:,.0f}/s")
    print(f"{'detector':<22} {'intra-op /s':>12} {'data-par. /s':>13} {'dp/intra':>9} {'dp x corner-subpix':>19}")
    for name in args.detectors.split(","):
        a, b = med[(name, "intra-op")], med[(name, "data-parallel")]
        print(f"{name:<22} {a:>12,.0f} {b:>13,.0f} {b / a:>9.2f} {b / base:>19.2f}")
        if (name, "dp unfused") in med:
            u = med[(name, "dp unfused")]
            print(f"{'  ... unfused':<22} {'':>12} {u:>13,.0f} {'':>9} {u / base:>19.2f}   fused/unfused {b / u:.2f}")


if __name__ == "__main__":
    main()
