"""Everything that touches the chess-corners package: its config, its border, the guarded call.

chess-corners 1.6 facts this module relies on (checked in tests/test_library_facts.py and,
for the coordinates, tests/test_accuracy.py):

- ``Detector(cfg).detect(img)`` takes a C-contiguous (H, W) uint8 array and returns
  ``Detections`` with ``xy`` (N, 2) float32 and ``response`` (N,) float32, rows sorted by
  response (descending), then x, then y.
- ``xy`` is in markerbench's convention already: pixel (0, 0) has its centre at (0, 0).
- Peaks are only searched ``ring radius + NMS radius + refiner margin`` px from the
  border (``detect_peaks_from_response_with_refine_radius``); the refiner margin is its
  radius (centre of mass, saddle point), radius + 1 (Förstner: gradients) or 10 (ML: a
  21x21 patch).
- Images with a side shorter than the ring's diameter (2r + 1) can panic inside Rust
  (slice index out of range); a Rust panic reaches Python as
  ``pyo3_runtime.PanicException``, a BaseException that ``except Exception`` misses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import chess_corners as cc
import numpy as np

from ._options import RING_RADIUS
from .errors import ChessCornersError

#: Half-size of the ML refiner's input patch (the shipped model reads 21x21 patches).
ML_PATCH_RADIUS = 10


def refiner_margin(refiner: str, config: Mapping[str, Any]) -> int:
    """How far from the border, px, the refiner ``refiner`` needs a peak to be."""
    if refiner == "ml":
        return ML_PATCH_RADIUS
    radius = int(config["refiner_radius"])
    return radius + 1 if refiner == "forstner" else radius


def auto_pad(refiner: str, config: Mapping[str, Any]) -> int:
    """The padding, input px, that lets a peak sit on any pixel: the library's border margin.

    The library's margin is counted in the pixels it works on, i.e. after ``upscale``.
    """
    border = RING_RADIUS[config["ring"]] + int(config["nms_radius"]) + refiner_margin(refiner, config)
    return math.ceil(border / int(config["upscale"]))


def min_side(config: Mapping[str, Any]) -> int:
    """Smallest image side, input px, that is handed to the library: the ring's diameter.

    Smaller images have no pixel whose ring lies inside them (and some of them panic the
    library), so they are answered with no detections without calling it.
    """
    return math.ceil((2 * RING_RADIUS[config["ring"]] + 1) / int(config["upscale"]))


def _refiner(refiner: str, config: Mapping[str, Any]) -> Any:
    if refiner == "ml":
        return cc.ChessRefiner.ml()
    if refiner == "center_of_mass":
        cfg = cc.CenterOfMassConfig()
        cfg.radius = int(config["refiner_radius"])
        return cc.ChessRefiner.center_of_mass(cfg)
    if refiner == "forstner":
        cfg = cc.ForstnerConfig()
        cfg.radius = int(config["refiner_radius"])
        cfg.min_trace = float(config["min_trace"])
        cfg.min_det = float(config["min_det"])
        cfg.max_condition_number = float(config["max_condition_number"])
        cfg.max_offset = float(config["max_offset"])
        return cc.ChessRefiner.forstner(cfg)
    if refiner == "saddle_point":
        cfg = cc.SaddlePointConfig()
        cfg.radius = int(config["refiner_radius"])
        cfg.det_margin = float(config["det_margin"])
        cfg.max_offset = float(config["max_offset"])
        cfg.min_abs_det = float(config["min_abs_det"])
        return cc.ChessRefiner.saddle_point(cfg)
    raise ValueError(f"unknown chess-corners refiner {refiner!r}")


def build_config(refiner: str, config: Mapping[str, Any]) -> Any:
    """A ``chess_corners.DetectorConfig`` for ``refiner`` with markerbench options ``config``.

    The orientation fit and the position covariance are switched off: neither is used
    here and both cost time; the library documents positions as identical either way.
    """
    cfg = cc.DetectorConfig.chess()
    cfg.threshold = float(config["threshold"])
    cfg.merge_radius = float(config["merge_radius"])
    cfg.uncertainty = cc.Uncertainty.OFF
    cfg.strategy.chess.ring = cc.ChessRing.BROAD if config["ring"] == "broad" else cc.ChessRing.CANONICAL
    cfg.strategy.chess.refiner = _refiner(refiner, config)
    cfg.detection.nms_radius = int(config["nms_radius"])
    cfg.detection.min_cluster_size = int(config["min_cluster_size"])
    levels = int(config["pyramid_levels"])
    if levels > 1:
        cfg.multiscale = cc.MultiscaleConfig.pyramid(
            levels=levels, min_size=int(config["pyramid_min_size"]),
            refinement_radius=int(config["pyramid_refinement_radius"]))
    factor = int(config["upscale"])
    if factor > 1:
        cfg.upscale = cc.UpscaleConfig.fixed(factor)
    return cfg.without_orientation()


def make_detector(refiner: str, config: Mapping[str, Any]) -> Any:
    """A ``chess_corners.Detector`` (reused across images: it keeps its scratch buffers)."""
    return cc.Detector(build_config(refiner, config))


def guarded_detect(detector: Any, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the library on a C-contiguous (H, W) uint8 ``image``: (N, 2) float64 xy, (N,) float64 response.

    Whatever the library raises - a Rust panic (a BaseException) included - comes back
    as ChessCornersError; KeyboardInterrupt and SystemExit pass through untouched.
    """
    try:
        out = detector.detect(image)
        xy, response = out.xy, out.response
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # noqa: B036 - a Rust panic is a BaseException
        raise ChessCornersError(
            f"chess-corners failed on a {image.shape[1]}x{image.shape[0]} image: "
            f"{type(exc).__name__}: {exc}") from exc
    return (np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(response, dtype=np.float64).reshape(-1))
