"""The results table printed by ``run``, ``report`` and ``reference``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def print_results_table(rows: Sequence[dict[str, Any]]) -> None:
    """One line per row: accuracy, throughput and, with interleaved timing, the ratio to the baseline."""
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
