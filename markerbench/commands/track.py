"""``markerbench track VIDEO|DATASET --detectors NAME[,NAME...]`` (the logic: workflows/tracking/)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from markerbench.commands import common as c
from markerbench.commands.argtypes import positive_int
from markerbench.hookspecs import hookimpl

DEFAULT_OUT = Path("reports/track")


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``track``."""
    p = c.add_command(
        subparsers, "track", help="track markers over a video or a frame dataset (ROI tracking, PnP pose, MOT metrics)",
        description="Track every marker over the frames of SOURCE (a frame dataset such as store-separation, "
                    "video:PATH / folder:PATH, or a video file) with each detector; write tracks and pose CSVs, "
                    "tracking.json/.md, trajectory plots and an annotated GIF to --out; print one summary line per "
                    "detector (recall, precision, RMSE, MOTA, IDF1, MOTP, frames/s).",
        examples=["markerbench track store-separation --detectors hsmt4ft-frame,shi-tomasi-subpix",
                  "markerbench track clip.mp4 --detectors aruco-subpix -O aruco-subpix.dictionary=DICT_APRILTAG_16h5",
                  "markerbench track video:flight.mp4 --detectors charuco -O charuco.squares_x=8 --max-markers 20"])
    p.add_argument("source", metavar="SOURCE", help="dataset name (store-separation, video:PATH, ...) or a video file")
    # Required, but as a group, so that the former spelling can stand in for it.
    names = p.add_mutually_exclusive_group(required=True)
    c.add_detectors(names, "frame-mode detector(s), comma-separated (e.g. hsmt4ft-frame,shi-tomasi-subpix)")
    c.add_deprecated(names, "--detector", "--detectors", dest="detectors")
    c.add_detector_options(p, "charuco.squares_x=8")
    c.add_out(p, DEFAULT_OUT)
    p.add_argument("--split", default="test", help="dataset split (default test)")
    c.add_n(p, None, "frames to track (default: the whole split/video)")
    c.add_tune_n(p, 10, "tune frames to choose the score threshold (default 10)")
    p.add_argument("--no-roi", dest="roi", action="store_false", help="full-frame scan every frame")
    p.add_argument("--roi-size", type=positive_int, default=64, help="ROI side in px (64)")
    p.add_argument("--gate", type=float, default=6.0, help="association gate in px (6)")
    p.add_argument("--threshold", type=float, default=None,
                   help="score threshold (default: chosen on the tune split; without truth, the best --max-markers)")
    p.add_argument("--max-markers", type=positive_int, default=None, help="keep at most this many detections per scan")
    p.add_argument("--rescan-every", type=int, default=0, help="full scan every N frames besides divergence (0: off)")
    p.add_argument("--compare-frames", type=int, default=30,
                   help="frames of the full-scan pass that measures throughput without ROI (30; 0: skip)")
    c.add_threads(p)
    p.add_argument("--gif-frames", type=int, default=60, help="frames in the annotated GIF (60; 0: none)")
    c.add_seed(p)
    c.add_quiet(p, "no progress bars")
    c.add_deprecated(p, "--no-progress", "--quiet", dest="quiet", takes_value=False)
    p.set_defaults(handler=cmd_track)


def cmd_track(args: argparse.Namespace) -> int:
    """Track, print one summary line per detector and say where the full report was written."""
    from markerbench.commands.table import print_tracking_table
    from markerbench.workflows.tracking.run import track

    doc = track(args.detectors, args.source, options=c.parse_options(args.option), out=args.out, split=args.split,
                n=args.n, tune_n=args.tune_n, roi=args.roi, roi_size=args.roi_size, gate_px=args.gate,
                threshold=args.threshold, max_markers=args.max_markers, rescan_every=args.rescan_every,
                compare_frames=args.compare_frames, threads=args.threads, gif_frames=args.gif_frames,
                progress=False if args.quiet else None, seed=args.seed)
    # The whole report (every metric, pose errors, settings) is in tracking.md; the terminal gets the summary.
    print_tracking_table(doc["results"])
    print(f"\nWrote {args.out}/tracking.md (every metric), tracking.json and the per-detector CSVs")
    return c.EXIT_OK
