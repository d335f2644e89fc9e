"""The detector contract: the ``Detector`` base class and the ``Detections`` value type.

Coordinates everywhere are (x, y) in pixels, float64, x to the right, y down, with the
origin at the CENTRE of the top-left pixel (OpenCV's convention): a marker centred
exactly between the four middle pixels of a 24x24 patch is at (11.5, 11.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from markerbench.errors import DetectorError
from markerbench.options import Option, resolve_options

MODES = frozenset({"patch", "frame"})
#: The values ``Detector.input_bit_depth`` may take.
INPUT_BIT_DEPTHS = frozenset({8, 16})


#: dtype kinds accepted for coordinates (signed, unsigned, float) and, with bool, scores.
_REAL_KINDS = "iuf"
_SCORE_KINDS = "biuf"
_INT64 = np.iinfo(np.int64)


class InvalidDetections(DetectorError, ValueError):
    """A ``Detections`` built from arrays of the wrong shape or kind (a detector bug).

    A ``ValueError`` too, so code that guards a conversion with ``except ValueError``
    keeps working; the runner turns it into the detector's failed row like any error.
    """


def _as_array(label: str, value: Any) -> np.ndarray:
    try:
        return np.asarray(value)
    except Exception as exc:  # ragged lists, GPU tensors, objects numpy cannot read
        raise InvalidDetections(f"{label} could not be read as an array ({type(exc).__name__}: {exc})") from None


def _kind_problem(label: str, arr: np.ndarray, kinds: str) -> str | None:
    if arr.dtype.kind in kinds:
        return None
    what = {"c": "complex numbers", "b": "booleans", "O": "Python objects, not numbers",
            "U": "strings", "S": "bytes", "M": "dates", "m": "time deltas", "V": "records"}.get(arr.dtype.kind, "")
    return f"{label} has dtype {arr.dtype}" + (f" ({what})" if what else "") + "; expected real numbers"


def _check_xy(value: Any) -> np.ndarray:
    """``value`` as the (N, 2) float64 coordinate array, or InvalidDetections saying why not.

    Nothing is reshaped: a transposed (2, N) array or a flat (2N,) one would otherwise
    become N points whose x and y are the wrong numbers, silently.
    """
    arr = _as_array("xy", value)
    if arr.size == 0:  # whatever its dtype, an empty array holds no bad number
        if arr.shape not in ((0,), (0, 2)):
            raise InvalidDetections(f"xy has shape {arr.shape}; an empty result is (0, 2) or (0,)")
        return arr if arr.shape == (0, 2) and arr.dtype == np.float64 else np.zeros((0, 2))
    problem = _kind_problem("xy", arr, _REAL_KINDS)
    if problem:
        raise InvalidDetections(problem)
    if arr.ndim != 2 or arr.shape[1] != 2:
        hint = " (a (2, N) array looks transposed: pass xy.T)" if arr.ndim == 2 and arr.shape[0] == 2 else ""
        raise InvalidDetections(f"xy has shape {arr.shape}; expected (N, 2) rows of (x, y){hint}")
    return arr.astype(np.float64, copy=False)


def _check_score(value: Any, n: int) -> np.ndarray:
    arr = _as_array("score", value)
    if n == 0 and arr.shape == (0,):
        return arr if arr.dtype == np.float64 else np.zeros(0)
    problem = _kind_problem("score", arr, _SCORE_KINDS)
    if problem:
        raise InvalidDetections(problem)
    if arr.shape != (n,):
        raise InvalidDetections(f"score has shape {arr.shape} for {n} points; expected ({n},)")
    return arr.astype(np.float64, copy=False)


def _check_ids(value: Any, n: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = _as_array("ids", value)
    if n == 0 and arr.shape == (0,):
        return arr if arr.dtype == np.int64 else np.zeros(0, dtype=np.int64)
    if arr.shape != (n,):
        raise InvalidDetections(f"ids has shape {arr.shape} for {n} points; expected ({n},) or None")
    kind = arr.dtype.kind
    if kind == "f":  # integral floats (e.g. from a NumPy computation) are accepted, fractions are not
        if not (np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))):
            raise InvalidDetections(f"ids hold non-integer values ({_first_bad_id(arr)}); expected integers")
    elif kind not in "iu":
        raise InvalidDetections(f"ids have dtype {arr.dtype}; expected integers")
    if arr.size and (arr.min() < _INT64.min or arr.max() > _INT64.max):
        raise InvalidDetections("ids do not fit in 64-bit signed integers")
    return arr.astype(np.int64, copy=False)


def _first_bad_id(arr: np.ndarray) -> str:
    bad = ~(np.isfinite(arr) & (arr == np.round(np.nan_to_num(arr))))
    i = int(np.argmax(bad))
    return f"ids[{i}] = {arr[i].item()!r}"


@dataclass(frozen=True)
class Detections:
    """Candidate marker centres found in one image.

    Attributes:
        xy: (N, 2) float64 array of (x, y) pixel coordinates, origin at the centre of the
            top-left pixel.
        score: (N,) float64 confidence, higher is more confident.
        ids: optional (N,) int64 identities for coded markers (e.g. ArUco id * 4 + corner).

    Construction checks the shapes and kinds and converts to float64 / int64; it never
    reshapes. ``xy`` must be (N, 2) real numbers (an empty result may be (0, 2) or (0,)),
    ``score`` (N,) real numbers (or booleans), ``ids`` None or (N,) integers. Anything
    else raises :class:`InvalidDetections`. Finiteness is checked by
    :func:`validate_detections`, which the runner applies to every result.
    """

    xy: np.ndarray
    score: np.ndarray
    ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        xy = _check_xy(self.xy)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "score", _check_score(self.score, len(xy)))
        object.__setattr__(self, "ids", _check_ids(self.ids, len(xy)))

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 2)), np.zeros(0))

    @classmethod
    def singles(cls, xy: np.ndarray, score: np.ndarray) -> list["Detections"]:
        """One single-candidate Detections per image from (B, 2) ``xy`` and (B,) ``score``.

        What a batched patch detector returns; the arrays are converted and checked once
        for the whole batch instead of once per image (about 1 us less per image).
        """
        xy_arr = _check_xy(xy)
        score_arr = _as_array("score", score)
        if score_arr.ndim == 1 and len(score_arr) != len(xy_arr):
            raise InvalidDetections(f"Detections.singles: {len(xy_arr)} points but {len(score_arr)} scores")
        score_arr = _check_score(score_arr, len(xy_arr))
        new, put = object.__new__, object.__setattr__  # the fields are already what __post_init__ makes
        out = []
        for p, s in zip(xy_arr[:, None, :], score_arr[:, None]):
            d = new(cls)
            put(d, "xy", p)
            put(d, "score", s)
            put(d, "ids", None)
            out.append(d)
        return out

    @classmethod
    def single(cls, x: float, y: float, score: float) -> "Detections":
        return cls(np.array([[x, y]], dtype=np.float64), np.array([score], dtype=np.float64))

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    def top(self) -> "Detections":
        """The single highest-scoring candidate (empty if there is none)."""
        if len(self) <= 1:
            return self
        i = int(np.argmax(self.score))
        ids = None if self.ids is None else self.ids[i : i + 1]
        return Detections(self.xy[i : i + 1], self.score[i : i + 1], ids)


def validate_detections(name: str, det: Any) -> Detections:
    """Check what detector ``name`` returned; raise DetectorError naming it and the problem.

    Every field is checked again (shape, kind, finiteness), not trusted from construction:
    the arrays are mutable, and ``object.__new__`` or ``dataclasses.replace`` tricks skip
    ``__post_init__``. Returns ``det``, or a copy with converted fields when they needed
    converting.
    """
    if not isinstance(det, Detections):
        raise DetectorError(f"{name} returned {type(det).__name__}, expected Detections")
    try:
        xy = _check_xy(det.xy)
        score = _check_score(det.score, len(xy))
        ids = _check_ids(det.ids, len(xy))
    except InvalidDetections as exc:
        raise DetectorError(f"{name} returned invalid Detections: {exc}") from None
    finite_xy = np.isfinite(xy)
    if not finite_xy.all():
        i = int(np.argmin(finite_xy.all(axis=1)))
        raise DetectorError(f"{name} returned non-finite coordinates (point {i} is {tuple(xy[i].tolist())})")
    finite_score = np.isfinite(score)
    if not finite_score.all():
        i = int(np.argmin(finite_score))
        raise DetectorError(f"{name} returned non-finite scores (score {i} is {score[i].item()!r})")
    if xy is det.xy and score is det.score and ids is det.ids:
        return det
    out = object.__new__(Detections)  # the fields are checked; skip __post_init__
    object.__setattr__(out, "xy", xy)
    object.__setattr__(out, "score", score)
    object.__setattr__(out, "ids", ids)
    return out


class Detector:
    """Base class of every detector plugin.

    Subclasses set the class attributes and implement :meth:`detect`. They are built
    with keyword options, validated against :attr:`options`::

        det = MyDetector(window=5)
        det.detect(image)  # 2-D uint8 array -> Detections

    Class attributes:
        name: registry key, lower-case with hyphens (``corner-subpix``).
        description: one line shown by ``markerbench list``.
        modes: subset of {"patch", "frame"}.
        options: ``{key: Option}``; the declared defaults say where they come from.
        raw_input: True if the detector takes a raw Bayer mosaic instead of grey.
        oracle: True if the detector is seeded with the (rounded) true position, a
            reproduction of a published protocol; such rows are flagged in every table.
        constant_score: True if the score carries no information (position-only nets).
        position_tolerance_px: how close the top candidate must come to a clean rendered
            marker in the contract checks (declared by the plugin, shown in reports).
        input_bit_depth: 8 (the default) or 16; see the attribute's comment.
        paper_row: the reference paper's Table I model this detector reproduces (e.g.
            ``"HSMT4FT"``; one of ``markerbench.reporting.paper.TABLE_I``), or None.
        paper_difference: one sentence on how it differs from that paper's protocol, shown
            in the report's "differences from the paper" list when the detector runs.
        default_baseline: True for the detector that throughput ratios are taken against
            when it runs and no ``--baseline`` is given (OpenCV's cornerSubPix).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    modes: ClassVar[frozenset[str]] = frozenset({"patch"})
    options: ClassVar[Mapping[str, Option]] = {}
    raw_input: ClassVar[bool] = False
    #: (H, W) the detector requires (fixed-size patch models), or None for any size.
    input_shape: ClassVar[tuple[int, int] | None] = None
    oracle: ClassVar[bool] = False
    constant_score: ClassVar[bool] = False
    position_tolerance_px: ClassVar[float] = 1.0
    #: What the detector finds: "x-corner" (saddle points: Secchi centres, chessboard and
    #: ChArUco corners) or "marker-corner" (the outer corners of square coded markers).
    #: A frame dataset with several ground-truth sets scores each detector on its kind.
    target: ClassVar[str] = "x-corner"
    #: The deepest pixels the detector takes. 8 (the default): every image is 2-D uint8;
    #: user datasets with 10-, 12- or 16-bit images scale them to 8 bits first (value *
    #: 255 / (2^bit_depth - 1), rounded, clipped; see markerbench.datasets.user). 16: the
    #: detector gets a user dataset's images unscaled as 2-D uint16 (the file's own values,
    #: 0 .. 2^bit_depth - 1; 8-bit files keep 0 .. 255), and 8-bit datasets' images as uint8
    #: as before, so such a detector must take both dtypes.
    input_bit_depth: ClassVar[int] = 8
    paper_row: ClassVar[str | None] = None
    paper_difference: ClassVar[str | None] = None
    default_baseline: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        self.config: dict[str, Any] = resolve_options(self.name or type(self).__name__, self.options, options)
        self.threads: int | None = None

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.config.items())
        return f"{type(self).__name__}({opts})"

    def set_threads(self, threads: int | None) -> None:
        """Called by the runner with the thread budget (``--threads``) before any work."""
        self.threads = threads

    @classmethod
    def contract_scene(cls) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
        """An image with exactly known points for the contract checks of frame-only detectors.

        Returns ``(image, points, ids)``: a 2-D uint8 image, the (M, 2) true points in the
        coordinate convention above, rendered at exactly known sub-pixel positions, and
        their (M,) ids or None. None (the default) lets the test kit choose: the 24x24
        marker patches for detectors with "patch" in ``modes``, otherwise a frame of
        several Secchi markers. Coded-marker detectors (ArUco, ChArUco) override it with
        a rendering of what they detect. The kit calls it on the built detector
        (``det.contract_scene()``), so an override may also be a plain method that reads
        ``self.config`` (e.g. the marker dictionary).
        """
        return None

    def detect(self, image: np.ndarray) -> Detections:
        """Detect marker centres in one 2-D uint8 image (uint16 too with ``input_bit_depth = 16``)."""
        raise NotImplementedError(f"{type(self).__name__} must implement detect()")

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        """Detect in a B x H x W uint8 batch; the default loops over :meth:`detect`."""
        return [self.detect(image) for image in images]


def chunks_for(det: Detector, dataset: Any, split: str, n: int, chunk_size: int | None = None,
               **kwargs: Any) -> Any:
    """``dataset.iter_chunks(split, n, chunk_size, ...)`` with the pixels ``det`` takes.

    A detector with ``input_bit_depth = 16`` gets unscaled uint16 images from a dataset
    that can deliver them (one whose ``input_bit_depths`` holds 16: the folder and video
    datasets); every other pairing reads the dataset exactly as before.
    """
    if getattr(det, "input_bit_depth", 8) == 16 and 16 in getattr(dataset, "input_bit_depths", (8,)):
        kwargs["input_bit_depth"] = 16
    return dataset.iter_chunks(split, n, chunk_size, **kwargs)


class OracleDetector(Detector):
    """A detector seeded with a hint (the rounded true position) by the runner.

    Only for reproducing published protocols; markerbench flags such rows ``oracle``.
    Without a hint (e.g. in the contract tests) it seeds at the image centre.
    """

    oracle: ClassVar[bool] = True

    def detect(self, image: np.ndarray) -> Detections:
        h, w = np.shape(image)[:2]
        return self.detect_with_hint(image, np.array([(w - 1) / 2.0, (h - 1) / 2.0]))

    def detect_with_hint(self, image: np.ndarray, hint_xy: np.ndarray) -> Detections:
        raise NotImplementedError(f"{type(self).__name__} must implement detect_with_hint()")

    def detect_batch_with_hints(self, images: np.ndarray, hints: np.ndarray) -> list[Detections]:
        return [self.detect_with_hint(im, h) for im, h in zip(images, hints)]
