"""Contract checks every detector must pass; used by DetectorContract and check-plugin.

Each check builds a fresh detector, runs it on images made here (never ground truth
passed to the detector) and returns a CheckResult instead of raising, so the CLI can
print a line per check.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from ..detector import Detections, Detector, validate_detections
from ..synthetic.geometry import MarkerParams
from ..synthetic.reference import render_reference

#: Known sub-pixel centres (x, y) in markerbench's convention (origin at the centre of
#: the top-left pixel); their phases cover the pixel so a detector with a half-pixel
#: offset shows a bias of ~0.5 px.
KNOWN_CENTRES = np.array([[11.5, 11.5], [10.25, 12.75], [12.6, 10.3], [11.0, 11.0], [9.8, 13.1],
                          [13.4, 12.2], [10.7, 10.6], [12.1, 12.9]])
MAX_BIAS_PX = 0.25


@dataclass(frozen=True)
class CheckResult:
    name: str
    passed: bool
    message: str


def marker_images(centres: np.ndarray = KNOWN_CENTRES, size: int = 24) -> np.ndarray:
    """Clean Secchi markers at ``centres``, rendered with 16x16 supersampling, as uint8."""
    k = len(centres)
    params = MarkerParams(x=centres[:, 0], y=centres[:, 1], sx=np.full(k, 9.0), sy=np.full(k, 9.0),
                          r1=np.linspace(0.1, 1.4, k), r2=np.zeros(k), dark=np.full(k, 40.0),
                          bright=np.full(k, 210.0), background=np.full(k, 125.0))
    return np.clip(np.rint(render_reference(params, (size, size))), 0, 255).astype(np.uint8)


def _check_valid(det: Detector, image: np.ndarray) -> Detections:
    out = validate_detections(det.name, det.detect(image))
    if out.xy.dtype != np.float64 or out.score.dtype != np.float64:
        raise AssertionError(f"xy/score dtypes {out.xy.dtype}/{out.score.dtype}, expected float64")
    return out


def check_marker_found(det: Detector) -> str:
    found = [len(_check_valid(det, im)) for im in marker_images()]
    if min(found) == 0:
        raise AssertionError(f"no candidate on {found.count(0)} of {len(found)} clean markers")
    return f"candidates on all {len(found)} clean markers"


def check_blank_and_constant(det: Detector) -> str:
    counts = []
    for value in (0, 128, 255):
        counts.append(len(_check_valid(det, np.full((24, 24), value, np.uint8))))
    return f"valid output on blank/constant images ({counts} candidates)"


def check_tiny_images(det: Detector) -> str:
    rng = np.random.default_rng(0)
    for shape in ((1, 1), (2, 2), (3, 5), (8, 8)):
        for im in (np.zeros(shape, np.uint8), rng.integers(0, 256, shape, dtype=np.uint8)):
            try:
                _check_valid(det, im)
            except Exception as exc:
                raise AssertionError(f"image of shape {shape}: {type(exc).__name__}: {exc}") from None
    return "valid output on 1x1 .. 8x8 images"


def check_finite_on_noise(det: Detector) -> str:
    rng = np.random.default_rng(1)
    for _ in range(4):
        _check_valid(det, rng.integers(0, 256, (24, 24), dtype=np.uint8))
    return "finite output on random-noise images"


def check_coordinate_convention(det: Detector) -> str:
    images = marker_images()
    top = np.array([_check_valid(det, im).top().xy[0] for im in images])
    err = top - KNOWN_CENTRES
    dist = np.hypot(err[:, 0], err[:, 1])
    tol = float(type(det).position_tolerance_px)
    if dist.max() > tol:
        i = int(dist.argmax())
        raise AssertionError(f"marker at {tuple(KNOWN_CENTRES[i])} found at {tuple(np.round(top[i], 3))}, "
                             f"{dist[i]:.3f} px away (tolerance {tol} px)")
    bias = err.mean(axis=0)
    if np.abs(bias).max() > MAX_BIAS_PX:
        raise AssertionError(f"mean offset ({bias[0]:+.3f}, {bias[1]:+.3f}) px over {len(images)} markers: "
                             "is the origin at the centre of the top-left pixel?")
    return f"max error {dist.max():.3f} px, bias ({bias[0]:+.3f}, {bias[1]:+.3f}) px"


def check_determinism(det: Detector) -> str:
    images = np.concatenate([marker_images()[:3], np.random.default_rng(2).integers(0, 256, (2, 24, 24), np.uint8)])
    for im in images:
        a, b = det.detect(im), det.detect(im)
        if not (np.array_equal(a.xy, b.xy) and np.array_equal(a.score, b.score)):
            raise AssertionError("two calls on the same image gave different detections")
    return "repeat calls identical"


def check_batch_equals_single(det: Detector) -> str:
    images = np.concatenate([marker_images(), np.zeros((1, 24, 24), np.uint8),
                             np.random.default_rng(3).integers(0, 256, (3, 24, 24), np.uint8)])
    batch = det.detect_batch(images)
    if len(batch) != len(images):
        raise AssertionError(f"detect_batch returned {len(batch)} results for {len(images)} images")
    for i, (im, b) in enumerate(zip(images, batch)):
        s = det.detect(im)
        validate_detections(det.name, b)
        if len(s) != len(b) or not (np.allclose(s.xy, b.xy, atol=1e-4) and np.allclose(s.score, b.score, atol=1e-4)):
            raise AssertionError(f"image {i}: detect_batch differs from detect")
    return f"detect_batch equals detect on {len(images)} images"


def check_input_untouched(det: Detector) -> str:
    im = marker_images()[0]
    before = im.copy()
    det.detect(im)
    det.detect_batch(im[None])
    if not np.array_equal(im, before):
        raise AssertionError("the detector modified its input image")
    return "input images not modified"


CHECKS: dict[str, Callable[[Detector], str]] = {
    "marker_found": check_marker_found,
    "blank_and_constant": check_blank_and_constant,
    "tiny_images": check_tiny_images,
    "finite_on_noise": check_finite_on_noise,
    "coordinate_convention": check_coordinate_convention,
    "determinism": check_determinism,
    "batch_equals_single": check_batch_equals_single,
    "input_untouched": check_input_untouched,
}


def run_check(name: str, make: Callable[[], Detector]) -> CheckResult:
    try:
        return CheckResult(name, True, CHECKS[name](make()))
    except Exception as exc:
        detail = str(exc) if isinstance(exc, AssertionError) else f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
        return CheckResult(name, False, detail)


def run_checks(make: Callable[[], Detector]) -> Iterator[CheckResult]:
    for name in CHECKS:
        yield run_check(name, make)
