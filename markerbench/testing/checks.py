"""Contract checks every detector must pass; used by DetectorContract and check-plugin.

Each check builds a fresh detector, runs it on images made here (never ground truth
passed to the detector) and returns a CheckResult instead of raising, so the CLI can
print a line per check. With an ``Isolation`` (``markerbench check-plugin`` passes one),
each check runs in the detector's worker process, so a check that hangs, panics, exits
or crashes is a failed check with its reason and the next check gets a fresh worker.

Patch detectors are checked on 24x24 marker patches (the top candidate must be the
marker). A detector without "patch" in its modes, or one whose ``contract_scene()``
returns a scene, is checked on a scene instead: an image with several exactly known
points (its own rendering, or the kit's frame of Secchi markers), where every true point
must be found (nearest candidate, with the same id when the scene has ids).
"""

from __future__ import annotations

import traceback
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from markerbench.detector import Detections, Detector, validate_detections
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.reference import render_reference
from markerbench.datasets.synthetic.render import render_batch
from markerbench.running.isolation import (CHECK_BUDGET_S, DetectorSpec, Isolation, IsolationWarning, Worker,
                                           WorkerFailure, describe_exception)

#: Known sub-pixel centres (x, y) in markerbench's convention (origin at the centre of
#: the top-left pixel); their phases cover the pixel so a detector with a half-pixel
#: offset shows a bias of ~0.5 px.
KNOWN_CENTRES = np.array([[11.5, 11.5], [10.25, 12.75], [12.6, 10.3], [11.0, 11.0], [9.8, 13.1],
                          [13.4, 12.2], [10.7, 10.6], [12.1, 12.9]])
MAX_BIAS_PX = 0.25
#: A true point of a scene counts as found by a candidate this close (the matching radius).
FOUND_RADIUS_PX = 4.0
#: The kit's frame scene for frame-only X-corner detectors: (H, W) and known marker
#: centres, spread over the frame, their phases covering the pixel.
FRAME_SHAPE = (120, 160)
FRAME_CENTRES = np.array([[27.5, 30.5], [80.25, 29.75], [132.6, 31.3], [28.0, 90.0], [79.8, 89.1],
                          [133.4, 88.2]])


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


def frame_scene(centres: np.ndarray = FRAME_CENTRES, shape: tuple[int, int] = FRAME_SHAPE) -> np.ndarray:
    """Clean Secchi markers at ``centres`` in one frame, rendered exactly (box filter), as uint8."""
    k = len(centres)
    params = MarkerParams(x=centres[:, 0], y=centres[:, 1], sx=np.full(k, 9.0), sy=np.full(k, 9.0),
                          r1=np.linspace(0.1, 1.4, k), r2=np.zeros(k), dark=np.full(k, 40.0),
                          bright=np.full(k, 210.0), background=np.full(k, 125.0))
    layers = render_batch(params, shape).astype(np.float64)  # one marker per layer, disjoint discs
    return np.clip(np.rint(125.0 + (layers - 125.0).sum(axis=0)), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Scene:
    image: np.ndarray  # (H, W) uint8
    xy: np.ndarray  # (M, 2) true points
    ids: np.ndarray | None  # (M,) or None


def contract_scene(det: Detector) -> Scene | None:
    """The scene ``det`` is checked on, or None for the patch checks (see the module docstring)."""
    got = det.contract_scene()
    if got is None:
        if "patch" in type(det).modes:
            return None
        return Scene(frame_scene(), FRAME_CENTRES.copy(), None)
    image, xy, ids = got
    image = np.asarray(image)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if image.ndim != 2 or image.dtype != np.uint8 or len(xy) == 0:
        raise AssertionError(f"contract_scene() gave an image {image.shape} {image.dtype} with {len(xy)} points; "
                             "expected a 2-D uint8 image with at least one point")
    if ids is not None:
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.shape != (len(xy),):
            raise AssertionError(f"contract_scene() gave {len(xy)} points but {ids.shape} ids")
    return Scene(image, xy, ids)


def _scene_errors(det: Detector, scene: Scene) -> np.ndarray:
    """(M, 2) offset of the nearest candidate (with the same id, if any) from each true point; NaN: none."""
    out = _check_valid(det, scene.image)
    if scene.ids is not None and out.ids is None and len(out):
        raise AssertionError("the scene has ids but the detector returned none")
    err = np.full((len(scene.xy), 2), np.nan)
    for i, p in enumerate(scene.xy):
        if scene.ids is None:
            cand = out.xy
        else:
            cand = out.xy[out.ids == scene.ids[i]] if out.ids is not None else out.xy[:0]
        if len(cand):
            d = cand - p
            err[i] = d[int(np.argmin(np.hypot(d[:, 0], d[:, 1])))]
    return err


def _scene_images(det: Detector, scene: Scene | None) -> np.ndarray | None:
    """Scene-shaped test images: the scene, a blank and two noise frames (None: patch checks)."""
    if scene is None:
        return None
    rng = np.random.default_rng(4)
    shape = scene.image.shape
    return np.stack([scene.image, np.zeros(shape, np.uint8), *rng.integers(0, 256, (2, *shape), dtype=np.uint8)])


def _same(a: Detections, b: Detections, atol: float = 0.0) -> bool:
    if len(a) != len(b) or (a.ids is None) != (b.ids is None):
        return False
    if a.ids is not None and not np.array_equal(a.ids, b.ids):
        return False
    if atol == 0.0:
        return np.array_equal(a.xy, b.xy) and np.array_equal(a.score, b.score)
    return np.allclose(a.xy, b.xy, atol=atol) and np.allclose(a.score, b.score, atol=atol)


def _check_valid(det: Detector, image: np.ndarray) -> Detections:
    out = validate_detections(det.name, det.detect(image))
    if out.xy.dtype != np.float64 or out.score.dtype != np.float64:
        raise AssertionError(f"xy/score dtypes {out.xy.dtype}/{out.score.dtype}, expected float64")
    return out


def check_marker_found(det: Detector) -> str:
    scene = contract_scene(det)
    if scene is not None:
        dist = np.hypot(*_scene_errors(det, scene).T)
        missed = ~(dist <= FOUND_RADIUS_PX)  # also True for NaN (nothing with that id)
        if missed.any():
            i = int(np.flatnonzero(missed)[0])
            what = "" if scene.ids is None else f" (id {scene.ids[i]})"
            raise AssertionError(f"{int(missed.sum())} of {len(dist)} scene points not found within "
                                 f"{FOUND_RADIUS_PX} px, e.g. {tuple(np.round(scene.xy[i], 3).tolist())}{what}")
        return f"all {len(dist)} scene points found within {FOUND_RADIUS_PX} px"
    found = [len(_check_valid(det, im)) for im in marker_images()]
    if min(found) == 0:
        raise AssertionError(f"no candidate on {found.count(0)} of {len(found)} clean markers")
    return f"candidates on all {len(found)} clean markers"


def check_blank_and_constant(det: Detector) -> str:
    counts = []
    scene = contract_scene(det)
    shapes = [(24, 24)] + ([scene.image.shape] if scene is not None else [])
    for shape in shapes:
        for value in (0, 128, 255):
            counts.append(len(_check_valid(det, np.full(shape, value, np.uint8))))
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
    scene = contract_scene(det)
    if scene is not None:
        for _ in range(2):
            _check_valid(det, rng.integers(0, 256, scene.image.shape, dtype=np.uint8))
    return "finite output on random-noise images"


def check_coordinate_convention(det: Detector) -> str:
    scene = contract_scene(det)
    if scene is not None:
        return _scene_convention(det, scene)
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


def _scene_convention(det: Detector, scene: Scene) -> str:
    err = _scene_errors(det, scene)
    dist = np.hypot(err[:, 0], err[:, 1])
    tol = float(type(det).position_tolerance_px)
    bad = ~(dist <= tol)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        got = "nothing" if np.isnan(dist[i]) else f"{dist[i]:.3f} px away"
        raise AssertionError(f"{int(bad.sum())} of {len(dist)} scene points farther than {tol} px from every "
                             f"candidate, e.g. {tuple(np.round(scene.xy[i], 3).tolist())}: {got}")
    bias = err.mean(axis=0)
    if np.abs(bias).max() > MAX_BIAS_PX:
        raise AssertionError(f"mean offset ({bias[0]:+.3f}, {bias[1]:+.3f}) px over {len(dist)} scene points: "
                             "is the origin at the centre of the top-left pixel?")
    return f"max error {dist.max():.3f} px, bias ({bias[0]:+.3f}, {bias[1]:+.3f}) px over {len(dist)} scene points"


def check_determinism(det: Detector) -> str:
    frames = _scene_images(det, contract_scene(det))
    if frames is not None:
        for im in frames:
            if not _same(det.detect(im), det.detect(im)):
                raise AssertionError("two calls on the same image gave different detections")
        return "repeat calls identical"
    images = np.concatenate([marker_images()[:3], np.random.default_rng(2).integers(0, 256, (2, 24, 24), np.uint8)])
    for im in images:
        a, b = det.detect(im), det.detect(im)
        if not (np.array_equal(a.xy, b.xy) and np.array_equal(a.score, b.score)):
            raise AssertionError("two calls on the same image gave different detections")
    return "repeat calls identical"


def check_batch_equals_single(det: Detector) -> str:
    frames = _scene_images(det, contract_scene(det))
    if frames is not None:
        batch = det.detect_batch(frames)
        if len(batch) != len(frames):
            raise AssertionError(f"detect_batch returned {len(batch)} results for {len(frames)} images")
        for i, (im, b) in enumerate(zip(frames, batch)):
            validate_detections(det.name, b)
            if not _same(det.detect(im), b, atol=1e-4):
                raise AssertionError(f"image {i}: detect_batch differs from detect")
        return f"detect_batch equals detect on {len(frames)} images"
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
    scene = contract_scene(det)
    im = marker_images()[0] if scene is None else scene.image.copy()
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


#: A detector factory the kit accepts: a Detector class (built with its defaults), a
#: DetectorSpec, or any callable returning a Detector (which runs in-process only).
Factory = Callable[[], Detector] | type | DetectorSpec


def _check_here(name: str, make: Callable[[], Detector]) -> CheckResult:
    """Run check ``name`` in this process; an Exception is a failed check, a BaseException propagates."""
    try:
        return CheckResult(name, True, CHECKS[name](make()))
    except Exception as exc:
        detail = str(exc) if isinstance(exc, AssertionError) else f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
        return CheckResult(name, False, detail)


def _check_task(name: str, spec: DetectorSpec) -> CheckResult:
    """In a worker process: one check on a fresh detector (a BaseException kills the worker, as it should)."""
    return _check_here(name, spec.build)


def run_check(name: str, make: Factory, isolation: Isolation | None = None) -> CheckResult:
    """Check ``name`` on a detector from ``make``; never raises for the detector's sake.

    In this process (the default) a BaseException from the detector (SystemExit, a panic)
    is a failed check too; with an enabled ``isolation`` the check runs in a worker process
    (see :func:`run_checks`)."""
    if isolation is not None and isolation.enabled:
        return next(run_checks(make, isolation, names=[name]))
    build = make.build if isinstance(make, DetectorSpec) else make
    try:
        return _check_here(name, build)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        return CheckResult(name, False, f"{describe_exception(exc)}\n{traceback.format_exc(limit=4)}")


def _spec(make: Factory) -> DetectorSpec | str:
    if isinstance(make, DetectorSpec):
        return make
    if isinstance(make, type) and issubclass(make, Detector):
        return DetectorSpec.of(make)
    return "a detector factory that is not a Detector class cannot be sent to a worker process"


def _failed(name: str, exc: WorkerFailure) -> CheckResult:
    tail = exc.traceback_text.strip().splitlines()[-6:]
    return CheckResult(name, False, "\n".join([exc.reason, *tail]) if tail else exc.reason)


def run_checks(make: Factory, isolation: Isolation | None = None,
               names: Sequence[str] | None = None) -> Iterator[CheckResult]:
    """Every check (or ``names``) on detectors from ``make``, one CheckResult each, in CHECKS order.

    With an enabled ``isolation`` and a ``make`` that can travel (a Detector class or a
    DetectorSpec) the checks run in a worker process under its time and memory limits
    (``CHECK_BUDGET_S`` each unless ``isolation.time_limit`` is set): a check that hangs,
    panics, exits or crashes fails with its reason, and the next check starts a new worker.
    """
    names = list(CHECKS if names is None else names)
    spec = _spec(make) if isolation is not None and isolation.enabled else None
    if isinstance(spec, str):
        warnings.warn(f"{spec}; the checks run in this process", IsolationWarning, stacklevel=2)
        spec = None
    if spec is None:
        for name in names:
            yield run_check(name, make)
        return
    assert isolation is not None
    worker: Worker | None = None
    try:
        for name in names:
            try:
                if worker is None or not worker.alive:
                    worker = Worker(isolation, str(getattr(make, "name", "") or name))
                result: Any = worker.call(_check_task, name, spec, budget=isolation.budget(base=CHECK_BUDGET_S),
                                          what=f"{name} check")
            except WorkerFailure as exc:
                result = _failed(name, exc)
            yield result
    finally:
        if worker is not None:
            worker.close()
