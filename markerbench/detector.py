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


@dataclass(frozen=True)
class Detections:
    """Candidate marker centres found in one image.

    Attributes:
        xy: (N, 2) float64 array of (x, y) pixel coordinates, origin at the centre of the
            top-left pixel.
        score: (N,) float64 confidence, higher is more confident.
        ids: optional (N,) int64 identities for coded markers (e.g. ArUco id * 4 + corner).
    """

    xy: np.ndarray
    score: np.ndarray
    ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, dtype=np.float64).reshape(-1, 2) if np.size(self.xy) else np.zeros((0, 2))
        score = np.asarray(self.score, dtype=np.float64).reshape(-1)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "score", score)
        if self.ids is not None:
            object.__setattr__(self, "ids", np.asarray(self.ids, dtype=np.int64).reshape(-1))

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 2)), np.zeros(0))

    @classmethod
    def singles(cls, xy: np.ndarray, score: np.ndarray) -> list["Detections"]:
        """One single-candidate Detections per image from (B, 2) ``xy`` and (B,) ``score``.

        What a batched patch detector returns; the arrays are converted and checked once
        for the whole batch instead of once per image (about 1 us less per image).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        score = np.asarray(score, dtype=np.float64).reshape(-1)
        if len(score) != len(xy):
            raise ValueError(f"Detections.singles: {len(xy)} points but {len(score)} scores")
        new, put = object.__new__, object.__setattr__  # the fields are already what __post_init__ makes
        out = []
        for p, s in zip(xy[:, None, :], score[:, None]):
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
    """Check what a detector returned; raise DetectorError describing garbage."""
    if not isinstance(det, Detections):
        raise DetectorError(f"{name} returned {type(det).__name__}, expected Detections")
    n = len(det)
    if det.score.shape != (n,):
        raise DetectorError(f"{name} returned {n} points but score of shape {det.score.shape}")
    if det.ids is not None and det.ids.shape != (n,):
        raise DetectorError(f"{name} returned {n} points but ids of shape {det.ids.shape}")
    if not (np.all(np.isfinite(det.xy)) and np.all(np.isfinite(det.score))):
        raise DetectorError(f"{name} returned non-finite coordinates or scores")
    return det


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
        """Detect marker centres in one 2-D uint8 image."""
        raise NotImplementedError(f"{type(self).__name__} must implement detect()")

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        """Detect in a B x H x W uint8 batch; the default loops over :meth:`detect`."""
        return [self.detect(image) for image in images]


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
