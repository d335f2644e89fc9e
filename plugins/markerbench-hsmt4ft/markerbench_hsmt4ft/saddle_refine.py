"""``NAME-saddle``: a patch CNN finds and scores the marker, saddle-point refinement places it.

``NAME-subpix`` (subpix_refine.py) with cv2.cornerSubPix replaced by markerbench's
saddle-point refiner (:func:`markerbench.toolkit.saddle_refine`: a Gaussian-weighted
quadratic fitted to the smoothed patch around the point, moved to its saddle, repeated
with sub-pixel window placement). The network's confidence is the score, so detection F1
stays the network's; the position is the refiner's, seeded at the network's point. The
same last stage follows Shi-Tomasi seeds in the opencv plugin's ``shi-tomasi-saddle``, so
the two pipelines differ only in who seeds and scores.

Everything else is ``NAME-subpix``'s: only patches the network scores at least
``min_score`` are refined, each data-parallel worker takes its share of the batch through
the network and the refinement in one task, and a refinement that is not trusted keeps
the network's point. Not trusted here: the fit did not end on a saddle, did not converge
within ``iterations`` steps, or would have moved farther than ``max_shift`` from the
network's point. All patches of a share are refined in one vectorised call (no mosaic is
needed: the refiner takes a (B, H, W) batch and a seed per patch).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from markerbench import Option
from markerbench.toolkit import saddle_refine
from markerbench.toolkit.saddle import DEFAULT_HALF_WINDOW, DEFAULT_ITERATIONS, DEFAULT_SIGMA, DEFAULT_WINDOW_SIGMA

from .onnx_detector import detector_class
from .subpix_refine import DEFAULT_MAX_SHIFT, DEFAULT_MIN_SCORE, SubpixRefinedDetector

#: CNNs served with saddle-point refinement, as ``NAME-saddle``: the fast one, and the
#: most accurate single-pass one (whose better seeds and scores matter on hard data).
SADDLE_MODELS = ("hsmt4ft-s2", "hsmt4ft-wider", "hsmt4ft-s2-robust", "hsmt4ft-wider-robust")

SADDLE_OPTIONS: dict[str, Option] = {
    "sigma": Option(DEFAULT_SIGMA, "Gaussian smoothing of the patch before the fit, px (0 = none; the toolkit's "
                    "default, chosen on the synthetic-easy tune split)", type=float, low=0.0, high=5.0,
                    search=[0.0, 0.7, 1.0, 1.5]),
    "half_window": Option(DEFAULT_HALF_WINDOW, "half-size of the fit window, px (window 2*half_window+1)",
                          type=int, low=1, high=10, search=[2, 3, 4]),
    "window_sigma": Option(DEFAULT_WINDOW_SIGMA, "standard deviation of the fit's Gaussian weights, px "
                           "(0 = uniform)", type=float, low=0.0, high=20.0, search=[1.0, 1.5, 2.0, 3.0]),
    "iterations": Option(DEFAULT_ITERATIONS, "most fit-and-step rounds; a refinement still moving after them "
                         "is not trusted", type=int, low=1, high=100, search=[5, 10, 20]),
    "min_score": Option(DEFAULT_MIN_SCORE, "refine only patches the network scores at least this high (what it "
                        "calls a marker; the rest keep its point)", type=float, low=0.0, high=1.0,
                        search=[0.0, 0.1, 0.5]),
    "max_shift": Option(DEFAULT_MAX_SHIFT, "a refinement that would move farther than this from the CNN's point, "
                        "px, is not trusted (the CNN's point is kept)", type=float, low=0.0, high=12.0,
                        search=[1.5, 3.0, 6.0]),
}


class SaddleRefinedDetector(SubpixRefinedDetector):
    """A patch CNN's detection and score, its position refined to the image's saddle point."""

    options: ClassVar[dict[str, Option]] = SADDLE_OPTIONS

    def refine(self, images: np.ndarray, xy: np.ndarray, score: np.ndarray) -> np.ndarray:
        """The network's (B, 2) positions on (B, H, W) uint8 patches -> refined where its
        (B,) score reaches ``min_score`` and the refinement is trusted."""
        c = self.config
        todo = np.flatnonzero(score >= float(c["min_score"]))
        out = xy.copy()
        if len(todo):
            fit = saddle_refine(images[todo], xy[todo], sigma=float(c["sigma"]), half_window=int(c["half_window"]),
                                window_sigma=float(c["window_sigma"]), iterations=int(c["iterations"]),
                                max_shift=float(c["max_shift"]))
            out[todo[fit.ok]] = fit.xy[fit.ok]
        return out


def saddle_detector_class(base: str, models_dir: Path | None = None) -> type[SaddleRefinedDetector]:
    """``NAME-saddle``: ``NAME``'s ONNX model + saddle-point refinement of its position."""
    plain = detector_class(base, models_dir)
    name = f"{base}-saddle"
    desc = (f"{plain.description} + saddle-point refinement seeded at its position (quadratic fit, "
            "markerbench.toolkit.saddle_refine); the score is the network's, the sub-pixel position the "
            "refiner's (beyond the paper, a hybrid)")
    attrs: dict[str, Any] = {"name": name, "description": desc, "manifest_name": base, "__module__": __name__,
                             "__doc__": f"{desc}. Model file: {plain.model_path.name}."}
    cls_name = "".join(p.capitalize() for p in name.split("-")) + "Detector"
    return type(cls_name, (SaddleRefinedDetector, plain), attrs)


def shipped_saddle_detectors(models_dir: Path | None = None) -> list[type[SaddleRefinedDetector]]:
    """One ``NAME-saddle`` class per model of :data:`SADDLE_MODELS` whose ONNX file is present."""
    from .catalog import onnx_path

    return [saddle_detector_class(n, models_dir) for n in SADDLE_MODELS if onnx_path(n, models_dir).exists()]
