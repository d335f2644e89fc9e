"""Detectors that run an exported ONNX file with ONNX Runtime (numpy + onnxruntime only).

Output convention of every network here: x, y normalised to [0, 1] of the patch (through
a sigmoid, or linear for hsmt4ft-pos-relu and the hsmt4ft-s2-refine cascade) in pixel-EDGE
units (0 = left edge of the first pixel, 1 = right edge of the last), so in markerbench's pixel-centre convention ``x_px = x_norm * W - 0.5`` (the
training targets use the inverse, ``(x + 0.5) / W``). The score is the confidence P
(a constant 1.0 for the position-only nets, which set ``constant_score``).
"""

from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from markerbench import Detections, Detector

from .catalog import PATCH, ModelSpec, base_name, manifest_path, onnx_path, spec_of

DEFAULT_BATCH = 256
BATCH_CANDIDATES = (32, 64, 128, 256, 512, 1024)


def make_session(path: str | Path, threads: int | None = None) -> Any:
    """An ONNX Runtime CPU session tuned for throughput: full graph optimisation,
    ``threads`` intra-op threads (None = ONNX Runtime's default, all cores), one inter-op
    thread, sequential execution."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.intra_op_num_threads = int(threads) if threads else 0
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    # Idle intra-op threads would otherwise spin for tens of ms after each run and slow
    # whatever is timed next (seen here: the next detector 2-3x slower).
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def choose_batch_size(run: Callable[[np.ndarray], Any], candidates: Sequence[int] = BATCH_CANDIDATES,
                      total: int = 8192, repeats: int = 3, shape: tuple[int, int] = (PATCH, PATCH),
                      seed: int = 0) -> tuple[int, dict[int, float]]:
    """Measure images/s of ``run(float32 (B,1,H,W))`` per batch size; return the best and the table.

    Each candidate pushes ``total`` images through ``run`` in batches of that size,
    after one warm-up batch; the median of ``repeats`` counts.
    """
    rng = np.random.default_rng(seed)
    x = rng.random((max(candidates), 1, *shape), dtype=np.float32)
    rates: dict[int, float] = {}
    for bs in candidates:
        xb = x[:bs]
        run(xb)
        calls = max(1, total // bs)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(calls):
                run(xb)
            times.append(time.perf_counter() - t0)
        rates[bs] = calls * bs / float(np.median(times))
    best = max(rates, key=rates.get)
    return best, rates


def read_manifest(name: str, models_dir: Path | None = None) -> dict[str, Any]:
    path = manifest_path(name, models_dir)
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def thread_budget(threads: int | None) -> int:
    """The number of threads ``threads`` stands for: itself, or (None) the CPUs this process may use."""
    if threads:
        return max(1, int(threads))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


#: Guards the lazy creation of a session, which the data-parallel workers may race for.
_SESSION_LOCK = threading.Lock()


class LazySession:
    """An ONNX Runtime session for ``model_path``, made on first use and remade when
    ``set_threads`` changes the thread count (shared by the patch and frame detectors).

    ``data_parallel`` False: one run at a time, spread over ``threads`` intra-op threads
    (what one large whole-frame input needs). True: ``workers`` (= the thread budget)
    Python threads each run a share of the batch on a 1-thread session at the same time;
    ONNX Runtime's ``run`` may be called concurrently and releases the GIL. For the small
    patch nets that is 5-50 % faster than intra-op threading on these two cores (the
    layers are too small to split well; ``benchmarks/onnx_threading.py`` measures it).
    """

    model_path: ClassVar[Path]
    data_parallel: ClassVar[bool] = False
    threads: int | None
    _session: Any = None
    _session_threads: int | None = None
    _pool: ThreadPoolExecutor | None = None
    _pool_key: tuple[int, int] = (0, 0)
    _input: str = "image"
    _output: str = "xyp"

    def set_threads(self, threads: int | None) -> None:
        super().set_threads(threads)  # type: ignore[misc]
        if self._session is not None and threads != self._session_threads:
            self._session = None  # rebuilt lazily with the new thread count

    @property
    def workers(self) -> int:
        """Concurrent runs: the thread budget when data-parallel, else 1."""
        return thread_budget(getattr(self, "threads", None)) if self.data_parallel else 1

    @property
    def session(self) -> Any:
        if self._session is None:
            with _SESSION_LOCK:
                if self._session is None:
                    intra = 1 if self.workers > 1 else self.threads
                    session = make_session(self.model_path, intra)
                    self._input = session.get_inputs()[0].name
                    self._output = session.get_outputs()[0].name
                    self._session_threads = self.threads
                    self._session = session
        return self._session

    def map_runs(self, fn: Callable[[np.ndarray], np.ndarray], chunks: list[np.ndarray]) -> list[np.ndarray]:
        """``[fn(c) for c in chunks]``, on ``workers`` threads when there is more than one chunk."""
        workers = self.workers
        if workers <= 1 or len(chunks) <= 1:
            return [fn(c) for c in chunks]
        if self._pool is None or self._pool_key != (workers, os.getpid()):  # a forked child has no pool threads
            self._close_pool()
            self._pool = ThreadPoolExecutor(workers, thread_name_prefix=f"{type(self).__name__}-run")
            self._pool_key = (workers, os.getpid())
        return list(self._pool.map(fn, chunks))

    def _close_pool(self) -> None:
        if self._pool is not None:
            if self._pool_key[1] == os.getpid():
                self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:
        pool = self.__dict__.get("_pool")
        if pool is not None:
            pool.shutdown(wait=False)


class OnnxPatchDetector(LazySession, Detector):
    """Base of the CNN detectors: a 24x24 patch model in an ONNX file.

    Subclasses set ``model_path`` (and the usual Detector class attributes). The session
    is created lazily and recreated when :meth:`set_threads` changes the thread count.
    """

    model_path: ClassVar[Path]
    spec: ClassVar[ModelSpec]
    data_parallel: ClassVar[bool] = True
    #: Whose manifest holds the measured batch size (the model file's stem by default).
    manifest_name: ClassVar[str | None] = None
    #: Network passes per image (test-time augmentation runs several).
    views: ClassVar[int] = 1
    batch_size: int = DEFAULT_BATCH
    modes: ClassVar[frozenset[str]] = frozenset({"patch"})
    input_shape: ClassVar[tuple[int, int] | None] = (PATCH, PATCH)

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        manifest = read_manifest(self.manifest_name or self.name, self.model_path.parent)
        self.batch_size = int(manifest.get("batch_size") or DEFAULT_BATCH)
        macs = manifest.get("macs_per_patch")
        #: network multiply-adds per image, for the report's effective GFLOP/s
        self.macs_per_image = int(macs) * self.views if macs else None

    def run_raw(self, x: np.ndarray) -> np.ndarray:
        """float32 (B,1,24,24) in [0,1] -> (B, C) network outputs."""
        out = self.session.run([self._output], {self._input: x})[0]
        return np.asarray(out, dtype=np.float64).reshape(len(x), -1)

    def detect(self, image: np.ndarray) -> Detections:
        image = np.asarray(image)
        if image.ndim != 2:
            raise ValueError(f"{self.name}: expected a 2-D image, got shape {image.shape}")
        return self.detect_batch(image[None])[0]

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        if not isinstance(images, np.ndarray):
            shapes = {np.shape(im) for im in images}
            if len(shapes) != 1:
                return [self.detect(im) for im in images]
            images = np.stack([np.asarray(im) for im in images]) if len(images) else np.zeros((0, PATCH, PATCH), np.uint8)
        if images.ndim != 3:
            raise ValueError(f"{self.name}: expected a B x H x W batch, got shape {images.shape}")
        b, h, w = images.shape
        if b == 0:
            return []
        if h < PATCH or w < PATCH:
            return [Detections.empty() for _ in range(b)]
        if (h, w) != (PATCH, PATCH):
            raise ValueError(f"{self.name} is a {PATCH}x{PATCH} patch model; got {h}x{w} images "
                             f"(crop {PATCH}x{PATCH} patches around the candidates)")
        x = images.astype(np.float32)  # a copy: the caller's images are never touched
        x *= np.float32(1.0 / 255.0)
        x = x.reshape(b, 1, h, w)
        return Detections.singles(*self.locate(images, x))

    def locate(self, images: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, H, W) uint8 patches and their (B, 1, H, W) float32 input -> (B, 2) pixel
        positions and (B,) scores; ``subpix_refine`` overrides it to refine the positions."""
        return self.positions(self.predict(x), images.shape[2], images.shape[1])

    def positions(self, out: np.ndarray, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
        """Network outputs (B, C) -> (B, 2) pixel-centre positions and (B,) scores."""
        score = np.ones(len(out)) if self.constant_score or out.shape[1] < 3 else out[:, 2]
        return out[:, :2] * np.array([w, h], dtype=np.float64) - 0.5, score

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(B, 1, 24, 24) float32 -> (B, C): normalised x, y (pixel-edge units) and confidence.

        Runs batches of ``batch_size`` (measured at export on one thread, which is what
        each data-parallel worker has), smaller when that leaves a worker idle.
        """
        bs = max(1, int(self.batch_size))
        if self.workers > 1:
            bs = min(bs, max(1, -(-len(x) // self.workers)))
        return np.concatenate(self.map_runs(self.run_raw, [x[i : i + bs] for i in range(0, len(x), bs)]))

    def predict_serial(self, x: np.ndarray) -> np.ndarray:
        """:meth:`predict` for the plain network on the calling thread alone (inside a worker)."""
        bs = max(1, int(self.batch_size))
        return np.concatenate([self.run_raw(x[i : i + bs]) for i in range(0, len(x), bs)])


class TtaPatchDetector(OnnxPatchDetector):
    """Test-time augmentation over the marker's symmetries (beyond the paper).

    A Secchi disk mirrored left-right, top-bottom or both is again a Secchi disk, so
    the network sees the patch in several mirror views; each prediction is mapped back
    (a mirrored normalised x is 1 - x) and they are averaged, as is the confidence. Errors
    that are not mirror-symmetric (the network's own biases and much of its variance)
    cancel; it costs one network pass per view.
    """

    #: (flip x, flip y) of each view; the first is the patch as it is.
    mirrors: ClassVar[tuple[tuple[bool, bool], ...]] = ((False, False), (True, False), (False, True), (True, True))
    views: ClassVar[int] = 4

    def predict(self, x: np.ndarray) -> np.ndarray:
        b = len(x)
        views = [x[..., :: -1 if fy else 1, :: -1 if fx else 1] for fx, fy in self.mirrors]
        out = super().predict(np.ascontiguousarray(np.concatenate(views))).reshape(len(views), b, -1)
        for k, (fx, fy) in enumerate(self.mirrors):
            if fx:
                out[k, :, 0] = 1.0 - out[k, :, 0]
            if fy:
                out[k, :, 1] = 1.0 - out[k, :, 1]
        return out.mean(axis=0)


#: Shipped fp32 models also served with test-time augmentation, as ``NAME-tta`` (4 views).
#: hsmt4ft-wider-tta is the most accurate CNN point of the front, at 16x hsmt4ft's cost
#: (4,000 synthetic-easy test positives: 0.045 px, hsmt4ft-tta 0.047 in the same run).
TTA_MODELS = ("hsmt4ft", "hsmt4ft-wider", "hsmt4ft-s2", "mixed-centroid", "hsmt4ft-medium")
#: ... and as ``NAME-tta2``: the patch and its left-right mirror, half the cost of 4 views
#: (hsmt4ft, 4,000 synthetic-easy test samples, reference report: 1 view 0.0827 px, 2 views 0.0602, 4 views 0.0461).
TTA2_MODELS = ("hsmt4ft",)
#: Models served only through their mirror average, because their single pass fails the
#: contract's coordinate check (`markerbench check-plugin`) and the average passes:
#: hsmt4ft-medium (one clean marker 1.20 px off against 1.0; the average's worst is 0.57 px).
#: mixed-centroid was here until its weights were fine-tuned on half synthetic-easy-anybg
#: (checkpoints/mixed-centroid-anybg2): trained on synthetic-easy alone its single pass was
#: (-0.05, -0.26) px off on the contract's 8 markers, whose background (125 on dark 40) lies
#: outside easy's dark + 0..60; now (+0.02, -0.19), within the 0.25 px check.
TTA_ONLY = ("hsmt4ft-medium",)


def tta_detector_class(base: str, models_dir: Path | None = None, views: int = 4) -> type[TtaPatchDetector]:
    """``NAME-tta`` (4 mirror views) or ``NAME-tta2`` (the patch and its left-right mirror)."""
    if views not in (2, 4):
        raise ValueError(f"test-time augmentation takes 2 or 4 views, not {views}")
    plain = detector_class(base, models_dir)
    name = f"{base}-tta" if views == 4 else f"{base}-tta2"
    what = "4 mirror views" if views == 4 else "the patch and its left-right mirror"
    desc = f"{plain.description} [test-time augmentation: {what} averaged, {views}x the network passes]"
    attrs = {"name": name, "description": desc, "manifest_name": base, "__module__": __name__,
             "views": views, "mirrors": TtaPatchDetector.mirrors[:views],
             "__doc__": f"{desc}. Model file: {plain.model_path.name}."}
    cls_name = "".join(p.capitalize() for p in name.split("-")) + "Detector"
    return type(cls_name, (TtaPatchDetector, plain), attrs)


def detector_class(name: str, models_dir: Path | None = None) -> type[OnnxPatchDetector]:
    """The Detector class serving ``models_dir/name.onnx`` (which need not exist yet)."""
    spec = spec_of(name)
    _, variant = base_name(name)
    path = onnx_path(name, models_dir)
    desc = spec.description
    tol = spec.tolerance_px
    if variant == "fp16":
        desc = f"{desc} [fp16 weights]"
    elif variant == "int8":
        desc = f"{desc} [int8 static quantisation, calibrated on the tune split]"
        tol = tol + 0.25  # quantisation moves positions by a few hundredths of a pixel on average, more at worst
    attrs = {
        "name": name,
        "description": desc,
        "modes": frozenset({"patch"}),
        "raw_input": spec.raw_input,
        "constant_score": spec.position_only,
        "position_tolerance_px": tol,
        "model_path": path,
        "spec": spec,
        "__doc__": f"{desc}. Model file: {path.name} (manifest {path.with_suffix('.json').name}).",
        "__module__": __name__,
    }
    cls_name = "".join(p.capitalize() for p in name.split("-")) + "Detector"
    return type(cls_name, (OnnxPatchDetector,), attrs)


def shipped_detectors(models_dir: Path | None = None) -> list[type[OnnxPatchDetector]]:
    """One class per model file present (a model not exported yet is simply absent)."""
    from .catalog import all_names

    plain = [detector_class(n, models_dir) for n in all_names()
             if onnx_path(n, models_dir).exists() and n not in TTA_ONLY]
    def servable(n: str) -> bool:
        return onnx_path(n, models_dir).exists() and not spec_of(n).raw_input  # mirroring breaks a Bayer phase

    tta = [tta_detector_class(n, models_dir) for n in TTA_MODELS if servable(n)]
    tta2 = [tta_detector_class(n, models_dir, views=2) for n in TTA2_MODELS if servable(n)]
    from .subpix_refine import SUBPIX_MODELS, subpix_detector_class

    subpix = [subpix_detector_class(n, models_dir) for n in SUBPIX_MODELS if servable(n)]
    return [*plain, *tta, *tta2, *subpix]
