"""Which score ranks X-corners best for the whole-frame ``-subpix`` detectors?

Renders 12 ChArUco boards (7x5, DICT_6X6_250) in perspective over real-photo crops
(markerbench's negatives) with blur and noise, and 6 of the kit's Secchi frames pasted on
photos, then prints for ``shi-tomasi-subpix`` and ``harris-subpix`` under several options
the average precision (matching radius 4 px, greedy by score, pooled over frames), the
recall, the time per frame and the candidates per frame.

    python plugins/markerbench-opencv/scripts/frame_scores.py
"""

from __future__ import annotations

import os
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from markerbench.datasets.synthetic.negatives import crop_photos  # noqa: E402
from markerbench.testing.checks import FRAME_CENTRES, frame_scene  # noqa: E402
from markerbench_opencv._scene import render_board, render_warped  # noqa: E402
from markerbench_opencv.frame_subpix import HarrisSubpix, ShiTomasiSubpix  # noqa: E402

OPTIONS = [{}, {"score_radius": 3}, {"score_radius": 4}, {"score": "min-eig"}, {"score": "response"},
           {"min_distance": 10}, {"max_corners": 100}]


def average_precision(dets, truths, radius=4.0):
    hits, npos = [], 0
    for d, t in zip(dets, truths):
        npos += len(t)
        used = np.zeros(len(t), bool)
        for i in np.argsort(-d.score, kind="stable"):
            dist = np.hypot(*(t - d.xy[i]).T)
            dist[used] = np.inf
            j = int(np.argmin(dist))
            tp = bool(dist[j] <= radius)
            used[j] |= tp
            hits.append((d.score[i], tp))
    hits.sort(key=lambda h: -h[0])
    tp = np.array([h[1] for h in hits])
    precision = np.cumsum(tp) / np.arange(1, len(tp) + 1)
    return float(precision[tp].sum() / npos), float(tp.sum() / npos)


def scenes(rng):
    board = cv2.aruco.CharucoBoard((7, 5), 0.04, 0.03, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    unit = np.float32([[-0.5, -0.5], [9.5, -0.5], [9.5, 9.5], [-0.5, 9.5]])
    boards, secchi = [], []
    for _ in range(12):
        shape = (240, 320)
        bg = crop_photos(rng, 1, shape)[0][0]
        centre = np.array([160, 120]) + rng.uniform(-30, 30, 2)
        quad = np.array([[-140, -100], [140, -100], [140, 100], [-140, 100]]) * rng.uniform(0.6, 1.0) + centre
        quad += rng.uniform(-15, 15, (4, 2))
        sc = render_board(board, quad, shape, 3200)
        mask = render_warped(np.full((10, 10), 255.0), cv2.getPerspectiveTransform(unit, quad.astype(np.float32)),
                             shape, 8, 0.0) / 255.0
        img = cv2.GaussianBlur((sc.image * mask + bg * (1 - mask)).astype(np.float32), (0, 0), rng.uniform(0.3, 1.2))
        img = np.clip(np.rint(img + rng.normal(0, rng.uniform(1, 6), img.shape)), 0, 255).astype(np.uint8)
        boards.append((img, sc.chessboard_corners))
    yy, xx = np.mgrid[0:120, 0:160]
    disc = np.zeros((120, 160), bool)
    for cx, cy in FRAME_CENTRES:
        disc |= (xx - cx) ** 2 + (yy - cy) ** 2 <= 81
    for _ in range(6):
        bg = crop_photos(rng, 1, (120, 160))[0][0]
        img = np.where(disc, frame_scene(), bg) + rng.normal(0, 3, disc.shape)
        secchi.append((np.clip(np.rint(img), 0, 255).astype(np.uint8), FRAME_CENTRES))
    return boards, secchi


def main() -> None:
    boards, secchi = scenes(np.random.default_rng(5))
    for cls in (ShiTomasiSubpix, HarrisSubpix):
        for opts in OPTIONS:
            det = cls(**opts)
            line = f"{cls.name:18s} {str(opts):24s}"
            t0, n, cands = time.perf_counter(), 0, 0
            for label, part in (("charuco", boards), ("secchi", secchi)):
                dets = [det.detect(im) for im, _ in part]
                n += len(part)
                cands += sum(len(d) for d in dets)
                ap, rec = average_precision(dets, [t for _, t in part])
                line += f"  {label} AP {ap:.3f} recall {rec:.3f}"
            print(f"{line}  {(time.perf_counter() - t0) / n * 1000:5.1f} ms/frame  {cands / n:4.0f} candidates")


if __name__ == "__main__":
    main()
