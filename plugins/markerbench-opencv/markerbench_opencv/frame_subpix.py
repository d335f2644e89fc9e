"""``shi-tomasi-subpix`` and ``harris-subpix``: whole-frame X-corner pipelines, frame mode.

goodFeaturesToTrack (the ``shi-tomasi`` / ``harris`` detectors' body, _gftt.py) proposes
many candidate corners per frame; cv2.cornerSubPix refines each (as ``corner-subpix``
does in a patch); each refined point is scored by image evidence at the refined point,
by default the central-symmetry X-corner score (corner_subpix.symmetry_score), which
ranks X-corners (saddles: chessboard, ChArUco and Secchi-disk centres) above the L-corners,
T-junctions and texture that goodFeaturesToTrack also returns - the corner response
alone does not separate them (average precision on ChArUco boards over photos: 0.98 with
the symmetry score, 0.12 with the min-eigenvalue or the response; scripts/frame_scores.py).
Refined points that left the frame are dropped, points that
moved far from their seed are penalised (corner_subpix.score_refined), and of several
seeds that converged on the same point only the best-scoring one is kept.

Points are (x, y) float64 in OpenCV's = markerbench's convention (origin at the centre of
the top-left pixel); goodFeaturesToTrack and cornerSubPix already work in it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from markerbench import Detections, Option

from ._common import as_gray_u8, subpix_window
from ._gftt import GoodFeaturesDetector, gftt_options
from .corner_subpix import _criteria, _refine, _subpix_options, min_eig_score, score_refined, symmetry_score


def _frame_options() -> dict[str, Option]:
    gftt = gftt_options()
    return {
        **gftt,
        "max_corners": dataclasses.replace(
            gftt["max_corners"], default=500, high=100000, search=[100, 500, 2000],
            help="candidate corners per frame, strongest first, each refined and scored"),
        "min_distance": dataclasses.replace(
            gftt["min_distance"], default=3.0, search=[1, 3, 5, 10],
            help="minimum distance in px between candidates (3: a ChArUco X-corner keeps its seed next to the "
                 "marker corners 0.18 square sides away; duplicates after refinement are merged anyway)"),
        **_subpix_options(
            5, "half-size of the cornerSubPix window, px (window = 2*win_size+1; 5 as corner-subpix)"),
        "score": Option(
            "symmetry", "evidence at the refined point: central symmetry of the window (X-corners score high, "
            "L-corners and edges negative, see corner_subpix.symmetry_score), the minimal eigenvalue of its "
            "structure tensor, or goodFeaturesToTrack's corner response at the seed",
            type=str, choices=("symmetry", "min-eig", "response"), search=["symmetry", "min-eig", "response"]),
        "score_radius": Option(
            5, "radius of the disc the symmetry / min-eig score looks at, px (as corner-subpix)",
            type=int, low=1, high=16, search=[3, 4, 5, 6]),
        "max_shift": Option(
            4.0, "a refinement that moved farther than this from its seed, px, is penalised (as corner-subpix)",
            type=float, low=0.0, high=1000.0, search=[2, 4, 8]),
        "merge_distance": Option(
            1.0, "refined points closer than this, px, are one corner: the best-scoring one is kept",
            type=float, low=0.0, high=100.0, search=[0.5, 1, 2]),
    }


def _no_evidence(img: np.ndarray, xy: tuple[float, float], radius: int) -> float:
    return 0.0


def merge_close(xy: np.ndarray, score: np.ndarray, distance: float) -> np.ndarray:
    """Indices of the points kept, best score first, dropping any within ``distance`` of a better one."""
    order = np.argsort(-score, kind="stable")
    if distance <= 0 or len(xy) < 2:
        return order
    kept: list[int] = []
    d2 = distance * distance
    for i in order:
        if kept:
            d = xy[kept] - xy[i]
            if np.min(d[:, 0] ** 2 + d[:, 1] ** 2) < d2:
                continue
        kept.append(int(i))
    return np.array(kept, dtype=np.intp)


class FrameSubPix(GoodFeaturesDetector):
    """goodFeaturesToTrack candidates -> cornerSubPix -> X-corner evidence; subclasses set ``use_harris``."""

    modes = frozenset({"frame"})
    position_tolerance_px = 0.25

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._criteria = _criteria(c)
        self._win, self._zero_zone = int(c["win_size"]), int(c["zero_zone"])
        self._radius, self._max_shift = int(c["score_radius"]), float(c["max_shift"])
        self._evidence = {"symmetry": symmetry_score, "min-eig": min_eig_score}.get(c["score"])
        self._merge = float(c["merge_distance"])

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        h, w = img.shape
        win = subpix_window(h, w, self._win)
        if win < 1:
            return Detections.empty()
        seeds = super().detect(img)
        if len(seeds) == 0:
            return seeds
        pts = _refine(img, seeds.xy, win, self._zero_zone, self._criteria)
        if self._evidence is None:  # "response": the seed's corner response, same drop/penalty rules
            xy, scores, kept = score_refined(img, seeds.xy, pts, _no_evidence, self._radius, self._max_shift)
            scores = (seeds.score[kept] + np.array(scores)).tolist()
        else:
            xy, scores, _ = score_refined(img, seeds.xy, pts, self._evidence, self._radius, self._max_shift)
        if not xy:
            return Detections.empty()
        xy_arr, score_arr = np.array(xy, dtype=np.float64), np.array(scores, dtype=np.float64)
        keep = merge_close(xy_arr, score_arr, self._merge)
        return Detections(xy_arr[keep], score_arr[keep])


class ShiTomasiSubpix(FrameSubPix):
    name = "shi-tomasi-subpix"
    description = ("Shi-Tomasi candidates over the whole frame refined with cornerSubPix; "
                   "score = central-symmetry X-corner evidence at the refined point")
    use_harris = False
    options = _frame_options()


class HarrisSubpix(FrameSubPix):
    name = "harris-subpix"
    description = ("Harris candidates over the whole frame refined with cornerSubPix; "
                   "score = central-symmetry X-corner evidence at the refined point")
    use_harris = True
    options = {
        **_frame_options(),
        "k": Option(
            0.04, "Harris free parameter k (OpenCV default, as in the notebook)",
            type=float, low=0.0, high=0.25, search=[0.02, 0.04, 0.06, 0.1],
        ),
    }
