"""Throughput measurement: warm-up, repeats, median and inter-quartile range.

Only the detector call is inside the timed region; images are made before timing
starts. The accuracy pass and this pass are separate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Throughput:
    """Images per second: the median over repeats, with its inter-quartile range."""

    median: float
    iqr: float
    repeats: int
    images: int

    def as_dict(self) -> dict[str, float | int]:
        return {"median": self.median, "iqr": self.iqr, "repeats": self.repeats, "images": self.images}


def measure(run_once: Callable[[], None], n_images: int, repeats: int = 5, warmup: int = 1) -> Throughput:
    """Time ``run_once`` (which processes ``n_images``) and return images/s statistics."""
    for _ in range(max(0, warmup)):
        run_once()
    rates = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        run_once()
        dt = time.perf_counter() - t0
        rates.append(n_images / dt if dt > 0 else float("inf"))
    q1, med, q3 = np.percentile(rates, [25, 50, 75])
    return Throughput(float(med), float(q3 - q1), len(rates), n_images)
