"""Measure where AprilTag 3 puts a tag's corners, against the exact geometry and OpenCV's aruco.

Renders DICT_APRILTAG_36h11 tags drawn by ``cv2.aruco.generateImageMarker`` (OpenCV's
drawing, independent of libapriltag's own tables) at random perspective poses with
exactly known outer black-border corners (the tag image warped at 8x and box-filtered
down: markerbench_apriltag._render), and prints for raw libapriltag (``corner_offset=0``),
this plugin's ``apriltag`` under several options, and markerbench-opencv's ``aruco`` /
``aruco-apriltag`` (if installed): found/total tags, tags with a corner order other than
OpenCV's, the mean (dx, dy) over all corners (only a convention offset moves it), the
mean error along the tag diagonal towards its centre ("inward"), RMS and maximum corner
error in px.

    python plugins/markerbench-apriltag/scripts/apriltag_convention.py [--poses 8] [--side 60] [--blur 0] [--noise 0]
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from markerbench_apriltag._render import render_tags, square_quads

import markerbench

ROWS = [
    ("libapriltag raw (corner_offset=0)", "apriltag", {"corner_offset": 0.0}),
    ("apriltag", "apriltag", {}),
    ("apriltag quad_decimate=1", "apriltag", {"quad_decimate": 1.0}),
    ("apriltag refine_edges=0", "apriltag", {"refine_edges": False}),
    ("apriltag refine_edges=0 quad_decimate=1", "apriltag", {"refine_edges": False, "quad_decimate": 1.0}),
    ("aruco (opencv)", "aruco", {"dictionary": "DICT_APRILTAG_36h11"}),
    ("aruco edge_shift=0 (raw OpenCV)", "aruco", {"dictionary": "DICT_APRILTAG_36h11", "edge_shift": 0.0}),
    ("aruco-apriltag (opencv)", "aruco-apriltag", {"dictionary": "DICT_APRILTAG_36h11"}),
]


def scenes(n: int, side: float, blur: float, noise: float, seed: int = 0):
    """``n`` 480x360 frames of 12 OpenCV-drawn tag36h11 tags; yields (image, true corners (12, 4, 2), tag ids)."""
    rng = np.random.default_rng(seed)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    cells = dictionary.markerSize + 2
    gx, gy = np.meshgrid(np.arange(4) * 120 + 60.0, np.arange(3) * 120 + 60.0)
    for _ in range(n):
        centres = np.c_[gx.ravel(), gy.ravel()] + rng.uniform(-10, 10, (12, 2))
        quads = square_quads(centres, side, rng.uniform(0, 360, 12), jitter=0.08 * side, seed=int(rng.integers(1 << 30)))
        ids = rng.choice(587, 12, replace=False)
        # one pixel per cell, with the 1-cell white ring libapriltag's images have
        tags = [np.pad(cv2.aruco.generateImageMarker(dictionary, int(i), cells), 1, constant_values=255) for i in ids]
        img = render_tags(tags, cells, quads, (360, 480))
        if blur:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        if noise:
            img = np.clip(np.rint(img + rng.normal(0, noise, img.shape)), 0, 255).astype(np.uint8)
        yield img, quads, ids


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=8)
    ap.add_argument("--side", type=float, default=60.0, help="tag border-square side in px")
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian sigma in px applied after rendering")
    ap.add_argument("--noise", type=float, default=0.0, help="Gaussian noise sigma in grey levels")
    args = ap.parse_args()
    frames = list(scenes(args.poses, args.side, args.blur, args.noise))
    print(f"tag36h11 drawn by OpenCV, {args.poses} frames x 12 tags, border square {args.side:g} px, "
          f"blur {args.blur}, noise {args.noise}")
    for label, name, opts in ROWS:
        try:
            det = markerbench.get_detector(name, **opts)
        except markerbench.UsageError as exc:  # markerbench-opencv not installed
            print(f"  {label:42s} n/a ({exc})")
            continue
        errs, inward, found, total, misordered = [], [], 0, 0, 0
        for img, quads, ids in frames:
            got = det.detect(img)
            total += len(ids)
            lut = dict(zip(got.ids.tolist(), got.xy)) if got.ids is not None else {}
            for q, i in zip(quads, ids):
                if int(i) * 4 not in lut:
                    continue
                g = np.array([lut[int(i) * 4 + k] for k in range(4)])
                if np.hypot(*(g - q).T).max() > 3.0:  # a corner assigned to the wrong k
                    misordered += 1
                    continue
                found += 1
                u = q.mean(axis=0) - q
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                errs.append(g - q)
                inward.append(((g - q) * u).sum(axis=1))
        if not errs:
            print(f"  {label:42s} found {found:3d}/{total:3d}")
            continue
        e, w = np.concatenate(errs), np.concatenate(inward)
        d = np.hypot(e[:, 0], e[:, 1])
        print(f"  {label:42s} found {found:3d}/{total:3d} misordered {misordered}  mean ({e[:, 0].mean():+.3f}, "
              f"{e[:, 1].mean():+.3f})  inward {w.mean():+.3f}  rms {np.sqrt((d ** 2).mean()):.3f}  max {d.max():.3f}")


if __name__ == "__main__":
    main()
