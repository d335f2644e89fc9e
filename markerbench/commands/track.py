"""``markerbench track VIDEO|DATASET --detector NAME[,NAME...]`` (a built-in plugin command)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from markerbench.commands.argtypes import positive_int
from markerbench.hookspecs import hookimpl


@hookimpl
def register_commands(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "track", help="track markers over a video or a frame dataset (ROI tracking, PnP pose, MOT metrics)",
        description="Track every marker over the frames of SOURCE (a frame dataset such as store-separation, "
                    "video:PATH / folder:PATH, or a video file) with each detector; write tracks and pose CSVs, "
                    "tracking.json/.md, trajectory plots and an annotated GIF to --out.")
    p.add_argument("source", help="dataset name (store-separation, video:PATH, ...) or a video file")
    p.add_argument("--detector", "--detectors", dest="detectors", required=True,
                   help="frame-mode detector(s), comma-separated (e.g. hsmt4ft-frame,shi-tomasi-subpix)")
    p.add_argument("-O", "--option", action="append", default=[], metavar="DET.KEY=VALUE",
                   help="detector option, e.g. -O charuco.squares_x=8 (repeatable)")
    p.add_argument("--out", default="reports/track", help="output folder (default reports/track)")
    p.add_argument("--split", default="test", help="dataset split (default test)")
    p.add_argument("--n", type=positive_int, default=None, help="frames to track (default: the whole split/video)")
    p.add_argument("--tune-n", type=positive_int, default=10, help="tune frames to choose the score threshold (10)")
    p.add_argument("--no-roi", dest="roi", action="store_false", help="full-frame scan every frame")
    p.add_argument("--roi-size", type=positive_int, default=64, help="ROI side in px (64)")
    p.add_argument("--gate", type=float, default=6.0, help="association gate in px (6)")
    p.add_argument("--threshold", type=float, default=None,
                   help="score threshold (default: chosen on the tune split; without truth, the best --max-markers)")
    p.add_argument("--max-markers", type=positive_int, default=None, help="keep at most this many detections per scan")
    p.add_argument("--rescan-every", type=int, default=0, help="full scan every N frames besides divergence (0: off)")
    p.add_argument("--compare-frames", type=int, default=30,
                   help="frames of the full-scan pass that measures throughput without ROI (30; 0: skip)")
    p.add_argument("--threads", type=positive_int, default=None, help="thread budget for OpenCV and the detectors")
    p.add_argument("--gif-frames", type=int, default=60, help="frames in the annotated GIF (60; 0: none)")
    p.add_argument("--seed", type=int, default=None, help="dataset seed (default: the standard one)")
    p.add_argument("--no-progress", dest="progress", action="store_false", default=None)
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from markerbench.commands.cli import _parse_options
    from markerbench.workflows.tracking.outputs import markdown
    from markerbench.workflows.tracking.run import track

    doc = track(args.detectors, args.source, options=_parse_options(args.option), out=args.out, split=args.split,
                n=args.n, tune_n=args.tune_n,
                roi=args.roi, roi_size=args.roi_size, gate_px=args.gate, threshold=args.threshold,
                max_markers=args.max_markers, rescan_every=args.rescan_every, compare_frames=args.compare_frames,
                threads=args.threads, gif_frames=args.gif_frames, progress=args.progress, seed=args.seed)
    sys.stdout.write(markdown(doc))
    print(f"wrote {args.out}/tracking.json, tracking.md and the per-detector CSVs", file=sys.stderr)
    return 0
