"""``NAME-subpix``: a patch CNN finds and scores the marker, cv2.cornerSubPix refines its position.

Beyond the paper, a hybrid. The CNN's confidence is the score (so its detection F1 stays
the network's) and its x, y seed cornerSubPix (Foerstner's iteration: the point where the
window's gradients are orthogonal to the rays from it, the centre of an X-corner). Seeded
within ~0.2 px, the iteration converges on the centre far more precisely than the small
networks regress it: on 4,000 synthetic-easy tune positives hsmt4ft-s2 alone reads
0.184 px, refined 0.044 px with a 9x9 window (``win_size`` 4; 0.071 with OpenCV's
usual 5), and hsmt4ft's seeds refine to the same 0.044 (the seed only has to be in the
basin). So the position accuracy here is OpenCV's, not the network's: the report and
the plugin README say so, and ``corner-subpix -O corner-subpix.win_size=4`` is its
classical counterpart.

All patches of a batch are refined in one cornerSubPix call (per 1,024): they are laid out
in a mosaic, each with an edge-replicated margin wider than the window, so no window sees a
neighbour and the result equals refining each patch alone (a test checks). Each of the
detector's data-parallel workers takes a share of the batch through the network and then
its refinement in one task (ONNX Runtime and OpenCV both release the GIL), so a batch
fans out once.
Only patches the network scores at least ``min_score`` are refined (the others would
not count as detections at any sensible threshold, and on a patch without a marker the
iteration runs all its steps). A refinement that moves farther than ``max_shift`` from
the CNN's point (3 px: hsmt4ft-s2's own point is off by more than 1.5 px on 4 of 4,000
test positives, and the refinement repairs them), or leaves the patch, is not trusted
and the CNN's point is kept.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from markerbench import Option

from .onnx_detector import OnnxPatchDetector, detector_class

#: Fast CNNs served with cornerSubPix refinement, as ``NAME-subpix``.
SUBPIX_MODELS = ("hsmt4ft-s2",)

DEFAULT_WIN = 4
DEFAULT_MAX_SHIFT = 3.0
DEFAULT_MIN_SCORE = 0.5
MAX_ITER = 30
#: Patches per cornerSubPix call (a 32 x 32 grid of tiles keeps every coordinate < 1,500 px).
MOSAIC_MAX = 1024
EPSILON = 1e-3

REFINE_OPTIONS: dict[str, Option] = {
    "win_size": Option(DEFAULT_WIN, "cornerSubPix half-window, px (window 2*win_size+1; 4 was the best on the "
                       "tune split: 0.044 px, OpenCV's usual 5: 0.071)", type=int, low=1, high=10,
                       search=[3, 4, 5]),
    "min_score": Option(DEFAULT_MIN_SCORE, "refine only patches the network scores at least this high (what it "
                        "calls a marker; the rest keep its point: on a patch without a marker the iteration "
                        "runs its full 30 steps for nothing)", type=float, low=0.0, high=1.0,
                        search=[0.0, 0.1, 0.5]),
    "max_shift": Option(DEFAULT_MAX_SHIFT, "a refinement that moves farther than this from the CNN's point, px, "
                        "is not trusted (the CNN's point is kept)", type=float, low=0.0, high=12.0,
                        search=[1.5, 3.0, 6.0]),
}


def refine_points(images: np.ndarray, seeds: np.ndarray, win: int = DEFAULT_WIN,
                  max_shift: float = DEFAULT_MAX_SHIFT) -> np.ndarray:
    """cornerSubPix on each (H, W) uint8 patch of ``images`` from its (x, y) seed, in one call.

    Returns (B, 2) float64 points in the pixel-centre convention; a point whose refinement
    moved more than ``max_shift`` px, left the patch or is not finite keeps its seed.
    """
    import cv2

    images = np.ascontiguousarray(images, dtype=np.uint8)
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    b, h, w = images.shape
    out = seeds.copy()

    def on_patch(p: np.ndarray) -> np.ndarray:  # False for NaN too
        return (p[:, 0] >= -0.5) & (p[:, 0] <= w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] <= h - 0.5)

    todo = np.flatnonzero(on_patch(seeds))  # a seed off its patch would refine on a neighbour's
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, MAX_ITER, EPSILON)
    gap = int(win) + 2  # window half-size + the gradient's pixel + one spare
    th, tw = h + 2 * gap, w + 2 * gap
    for lo in range(0, len(todo), MOSAIC_MAX):
        part = todo[lo : lo + MOSAIC_MAX]
        # a near-square grid of tiles: cornerSubPix takes float32 points, whose resolution at
        # a coordinate of 10,000 (one column of ~280 tiles) would already be 0.001 px
        cols = int(np.ceil(np.sqrt(len(part))))
        rows = -(-len(part) // cols)
        tiles = np.zeros((rows * cols, th, tw), np.uint8)
        tiles[: len(part)] = np.pad(images[part], ((0, 0), (gap, gap), (gap, gap)), mode="edge")
        mosaic = tiles.reshape(rows, cols, th, tw).transpose(0, 2, 1, 3).reshape(rows * th, cols * tw)
        k = np.arange(len(part))
        offset = np.stack([(k % cols) * tw + float(gap), (k // cols) * th + float(gap)], axis=1)
        pts = (seeds[part] + offset).astype(np.float32).reshape(-1, 1, 2)
        refined = cv2.cornerSubPix(mosaic, pts, (int(win), int(win)), (-1, -1), criteria).reshape(-1, 2) - offset
        shift = np.hypot(*(refined - seeds[part]).T)
        good = np.isfinite(shift) & (shift <= max_shift) & on_patch(refined)
        out[part[good]] = refined[good]
    return out


def refine_in_frame(image: np.ndarray, xy: np.ndarray, win: int = DEFAULT_WIN,
                    max_shift: float = DEFAULT_MAX_SHIFT) -> np.ndarray:
    """cornerSubPix on a whole (H, W) uint8 frame from (N, 2) points, in one call; a point whose
    refinement moved more than ``max_shift`` px, left the frame or is not finite keeps its place."""
    import cv2

    image = np.ascontiguousarray(image, dtype=np.uint8)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    out = xy.copy()

    def on_frame(p: np.ndarray) -> np.ndarray:
        return (p[:, 0] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] >= 0) & (p[:, 1] <= h - 1)

    todo = np.flatnonzero(on_frame(xy))
    if len(todo) == 0:
        return out
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, MAX_ITER, EPSILON)
    pts = xy[todo].astype(np.float32).reshape(-1, 1, 2)
    refined = cv2.cornerSubPix(image, pts, (int(win), int(win)), (-1, -1), criteria).reshape(-1, 2).astype(np.float64)
    shift = np.hypot(*(refined - xy[todo]).T)
    good = np.isfinite(shift) & (shift <= max_shift) & on_frame(refined)
    out[todo[good]] = refined[good]
    return out


class SubpixRefinedDetector(OnnxPatchDetector):
    """A patch CNN's detection and score, its position refined by cv2.cornerSubPix."""

    options: ClassVar[dict[str, Option]] = REFINE_OPTIONS

    #: Run each worker's share of the batch through the network AND its refinement in one
    #: task (False: the network over all workers, then the refinement over all workers, two
    #: fan-outs per batch; ``benchmarks/onnx_threading.py`` compares the two).
    fused: bool = True

    def locate(self, images: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, h, w = images.shape
        if not self.fused:
            xy, score = self.positions(self.predict(x), w, h)
            return self._refine_shares(images, xy, score), score
        parts = max(1, min(self.workers, b // 64))  # a share per worker, not tiny ones
        bounds = np.linspace(0, b, parts + 1).astype(int)
        shares = [slice(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]

        def one_share(s: slice) -> tuple[np.ndarray, np.ndarray]:
            xy, score = self.positions(self.predict_serial(x[s]), w, h)
            return self.refine(images[s], xy, score), score

        done = self.map_runs(one_share, shares)  # type: ignore[arg-type]
        return np.concatenate([d[0] for d in done]), np.concatenate([d[1] for d in done])

    def refine(self, images: np.ndarray, xy: np.ndarray, score: np.ndarray) -> np.ndarray:
        """The network's (B, 2) positions -> refined where its score reaches ``min_score``."""
        todo = np.flatnonzero(score >= float(self.config["min_score"]))
        out = xy.copy()
        if len(todo):
            out[todo] = refine_points(images[todo], xy[todo], int(self.config["win_size"]),
                                      float(self.config["max_shift"]))
        return out

    def _refine_shares(self, images: np.ndarray, xy: np.ndarray, score: np.ndarray) -> np.ndarray:
        """:meth:`refine` with the batch split over the workers (the unfused path)."""
        parts = max(1, min(self.workers, len(xy) // 64))
        shares = [s for s in np.array_split(np.arange(len(xy)), parts) if len(s)]
        out = xy.copy()
        for share, refined in zip(shares, self.map_runs(lambda i: self.refine(images[i], xy[i], score[i]), shares)):
            out[share] = refined
        return out


def subpix_detector_class(base: str, models_dir: Path | None = None) -> type[SubpixRefinedDetector]:
    """``NAME-subpix``: ``NAME``'s ONNX model + cornerSubPix refinement of its position."""
    plain = detector_class(base, models_dir)
    name = f"{base}-subpix"
    desc = (f"{plain.description} + cv2.cornerSubPix refinement seeded at its position (9x9 window); "
            "the score is the network's, the sub-pixel position OpenCV's (beyond the paper, a hybrid)")
    attrs: dict[str, Any] = {"name": name, "description": desc, "manifest_name": base, "__module__": __name__,
                             "__doc__": f"{desc}. Model file: {plain.model_path.name}."}
    cls_name = "".join(p.capitalize() for p in name.split("-")) + "Detector"
    return type(cls_name, (SubpixRefinedDetector, plain), attrs)
