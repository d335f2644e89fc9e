"""Tracking throughput on store-separation: frames/s with ROI tracking and with a full scan.

Reproduce from the repository root (quiet machine; prints one line per detector and mode):

    python benchmarks/tracking_throughput.py [--frames 60] [--size 1280x1024] [--threads 2]
                                             [--detectors hsmt4ft-frame,shi-tomasi-subpix]

The frames are generated first and held in memory, so only the tracker's own work is
timed (detector, association, PnP). ROI and full-scan passes alternate, repeated
``--repeats`` times; the median is printed with the ROI/full-scan ratio measured in the
same process.
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

import markerbench
from markerbench.workflows.tracking.run import tune_threshold
from markerbench.workflows.tracking.tracker import Tracker, TrackerConfig, scene_from_dataset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--size", default="1280x1024")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--roi-size", type=int, default=64)
    ap.add_argument("--detectors", default="hsmt4ft-frame,hsmt4ft-s2-frame,shi-tomasi-subpix")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    cv2.setNumThreads(args.threads)
    ds = markerbench.get_dataset("store-separation", width=w, height=h)
    frames = [c.images[i] for c in ds.iter_chunks("test", args.frames, 8) for i in range(len(c))]
    scene = scene_from_dataset(ds, "test")
    print(f"store-separation test, {len(frames)} frames at {w}x{h}, threads {args.threads}, ROI {args.roi_size} px")
    for name in args.detectors.split(","):
        det = markerbench.get_detector(name)
        det.set_threads(args.threads)
        thr, _ = tune_threshold(det, ds, 10, 4.0)
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(args.repeats):
            for roi in (True, False):
                tracker = Tracker(det, TrackerConfig(roi=roi, roi_size=args.roi_size, threshold=thr), scene)
                t0 = time.perf_counter()
                scans = sum(tracker.step(f).scanned for f in frames)
                times[roi].append(time.perf_counter() - t0)
                if roi:
                    roi_scans = scans
        fps_roi = len(frames) / statistics.median(times[True])
        fps_full = len(frames) / statistics.median(times[False])
        print(f"{name:20s} ROI {fps_roi:7.1f} frames/s ({roi_scans} full scans)   full scan {fps_full:7.1f} frames/s"
              f"   ROI/full {fps_roi / fps_full:5.1f}x   (median of {args.repeats})")


if __name__ == "__main__":
    main()
