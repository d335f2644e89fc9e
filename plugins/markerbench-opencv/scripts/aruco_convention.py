"""Measure the coordinate convention and accuracy of OpenCV's ArUco / ChArUco corners.

Renders boards at random perspective poses with exactly known corners (markerbench_opencv
._scene: the board image warped at 8x and box-filtered down, pixel-centre convention) and
prints, per corner refinement method, for raw OpenCV and for this plugin's detectors:
found/total markers, the mean (dx, dy) over all corners (only a convention offset moves
it), the mean error along the marker diagonal towards the marker centre ("inward"), and
the RMS and maximum corner error in px.

    python plugins/markerbench-opencv/scripts/aruco_convention.py [--poses 10] [--blur 0] [--noise 0]
"""

from __future__ import annotations

import argparse
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from markerbench_opencv._scene import render_board  # noqa: E402
from markerbench_opencv.aruco import Aruco, ArucoApriltag, ArucoContour, ArucoSubpix  # noqa: E402
from markerbench_opencv.charuco import Charuco  # noqa: E402

A = cv2.aruco
METHODS = {"NONE": (A.CORNER_REFINE_NONE, Aruco), "SUBPIX": (A.CORNER_REFINE_SUBPIX, ArucoSubpix),
           "CONTOUR": (A.CORNER_REFINE_CONTOUR, ArucoContour), "APRILTAG": (A.CORNER_REFINE_APRILTAG, ArucoApriltag)}


def scenes(board, shape, base, jitter, px_per_unit, n, blur, noise, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        sc = render_board(board, base + rng.uniform(-jitter, jitter, (4, 2)), shape, px_per_unit)
        img = sc.image
        if blur:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        if noise:
            img = np.clip(np.rint(img + rng.normal(0, noise, img.shape)), 0, 255).astype(np.uint8)
        yield img, sc


def summary(errs: list[np.ndarray], inward: list[np.ndarray], found: int, total: int) -> str:
    e = np.concatenate(errs) if errs else np.zeros((0, 2))
    w = np.concatenate(inward) if inward else np.zeros(0)
    d = np.hypot(e[:, 0], e[:, 1])
    return (f"found {found:3d}/{total:3d}  mean ({e[:, 0].mean():+.3f}, {e[:, 1].mean():+.3f})  "
            f"inward {w.mean():+.3f}  rms {np.sqrt((d ** 2).mean()):.3f}  max {d.max():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=10)
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian sigma in px applied after rendering")
    ap.add_argument("--noise", type=float, default=0.0, help="Gaussian noise sigma in grey levels")
    ap.add_argument("--small", action="store_true", help="half-size boards (markers ~25 px)")
    args = ap.parse_args()
    k = 0.5 if args.small else 1.0
    dictionary = A.getPredefinedDictionary(A.DICT_6X6_250)
    grid = A.GridBoard((4, 3), 0.04, 0.01, dictionary)
    base = np.array([[40, 35], [280, 40], [285, 205], [35, 200]], float) * k
    shape = (int(240 * k), int(320 * k))
    print(f"ArUco: 4x3 GridBoard DICT_6X6_250, {args.poses} poses, {shape[1]}x{shape[0]} px, "
          f"blur {args.blur}, noise {args.noise}")
    for name, (method, cls) in METHODS.items():
        for label, run in (("raw OpenCV", "raw"), (cls.name, "plugin")):
            errs, inward, found, total = [], [], 0, 0
            params = A.DetectorParameters()
            params.cornerRefinementMethod = method
            raw = A.ArucoDetector(dictionary, params)
            det = cls()
            for img, sc in scenes(grid, shape, base, 8 * k, 3200, args.poses, args.blur, args.noise, 0):
                total += len(sc.marker_ids)
                if run == "raw":
                    corners, ids, _ = raw.detectMarkers(img)
                    if ids is None:
                        continue
                    quads, ids = np.asarray(corners, np.float64).reshape(-1, 4, 2), ids.ravel()
                else:
                    got = det.detect(img)
                    quads, ids = got.xy.reshape(-1, 4, 2), got.ids[::4] // 4
                for q, i in zip(quads, ids):
                    j = np.flatnonzero(sc.marker_ids == i)
                    if len(j) == 0:
                        continue  # a wrong id: not counted
                    found += 1
                    t = sc.marker_corners[j[0]]
                    u = t.mean(axis=0) - t
                    u /= np.linalg.norm(u, axis=1, keepdims=True)
                    errs.append(q - t)
                    inward.append(((q - t) * u).sum(axis=1))
            print(f"  {name:9s} {label:15s} {summary(errs, inward, found, total)}")
    board = A.CharucoBoard((7, 5), 0.04, 0.03, dictionary)
    base = np.array([[30, 30], [290, 25], [295, 215], [25, 210]], float) * k
    errs, found, total = [], 0, 0
    det = Charuco()
    for img, sc in scenes(board, shape, base, 10 * k, 3200, args.poses, args.blur, args.noise, 1):
        got = det.detect(img)
        total += len(sc.chessboard_corners)
        found += len(got)
        errs.append(got.xy - sc.chessboard_corners[got.ids])
    print(f"ChArUco: 7x5 board DICT_6X6_250, corners {summary(errs, [np.zeros(1)], found, total)} (inward: n/a)")


if __name__ == "__main__":
    main()
