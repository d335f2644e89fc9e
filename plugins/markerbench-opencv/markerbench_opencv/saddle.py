"""``shi-tomasi-saddle`` (patch mode) and ``shi-tomasi-saddle-frame``: Shi-Tomasi seeds, saddle-point refinement.

The same pipelines as ``corner-subpix`` and ``shi-tomasi-subpix`` with the last stage
swapped: cv2.cornerSubPix is replaced by markerbench's saddle-point refiner
(:func:`markerbench.toolkit.saddle_refine`: a Gaussian-weighted quadratic fitted to the
smoothed image around the point, moved to its saddle, repeated with sub-pixel window
placement). Seeding and scoring are unchanged - goodFeaturesToTrack corners, and the
central-symmetry X-corner evidence at the refined point
(:func:`corner_subpix.symmetry_score`), with the same drop and shift-penalty rules
(:func:`corner_subpix.score_refined`) - so a comparison with the cornerSubPix detectors
measures the refiner alone.

A refinement that did not end on a saddle (or did not converge) is dropped
(``require_saddle``, default True: on the tune splits of synthetic-easy and of
synthetic-controlled at blur 2 and at noise 20 it gave F1 0.4-0.6 points higher in patch
mode, and on the charuco-synthetic and secchi-frames train splits 3-15 points higher in
frame mode, where a failed seed would otherwise stay put as a candidate of its own).
``require_saddle=False`` keeps such a point where it stopped and lets its symmetry score
decide, as for cornerSubPix, which has no such flag.

All seeds of a batch (patch mode) or of a frame are refined in one vectorised call.
Points are (x, y) float64 in markerbench's convention (origin at the centre of the
top-left pixel), which goodFeaturesToTrack and the refiner already use.
"""

from __future__ import annotations

from typing import Any, Sequence

import cv2
import numpy as np

from markerbench import Detections, Detector, Option
from markerbench.toolkit import saddle_refine, saddle_refine_points
from markerbench.toolkit.saddle import (DEFAULT_HALF_WINDOW, DEFAULT_ITERATIONS, DEFAULT_SIGMA, DEFAULT_TOL,
                                       DEFAULT_WINDOW_SIGMA)

from ._common import as_gray_u8, border_mask, patch_centre
from ._gftt import GoodFeaturesDetector
from .corner_subpix import (_SEED_BLOCK_SIZE, _SEED_BORDER, _SEED_MIN_DISTANCE, min_eig_score, score_refined,
                            symmetry_score)
from .frame_subpix import _frame_options, _no_evidence, merge_close


def saddle_options() -> dict[str, Option]:
    """The refiner's options, shared by both detectors (defaults: the toolkit's)."""
    return {
        "sigma": Option(
            DEFAULT_SIGMA, "Gaussian smoothing of the image before the fit, px (0 = none); chosen on the "
            "synthetic-easy tune split, see README",
            type=float, low=0.0, high=5.0, search=[0.0, 0.7, 1.0, 1.5]),
        "half_window": Option(
            DEFAULT_HALF_WINDOW, "half-size of the fit window, px (window = 2*half_window+1)",
            type=int, low=1, high=10, search=[2, 3, 4]),
        "window_sigma": Option(
            DEFAULT_WINDOW_SIGMA, "standard deviation of the fit's Gaussian weights, px (0 = uniform)",
            type=float, low=0.0, high=20.0, search=[1.0, 1.5, 2.0, 3.0]),
        "iterations": Option(
            DEFAULT_ITERATIONS, "most fit-and-step rounds (a seed 1 px off converges in about 5)",
            type=int, low=1, high=100, search=[5, 10, 20]),
        "tol": Option(
            DEFAULT_TOL, "a point has converged when its step is shorter than this, px",
            type=float, low=1e-9, high=1.0, search=[1e-4, 1e-3, 1e-2]),
        "require_saddle": Option(
            True, "drop a point whose refinement did not end on a converged saddle (False: keep it where it "
            "stopped and let its score decide, as for cornerSubPix; True gave the better F1, see README)",
            type=bool, search=[True, False]),
    }


def _refiner_kwargs(config: dict[str, Any]) -> dict[str, Any]:
    return {"sigma": float(config["sigma"]), "half_window": int(config["half_window"]),
            "window_sigma": float(config["window_sigma"]), "iterations": int(config["iterations"]),
            "tol": float(config["tol"])}


class ShiTomasiSaddle(Detector):
    """Shi-Tomasi seeds (as ``corner-subpix``), saddle-point refinement, central-symmetry score.

    Seeds: the strongest Shi-Tomasi corners (falling back to the patch centre when there is
    none) or the patch centre. Every seed of a batch is refined in one
    :func:`~markerbench.toolkit.saddle_refine` call; a refined point that left the image is
    dropped; the score is the central-symmetry X-corner evidence at the refined point,
    minus a penalty when it moved farther than ``max_shift`` from its seed.
    """

    name = "shi-tomasi-saddle"
    description = ("Shi-Tomasi corners (or the patch centre) refined by the saddle point of a fitted quadratic "
                   "(markerbench.toolkit.saddle_refine); score = central-symmetry X-corner evidence, as corner-subpix")
    modes = frozenset({"patch"})
    position_tolerance_px = 0.5
    options = {
        "seed": Option(
            "shi-tomasi", "where refinement starts: the strongest Shi-Tomasi corners (fallback: the centre) "
            "or the patch centre ((w-1)/2, (h-1)/2)",
            type=str, choices=("shi-tomasi", "centre"), search=["shi-tomasi", "centre"]),
        "n_seeds": Option(
            1, "how many of the strongest Shi-Tomasi corners to refine (best score wins)",
            type=int, low=1, high=64, search=[1, 2, 4]),
        **saddle_options(),
        "score": Option(
            "symmetry", "evidence at the refined point: central symmetry of the window (see "
            "corner_subpix.symmetry_score) or the minimal eigenvalue of its structure tensor",
            type=str, choices=("symmetry", "min-eig"), search=["symmetry", "min-eig"]),
        "score_radius": Option(
            5, "radius of the disc the score looks at, px (as corner-subpix)",
            type=int, low=1, high=16, search=[3, 4, 5, 6]),
        "max_shift": Option(
            4.0, "a refinement that moved farther than this from its seed, px, is penalised (as corner-subpix)",
            type=float, low=0.0, high=1000.0, search=[2, 4, 8]),
    }

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._refiner = _refiner_kwargs(c)
        self._score = symmetry_score if c["score"] == "symmetry" else min_eig_score
        self._radius, self._max_shift = int(c["score_radius"]), float(c["max_shift"])
        self._n_seeds, self._centre_seed = int(c["n_seeds"]), c["seed"] == "centre"
        self._require_saddle = bool(c["require_saddle"])

    def _seeds(self, img: np.ndarray) -> np.ndarray:
        """(k, 2) seeds of one patch: corner-subpix's Shi-Tomasi seeding."""
        centre = patch_centre(img.shape)[None]
        if self._centre_seed:
            return centre
        h, w = img.shape
        corners = cv2.goodFeaturesToTrack(
            img, self._n_seeds, 0.01, _SEED_MIN_DISTANCE, mask=border_mask(h, w, _SEED_BORDER),
            blockSize=_SEED_BLOCK_SIZE)
        if corners is None or len(corners) == 0:
            return centre
        return corners.reshape(-1, 2).astype(np.float64)

    def detect(self, image: np.ndarray) -> Detections:
        return self.detect_batch(np.asarray(image)[None])[0]

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        imgs = [as_gray_u8(im, self.name) for im in images]
        if not imgs:
            return []
        if len({im.shape for im in imgs}) > 1:  # mixed sizes: one refinement call per image
            return [self.detect_batch(im[None])[0] for im in imgs]
        stack = np.stack(imgs)
        b, h, w = stack.shape
        if h < 3 or w < 3:  # no room for a seed, let alone a corner
            return [Detections.empty() for _ in range(b)]
        per = [self._seeds(im) for im in imgs]
        counts = [len(s) for s in per]
        seeds = np.concatenate(per)
        fit = saddle_refine(stack, seeds, image_index=np.repeat(np.arange(b), counts), **self._refiner)
        bounds = np.cumsum([0, *counts])
        out = []
        for i, im in enumerate(imgs):
            mine = slice(bounds[i], bounds[i + 1])
            pts, sd = fit.xy[mine], seeds[mine]
            if self._require_saddle:
                pts, sd = pts[fit.ok[mine]], sd[fit.ok[mine]]
            xy, scores, _ = score_refined(im, sd, pts, self._score, self._radius, self._max_shift)
            out.append(Detections(np.array(xy), np.array(scores)) if xy else Detections.empty())
        return out


class ShiTomasiSaddleFrame(GoodFeaturesDetector):
    """Whole-frame: Shi-Tomasi candidates (as ``shi-tomasi-subpix``) -> saddle refinement -> evidence.

    ``shi-tomasi-subpix`` with cornerSubPix replaced by the saddle refiner: all candidates
    of a frame are refined in one :func:`~markerbench.toolkit.saddle_refine_points` call
    (the frame smoothed once); scoring, dropping, the shift penalty and the merging of
    candidates that converged on the same point are ``shi-tomasi-subpix``'s.
    """

    name = "shi-tomasi-saddle-frame"
    description = ("Shi-Tomasi candidates over the whole frame refined by the saddle point of a fitted quadratic; "
                   "score = central-symmetry X-corner evidence at the refined point (as shi-tomasi-subpix)")
    modes = frozenset({"frame"})
    use_harris = False
    position_tolerance_px = 0.25
    options = {
        **{k: v for k, v in _frame_options().items() if k not in ("win_size", "zero_zone", "max_iter", "epsilon")},
        **saddle_options(),
    }

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._refiner = _refiner_kwargs(c)
        self._radius, self._max_shift = int(c["score_radius"]), float(c["max_shift"])
        self._evidence = {"symmetry": symmetry_score, "min-eig": min_eig_score}.get(c["score"])
        self._merge = float(c["merge_distance"])
        self._require_saddle = bool(c["require_saddle"])

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        seeds = super().detect(img)
        if len(seeds) == 0:
            return seeds
        fit = saddle_refine_points(img, seeds.xy, **self._refiner)
        seed_xy, seed_score, pts = seeds.xy, seeds.score, fit.xy
        if self._require_saddle:
            seed_xy, seed_score, pts = seed_xy[fit.ok], seed_score[fit.ok], pts[fit.ok]
        if self._evidence is None:  # "response": the seed's corner response, same drop/penalty rules
            xy, scores, kept = score_refined(img, seed_xy, pts, _no_evidence, self._radius, self._max_shift)
            scores = (seed_score[kept] + np.array(scores)).tolist()
        else:
            xy, scores, _ = score_refined(img, seed_xy, pts, self._evidence, self._radius, self._max_shift)
        if not xy:
            return Detections.empty()
        xy_arr, score_arr = np.array(xy, dtype=np.float64), np.array(scores, dtype=np.float64)
        keep = merge_close(xy_arr, score_arr, self._merge)
        return Detections(xy_arr[keep], score_arr[keep])
