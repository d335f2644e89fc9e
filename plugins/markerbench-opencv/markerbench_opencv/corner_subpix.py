"""``corner-subpix`` (seeded without ground truth) and ``corner-subpix-oracle`` (the paper's protocol).

cv2.cornerSubPix (Foerstner's iteration) refines a seed to the point where the image
gradients in a window are orthogonal to the rays from it - the centre of an X-corner. It
does not say whether there is a corner at all: on a flat patch it returns the seed
unchanged, and it always returns *some* point. So ``corner-subpix`` scores the refined
point from the image itself, with a central-symmetry test: an X-corner (also a sheared,
elliptic Secchi disk) is point-symmetric about its centre with a strong symmetric part
(two dark and two bright sectors), while an edge or an L-corner is antisymmetric, texture
is neither, and a flat patch has no contrast at all.

Points are (x, y) float64 in OpenCV's = markerbench's convention (origin at the centre of
the top-left pixel); cornerSubPix already works in it, so no 0.5 shifts are applied.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from markerbench import Detections, Detector, Option, OracleDetector

from ._common import as_gray_u8, border_mask, patch_centre, subpix_window

# Shi-Tomasi seeding: the shi-tomasi detector's defaults (see shi_tomasi.py).
_SEED_BLOCK_SIZE = 3
_SEED_BORDER = 3
_SEED_MIN_DISTANCE = 3.0


def _subpix_options(win_default: int, win_help: str) -> dict[str, Option]:
    return {
        "win_size": Option(
            win_default, win_help, type=int, low=1, high=32, search=[3, 4, 5, 6, 8, 10],
        ),
        "zero_zone": Option(
            -1, "half-size of the dead zone in the middle of the window, -1 = none "
            "(the notebook and OpenCV samples use -1)",
            type=int, low=-1, high=16, search=[-1, 0, 1],
        ),
        "max_iter": Option(
            30, "cornerSubPix iteration limit (notebook criteria: 30)",
            type=int, low=1, high=1000, search=[5, 10, 30],
        ),
        "epsilon": Option(
            0.001, "cornerSubPix stops when the point moves less than this, px (notebook criteria: 0.001)",
            type=float, low=1e-9, high=1.0, search=[1e-4, 1e-3, 1e-2],
        ),
    }


def _criteria(config: dict[str, Any]) -> tuple[int, int, float]:
    return (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, int(config["max_iter"]), float(config["epsilon"]))


def _refine(img: np.ndarray, seeds: np.ndarray, win: int, zero_zone: int, criteria) -> np.ndarray:
    """cornerSubPix on (N, 2) seeds; returns (N, 2) float64."""
    pts = np.ascontiguousarray(seeds, dtype=np.float32).reshape(-1, 1, 2)
    out = cv2.cornerSubPix(img, pts, (win, win), (zero_zone, zero_zone), criteria)
    return out.reshape(-1, 2).astype(np.float64)


def symmetry_score(img: np.ndarray, xy: np.ndarray, radius: int) -> float:
    """Central-symmetry X-corner evidence at ``xy``, in grey levels (higher = more corner-like).

    Takes the (2r+1)^2 bilinearly resampled window P centred on ``xy``, splits it into its
    point-symmetric part S = (P + rot180 P)/2 and antisymmetric part A = (P - rot180 P)/2,
    and returns rms(S - mean S) - rms(A) over a disc of radius r. A flat patch gives 0, an
    edge or L-corner through ``xy`` a negative value, texture about 0, an X-corner centre
    about half its dark/bright contrast.
    """
    n = 2 * radius + 1
    p = cv2.getRectSubPix(img, (n, n), (float(xy[0]), float(xy[1])), patchType=cv2.CV_32F).ravel()
    idx = _half_disc(radius)
    # rot180 of a square window is the reversal of its flattened pixels: p[k] <-> p[n*n-1-k]
    u, v = p[idx], p[n * n - 1 - idx]
    sym = u + v
    sym -= sym.sum() / len(idx)
    anti = u - v
    m = 2.0 * np.sqrt(len(idx))  # S = sym/2, A = anti/2, rms over the half disc = rms over the disc
    return float((np.sqrt(sym @ sym) - np.sqrt(anti @ anti)) / m)


_HALF_DISCS: dict[int, np.ndarray] = {}


def _half_disc(radius: int) -> np.ndarray:
    """Flat indices of one pixel of each point-symmetric pair in the disc of ``radius`` (centre once)."""
    idx = _HALF_DISCS.get(radius)
    if idx is None:
        yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
        inside = (xx * xx + yy * yy) <= radius * radius + 0.5
        flat = np.flatnonzero(inside.ravel())
        idx = flat[flat <= (2 * radius + 1) ** 2 // 2]
        _HALF_DISCS[radius] = idx
    return idx


def min_eig_score(img: np.ndarray, xy: np.ndarray, radius: int) -> float:
    """Minimal eigenvalue of the gradient structure tensor over the window at ``xy`` (grey^2/px^2)."""
    n = 2 * radius + 3
    p = cv2.getRectSubPix(img, (n, n), (float(xy[0]), float(xy[1])), patchType=cv2.CV_32F)
    gy, gx = np.gradient(p)
    yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    w = ((xx * xx + yy * yy) <= radius * radius + 0.5).astype(np.float32)
    w /= w.sum()
    gx, gy = gx[1:-1, 1:-1], gy[1:-1, 1:-1]
    a, b, c = np.sum(w * gx * gx), np.sum(w * gx * gy), np.sum(w * gy * gy)
    return float(0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b))


def score_refined(img: np.ndarray, seeds: np.ndarray, pts: np.ndarray, score, radius: int,
                  max_shift: float) -> tuple[list[tuple[float, float]], list[float], list[int]]:
    """Score refined points ``pts`` (from ``seeds``) by the evidence function ``score`` at radius ``radius``.

    A point that left the image is dropped (no evidence of a corner in it); one that moved
    farther than ``max_shift`` from its seed loses 1 grey level of score per px beyond it.
    Returns the kept points, their scores and the indices of their seeds, in seed order.
    """
    h, w = img.shape
    xy, scores, kept = [], [], []
    for i, ((x, y), (sx, sy)) in enumerate(zip(pts.tolist(), seeds.tolist())):
        if not (0.0 <= x <= w - 1 and 0.0 <= y <= h - 1):  # also False for NaN
            continue  # refinement left the image: no evidence of a corner in it
        s = score(img, (x, y), radius)
        shift = ((x - sx) ** 2 + (y - sy) ** 2) ** 0.5
        if shift > max_shift:  # moved far from its seed: 1 grey level of penalty per px
            s -= shift - max_shift
        xy.append((x, y))
        scores.append(s)
        kept.append(i)
    return xy, scores, kept


class CornerSubPix(Detector):
    """cv2.cornerSubPix seeded without ground truth, scored by its own evidence.

    Seeds: the patch centre, or the strongest Shi-Tomasi corners (falling back to the
    centre when there is none). Each seed is refined; a refined point that left the image
    is dropped; the score is the central-symmetry X-corner evidence at the refined point
    (see :func:`symmetry_score`), minus a penalty when the point moved farther than
    ``max_shift`` from its seed.
    """

    name = "corner-subpix"
    default_baseline = True  # throughput ratios are taken against it (the paper's comparison)
    description = ("OpenCV cornerSubPix seeded at Shi-Tomasi corners (or the patch centre), "
                   "no ground truth; score = central-symmetry X-corner evidence at the refined point")
    modes = frozenset({"patch"})
    options = {
        "seed": Option(
            "shi-tomasi", "where refinement starts: the strongest Shi-Tomasi corners (fallback: the centre) "
            "or the patch centre ((w-1)/2, (h-1)/2)",
            type=str, choices=("shi-tomasi", "centre"), search=["shi-tomasi", "centre"],
        ),
        "n_seeds": Option(
            1, "how many of the strongest Shi-Tomasi corners to refine (best score wins)",
            type=int, low=1, high=64, search=[1, 2, 4],
        ),
        **_subpix_options(
            5, "half-size of the search window, px (window = 2*win_size+1); the notebook used 8 with seeds "
            "at the true position; 5 (OpenCV's sample value) was the better one in this plugin's sanity check"),
        "score": Option(
            "symmetry", "evidence at the refined point: central symmetry of the window (see symmetry_score) "
            "or the minimal eigenvalue of its structure tensor",
            type=str, choices=("symmetry", "min-eig"), search=["symmetry", "min-eig"],
        ),
        "score_radius": Option(
            5, "radius of the disc the score looks at, px (default 5: inside every easy-set marker, whose "
            "semi-axes are >= 8 px, and best F1 with and without noise in the sanity check)",
            type=int, low=1, high=16, search=[2, 3, 4, 5, 6],
        ),
        "max_shift": Option(
            4.0, "a refinement that moved farther than this from its seed, px, is penalised "
            "(the notebook's DIFF_MAX: 4)",
            type=float, low=0.0, high=1000.0, search=[2, 4, 8],
        ),
    }

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._criteria = _criteria(c)
        self._score = symmetry_score if c["score"] == "symmetry" else min_eig_score
        self._win, self._zero_zone = int(c["win_size"]), int(c["zero_zone"])
        self._radius, self._max_shift = int(c["score_radius"]), float(c["max_shift"])
        self._n_seeds, self._centre_seed = int(c["n_seeds"]), c["seed"] == "centre"

    def _seeds(self, img: np.ndarray) -> np.ndarray:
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
        img = as_gray_u8(image, self.name)
        h, w = img.shape
        win = subpix_window(h, w, self._win)
        if win < 1:
            return Detections.empty()
        seeds = self._seeds(img)
        pts = _refine(img, seeds, win, self._zero_zone, self._criteria)
        xy, scores, _ = score_refined(img, seeds, pts, self._score, self._radius, self._max_shift)
        if not xy:
            return Detections.empty()
        return Detections(np.array(xy), np.array(scores))


class OracleCornerSubPix(OracleDetector):
    """The authors' cornerSubPix protocol: seeded at the ROUNDED TRUE POSITION (ground truth).

    ``detect_with_hint`` refines from ``round(hint)`` with the notebook's window (8) and
    criteria (EPS+MAX_ITER, 30, 0.001); score = the notebook's "quality" = 100 - shift from
    the seed. As in the notebook, a refinement that moved more than 4 px is not a detection;
    the notebook also meant to reject a seed returned unchanged (a flat patch), a check its
    +0.5 pixel shift defeated - here it works (``reject_unmoved``). The runner passes the
    rounded true position for positives and the patch centre for negatives.
    """

    name = "corner-subpix-oracle"
    paper_row = "cornerSubPix"  # the paper seeded cornerSubPix at the rounded true position, as this does
    paper_difference = ("cornerSubPix: the paper seeded it with the rounded TRUE position; only corner-subpix-oracle "
                        "does so (flagged oracle) and it alone maps to the paper's row; its +0.5 px shift also "
                        "defeated the notebook's 'did not move' check, making every constant negative a false "
                        "positive (reject_unmoved restores the intended check).")
    description = ("ORACLE: OpenCV cornerSubPix seeded with the rounded ground-truth position (the paper's "
                   "protocol); score = 100 - shift from the seed")
    modes = frozenset({"patch"})
    options = {
        **_subpix_options(8, "half-size of the search window, px (notebook: (8, 8))"),
        "max_shift": Option(
            4.0, "refinements that moved farther than this, px, are not detections (notebook: DIFF_MAX = 4)",
            type=float, low=0.0, high=1000.0, search=[2, 4],
        ),
        "reject_unmoved": Option(
            True, "a seed returned exactly unchanged (e.g. a flat patch) is not a detection: the notebook's "
            "intent (np.all(pos == ti)); False reproduces its actual behaviour, where the +0.5 shift "
            "made the check never fire",
            type=bool, search=[True, False],
        ),
    }

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self._criteria = _criteria(self.config)

    def detect_with_hint(self, image: np.ndarray, hint_xy: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        h, w = img.shape
        win = subpix_window(h, w, self.config["win_size"])
        if win < 1:
            return Detections.empty()
        seed = np.round(np.asarray(hint_xy, dtype=np.float64).reshape(1, 2))
        pt = _refine(img, seed, win, int(self.config["zero_zone"]), self._criteria)
        if not np.all(np.isfinite(pt)):
            return Detections.empty()
        shift = float(np.linalg.norm(pt - seed))
        if shift > float(self.config["max_shift"]):
            return Detections.empty()
        # float32 round trip: cornerSubPix returns exactly the float32 seed when nothing moved
        if self.config["reject_unmoved"] and np.array_equal(pt.astype(np.float32), seed.astype(np.float32)):
            return Detections.empty()
        return Detections(pt, np.array([100.0 - shift]))
