"""The results tables printed by ``run``, ``report``, ``reference`` and ``track``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def _f(v: Any, fmt: str) -> str:
    """A cell: ``-`` for a missing value."""
    return "-" if v is None else format(v, fmt)


def print_results_table(rows: Sequence[dict[str, Any]]) -> None:
    """One line per row: accuracy, throughput and, with interleaved timing, the ratio to the baseline.

    Frame rows (many markers per image) add precision, recall and AP, the figures that
    compare frame detectors; ``acc`` (patch rows' share of correct decisions) is shown
    only when a patch row is there.
    """
    # The paired ratio (interleaved timing) says more than two absolute rates taken apart.
    bases = {r.get("fps_ratio_baseline") for r in rows if r.get("fps_batch_ratio") is not None}
    ratio = len(bases) == 1
    frame = any(r.get("mode") == "frame" for r in rows)
    patch = any(r.get("mode") != "frame" for r in rows)
    print(f"{'detector':<30} {'rmse_axis':>9} {'rmse':>7}" + (f" {'P':>6} {'R':>6}" if frame else "")
          + f" {'F1':>6}" + (f" {'AP':>6}" if frame else "") + (f" {'acc':>6}" if patch else "")
          + f" {'fps_single':>11} {'fps_batch':>10}" + (f" {'x base':>7}" if ratio else "") + "  status")
    for r in rows:
        name = str(r.get("display_name") or r["detector"]) + (" (oracle)" if r.get("oracle") else "")
        print(f"{name:<30} {_f(r.get('rmse_axis_px'), '.4f'):>9} {_f(r.get('rmse_px'), '.3f'):>7}"
              + (f" {_f(r.get('precision'), '.3f'):>6} {_f(r.get('recall'), '.3f'):>6}" if frame else "")
              + f" {_f(r.get('f1'), '.3f'):>6}" + (f" {_f(r.get('ap'), '.3f'):>6}" if frame else "")
              + (f" {_f(r.get('accuracy'), '.3f'):>6}" if patch else "")
              + f" {_f(r.get('fps_single'), ',.0f'):>11} {_f(r.get('fps_batch'), ',.0f'):>10}"
              + (f" {_f(r.get('fps_batch_ratio'), '.2f'):>7}" if ratio else "") + "  "
              f"{r['status']}{': ' + r['error'] if r.get('error') else ''}")
    if ratio:
        print(f"x base: fps_batch / {bases.pop()}'s, median over interleaved rounds (the same round each time)")
    if frame:
        timed = any(r.get("mode") == "frame" and r.get("fps_single") is not None for r in rows)
        print("frame rows: P, R and F1 at the threshold chosen on the tune split; AP over all thresholds"
              + ("; fps in frames/s" if timed else ""))


#: ``track``'s summary: (row key, header, width, format).
TRACKING_COLUMNS = (
    ("frames", "frames", 7, "d"), ("recall", "recall", 7, ".3f"), ("precision", "precision", 9, ".3f"),
    ("rmse_px", "rmse px", 8, ".3f"), ("mota", "MOTA", 7, ".3f"), ("idf1", "IDF1", 7, ".3f"),
    ("motp_px", "MOTP px", 8, ".3f"), ("fps_tracking", "frames/s", 9, ",.1f"),
)


def print_tracking_table(rows: Sequence[Mapping[str, Any]]) -> None:
    """One line per tracked detector: how much it found, how well it kept identities, how fast."""
    print(f"{'detector':<30}" + "".join(f" {h:>{w}}" for _, h, w, _ in TRACKING_COLUMNS))
    for r in rows:
        print(f"{r['detector']!s:<30}" + "".join(f" {_f(r.get(k), fmt):>{w}}" for k, _, w, fmt in TRACKING_COLUMNS))
    if any(r.get("true_ids") is False for r in rows):
        print("MOTA and IDF1 need true marker ids; this source has none (-)")
    if rows and all(r.get("recall") is None for r in rows):
        print("no ground truth: throughput only")
