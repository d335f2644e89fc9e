#!/bin/bash
# Frame-mode runs on every committed real dataset, each with the detectors its targets suit.
# Usage: bash benchmarks/real_datasets.sh [OUT_ROOT]   (default reports/real; not committed)
set -euo pipefail
out=${1:-reports/real}
xc=shi-tomasi-subpix,harris-subpix,hsmt4ft-frame,hsmt4ft-s2-frame
ar=aruco,aruco-subpix,aruco-contour,aruco-apriltag
run() { markerbench run --dataset "$1" --detectors "$2" --out "$out/$1" --quiet; echo "== $1"; sed -n '/## Frame-mode results/,/^- Bold/p' "$out/$1/report.md" | grep '^|'; grep -m2 "reference positions\|fit residual" "$out/$1/report.md" || true; }
run real-chessboard "$xc"
run real-charuco "charuco,$xc"
run real-quadrant "$xc"
run real-aruco "$ar"
run real-aruco-gridboard "$ar"
run real-apriltag "$ar"
