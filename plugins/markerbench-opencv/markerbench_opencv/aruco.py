"""ArUco marker corners (``aruco``, ``aruco-subpix``, ``aruco-contour``, ``aruco-apriltag``), frame mode.

cv2.aruco.ArucoDetector (OpenCV >= 4.7 / 5 API) finds the square markers of one
dictionary; each detector class uses one corner refinement method. Every corner of every
decoded marker is a point with id ``marker_id * 4 + k``, k = 0..3 in OpenCV's order: the
marker's own top-left, top-right, bottom-right, bottom-left (its canonical orientation,
whatever its rotation in the image). The score of the four corners is the marker's
detection confidence from ``detectMarkersWithConfidence`` (OpenCV: "1 minus the
normalized uncertainty (percentage of incorrect pixel detections)" over the marker's
cells, 1 = pixel-perfect; 0.85-1 on clean renderings, lower with blur and noise), so a
crisp marker ranks above a blurred or barely decoded one; the four corners of a marker
share it.

Coordinate convention, measured on GridBoards rendered at known sub-pixel poses (board
image warped at 8x, box-filtered down, see _scene.py; 10 random perspective poses of a
4x3 board of DICT_6X6_250 markers ~50 px wide: 120 markers, 480 corners; reproduce with
``python plugins/markerbench-opencv/scripts/aruco_convention.py``). "mean" is the mean
(dx, dy) over all corners, which only a convention offset moves (the inward errors of the
four corners of a marker cancel); "inward" the mean error along the marker diagonal
towards its centre; all in px:

    refinement  raw OpenCV: mean          inward  rms     this plugin: mean     inward  rms
    NONE        (-0.003, -0.007)          +0.47   0.65    (-0.003, -0.006)      -0.24   0.52
    SUBPIX      (+0.001, -0.001)          +0.21   0.24    unchanged
    CONTOUR     (-0.002, +0.006)          +0.67   0.76    (-0.002, +0.006)      -0.03   0.35
    APRILTAG    (+0.460, +0.466)          +0.02   0.73    (-0.040, -0.034)      +0.02   0.32

* APRILTAG: the AprilTag quad fit works with the pixel centre at (0.5, 0.5) (as
  AprilRobotics/apriltag#121 says), so its corners are +0.5 px off in x and y: corrected
  here by subtracting 0.5 (not an option; it is the convention).
* NONE and CONTOUR: the corners come from the contour of the thresholded marker, i.e.
  from the centres of its outermost dark pixels, which lie about half a pixel inside the
  true edge, so each corner sits up to 0.5*sqrt(2) = 0.71 px inside the marker. The
  option ``edge_shift`` (default 0.5 px for these two) moves each of the four fitted
  edges outwards by that much and re-intersects them; ``edge_shift=0`` gives OpenCV's
  raw corners. The half pixel is the cause, not a fit: NONE's polygon vertices sit less
  deep (0.47) than the fitted CONTOUR lines (0.67), so the shift overshoots NONE by 0.24
  px; with blur (sigma 1 px, ``--blur 1 --noise 3``) contour corners sit only 0.46 px
  inside and it overshoots CONTOUR by 0.25 px.
* SUBPIX (cv2.cornerSubPix on the L-shaped outer corners) is unbiased in x and y; it
  converges slightly inside the marker (0.2 px sharp, 0.4 px blurred), a property of
  cornerSubPix on L-corners, left as it is.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from markerbench import Detections, Detector, Option

from ._common import as_gray_u8

#: The predefined dictionaries, by their upper-case cv2.aruco names.
DICTIONARIES: tuple[str, ...] = tuple(sorted({n.upper() for n in dir(cv2.aruco) if n.startswith("DICT_")}))
DEFAULT_DICTIONARY = "DICT_6X6_250"


def dictionary_name(value: Any) -> str:
    """Normalise a dictionary name: case-insensitive, ``DICT_`` optional ("6x6_250", "DICT_APRILTAG_36h11")."""
    name = str(value).strip().upper()
    return name if name.startswith("DICT_") else "DICT_" + name


def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name(name)))


def load_dictionary_file(path: str) -> cv2.aruco.Dictionary:
    """A custom dictionary from OpenCV's YAML (nmarkers, markersize, marker_i bit strings)."""
    from markerbench.errors import UsageError

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise UsageError(f"dictionary_file {path}: cannot be read as OpenCV YAML")
    try:
        n, size = int(fs.getNode("nmarkers").real()), int(fs.getNode("markersize").real())
        if n < 1 or size < 3:
            raise UsageError(f"dictionary_file {path}: needs nmarkers >= 1 and markersize >= 3, got {n}, {size}")
        words = []
        for i in range(n):
            bits = fs.getNode(f"marker_{i}").string()
            if len(bits) != size * size or set(bits) - {"0", "1"}:
                raise UsageError(f"dictionary_file {path}: marker_{i} must be {size * size} characters of 0/1")
            grid = np.array([int(c) for c in bits], np.uint8).reshape(size, size)
            words.append(cv2.aruco.Dictionary.getByteListFromBits(grid))
    finally:
        fs.release()
    return cv2.aruco.Dictionary(np.concatenate(words), size, 1)


def dictionary_file_option() -> Option:
    return Option("", "custom dictionary: an OpenCV YAML file (nmarkers, markersize, marker_i bit strings, as "
                  "opencv_contrib's tutorial_dict.yml); overrides `dictionary` when set. Not searched: it names the "
                  "markers in the scene", type=str, search=None)


def make_dictionary(config: dict[str, Any]) -> cv2.aruco.Dictionary:
    path = config.get("dictionary_file") or ""
    return load_dictionary_file(path) if path else get_dictionary(config["dictionary"])


def dictionary_option(default: str = DEFAULT_DICTIONARY) -> Option:
    return Option(
        default, "predefined marker dictionary, e.g. DICT_4X4_50, DICT_6X6_250, DICT_APRILTAG_36h11 "
        "(case-insensitive; default DICT_6X6_250: OpenCV's tutorial dictionary and the charuco-synthetic board's). "
        "Not searched: it names the markers in the scene, it is not a tuning knob",
        type=dictionary_name, choices=DICTIONARIES, search=None,
    )


#: Candidate search and decoding knobs of cv2.aruco.DetectorParameters: option key -> (attribute, Option).
#: Defaults are OpenCV's.
DETECTION_PARAMETERS: dict[str, tuple[str, Option]] = {
    "adaptive_thresh_win_size_min": ("adaptiveThreshWinSizeMin", Option(
        3, "smallest adaptive-threshold window, px (OpenCV default 3)", type=int, low=3, high=255,
        search=[3, 5, 7])),
    "adaptive_thresh_win_size_max": ("adaptiveThreshWinSizeMax", Option(
        23, "largest adaptive-threshold window, px (OpenCV default 23)", type=int, low=3, high=255,
        search=[15, 23, 35, 53])),
    "adaptive_thresh_win_size_step": ("adaptiveThreshWinSizeStep", Option(
        10, "step between adaptive-threshold windows, px (OpenCV default 10)", type=int, low=1, high=255,
        search=[4, 10, 20])),
    "adaptive_thresh_constant": ("adaptiveThreshConstant", Option(
        7.0, "constant subtracted from the local mean in the adaptive threshold (OpenCV default 7)",
        type=float, low=-255.0, high=255.0, search=[3, 7, 12])),
    "min_marker_perimeter_rate": ("minMarkerPerimeterRate", Option(
        0.03, "smallest marker perimeter as a fraction of the image's larger side (OpenCV default 0.03)",
        type=float, low=0.0, high=4.0, search=[0.01, 0.03, 0.05])),
    "max_marker_perimeter_rate": ("maxMarkerPerimeterRate", Option(
        4.0, "largest marker perimeter as a fraction of the image's larger side (OpenCV default 4)",
        type=float, low=0.0, high=16.0, search=[2.0, 4.0])),
    "polygonal_approx_accuracy_rate": ("polygonalApproxAccuracyRate", Option(
        0.03, "approxPolyDP accuracy as a fraction of the candidate's perimeter (OpenCV default 0.03)",
        type=float, low=0.0, high=1.0, search=[0.02, 0.03, 0.05])),
    "min_distance_to_border": ("minDistanceToBorder", Option(
        3, "candidates with a corner closer than this to the image edge are dropped, px (OpenCV default 3)",
        type=int, low=0, high=1000, search=[0, 3])),
    "marker_border_bits": ("markerBorderBits", Option(
        1, "width of the black marker border in bits (OpenCV default 1, as generateImageMarker draws). "
        "Not searched: a property of the printed markers",
        type=int, low=1, high=8, search=None)),
    "error_correction_rate": ("errorCorrectionRate", Option(
        0.6, "share of the dictionary's error-correction capacity used when decoding (OpenCV default 0.6)",
        type=float, low=0.0, high=1.0, search=[0.0, 0.3, 0.6, 1.0])),
    "use_aruco3_detection": ("useAruco3Detection", Option(
        False, "ArUco3's faster search on a downscaled image (OpenCV default False)",
        type=bool, search=[False, True])),
}

#: cornerSubPix knobs (SUBPIX refinement).
SUBPIX_PARAMETERS: dict[str, tuple[str, Option]] = {
    "corner_refinement_win_size": ("cornerRefinementWinSize", Option(
        5, "largest cornerSubPix half-window, px (OpenCV default 5)", type=int, low=1, high=32,
        search=[2, 3, 5, 8])),
    "relative_corner_refinement_win_size": ("relativeCornerRefinmentWinSize", Option(
        0.3, "half-window as a fraction of the marker's bit size, capped by corner_refinement_win_size "
        "(OpenCV default 0.3)", type=float, low=0.0, high=1.0, search=[0.2, 0.3, 0.5])),
    "corner_refinement_max_iterations": ("cornerRefinementMaxIterations", Option(
        30, "cornerSubPix iteration limit (OpenCV default 30)", type=int, low=1, high=1000, search=[10, 30])),
    "corner_refinement_min_accuracy": ("cornerRefinementMinAccuracy", Option(
        0.1, "cornerSubPix stops when a corner moves less than this, px (OpenCV default 0.1)",
        type=float, low=1e-6, high=1.0, search=[0.01, 0.1])),
}

#: AprilTag quad-fitting knobs (APRILTAG refinement).
APRILTAG_PARAMETERS: dict[str, tuple[str, Option]] = {
    "april_tag_quad_decimate": ("aprilTagQuadDecimate", Option(
        0.0, "decimate the image by this factor before the quad search, 0 = none (OpenCV default 0)",
        type=float, low=0.0, high=8.0, search=[0.0, 2.0])),
    "april_tag_quad_sigma": ("aprilTagQuadSigma", Option(
        0.0, "Gaussian blur sigma before the quad search, px (OpenCV default 0)",
        type=float, low=0.0, high=10.0, search=[0.0, 0.8])),
}


def _edge_shift_option(default: float, why: str) -> Option:
    return Option(
        default, "move each fitted marker edge outwards by this many px before intersecting the corners; "
        + why + "; 0 = OpenCV's raw corners",
        type=float, low=-2.0, high=2.0, search=[0.0, 0.25, 0.5],
    )


def detector_parameters(config: dict[str, Any], table: dict[str, tuple[str, Option]],
                        refinement: int | None = None) -> cv2.aruco.DetectorParameters:
    """cv2.aruco.DetectorParameters with the options of ``table`` taken from ``config``."""
    params = cv2.aruco.DetectorParameters()
    for key, (attr, _) in table.items():
        setattr(params, attr, config[key])
    if refinement is not None:
        params.cornerRefinementMethod = refinement
    return params


def shift_edges(quads: np.ndarray, shift: float) -> np.ndarray:
    """Move each edge of convex quads (N, 4, 2) outwards by ``shift`` px and re-intersect adjacent edges."""
    if shift == 0.0 or len(quads) == 0:
        return quads
    p0, p1 = quads, np.roll(quads, -1, axis=1)  # edge k runs from corner k to corner k+1
    d = p1 - p0
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    outward = ((0.5 * (p0 + p1) - quads.mean(axis=1, keepdims=True)) * n).sum(-1, keepdims=True)
    n *= np.where(outward < 0, -1.0, 1.0)
    offset = (n * p0).sum(-1) + shift  # edge k: n_k . x = offset_k
    a = np.stack([np.roll(n, 1, axis=1), n], axis=-2)  # corner k = edge k-1 ∩ edge k
    b = np.stack([np.roll(offset, 1, axis=1), offset], axis=-1)
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    ok = np.abs(det) > 1e-9  # adjacent edges parallel (degenerate quad): keep the corner
    det = np.where(ok, det, 1.0)
    x = (b[..., 0] * a[..., 1, 1] - a[..., 0, 1] * b[..., 1]) / det
    y = (a[..., 0, 0] * b[..., 1] - b[..., 0] * a[..., 1, 0]) / det
    return np.where(ok[..., None], np.stack([x, y], axis=-1), quads)


class ArucoBase(Detector):
    """Shared body: one ArucoDetector per instance, corners as points with ids marker_id*4 + k."""

    modes = frozenset({"frame"})
    target = "marker-corner"
    refinement: ClassVar[int] = cv2.aruco.CORNER_REFINE_NONE
    #: Subtracted from every corner: the refinement's own convention offset (APRILTAG: 0.5).
    convention_offset: ClassVar[float] = 0.0
    parameter_table: ClassVar[dict[str, tuple[str, Option]]] = DETECTION_PARAMETERS
    #: Markers smaller than this cannot hold a decodable marker; skip the call (px).
    _min_side: ClassVar[int] = 8

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        params = detector_parameters(self.config, self.parameter_table, self.refinement)
        self._detector = cv2.aruco.ArucoDetector(make_dictionary(self.config), params)
        self._edge_shift = float(self.config.get("edge_shift", 0.0))

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        if min(img.shape) < self._min_side:
            return Detections.empty()
        corners, ids, confidence, _ = self._detector.detectMarkersWithConfidence(img)
        if ids is None or len(ids) == 0:
            return Detections.empty()
        quads = np.asarray(corners, np.float64).reshape(-1, 4, 2) - self.convention_offset
        quads = shift_edges(quads, self._edge_shift)
        ids = np.asarray(ids, np.int64).reshape(-1)
        conf = np.asarray(confidence, np.float64).reshape(-1)
        order = np.argsort(ids, kind="stable")
        quads, ids, conf = quads[order], ids[order], conf[order]
        point_ids = (ids[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
        return Detections(quads.reshape(-1, 2), np.repeat(conf, 4), point_ids)

    def contract_scene(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A 4x3 GridBoard of this detector's dictionary (ids 0-11, markers ~50 px) at a sub-pixel pose."""
        from ._scene import render_board

        board = cv2.aruco.GridBoard((4, 3), 0.04, 0.01, get_dictionary(self.config["dictionary"]))
        quad = np.array([[38.3, 33.6], [283.8, 41.2], [279.4, 208.7], [33.1, 199.45]])
        side = int(board.getDictionary().markerSize) + 2
        sc = render_board(board, quad, (240, 320), px_per_unit=side * 16 / 0.04)
        ids = (sc.marker_ids[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
        return sc.image, sc.marker_corners.reshape(-1, 2), ids


_DICT = {"dictionary": dictionary_option(), "dictionary_file": dictionary_file_option()}
_DETECTION = {k: opt for k, (_, opt) in DETECTION_PARAMETERS.items()}


class Aruco(ArucoBase):
    name = "aruco"
    description = ("OpenCV ArUco marker corners (ArucoDetector, CORNER_REFINE_NONE), ids marker_id*4+k; "
                   "edges moved 0.5 px outward (edge_shift=0: stock OpenCV); score = marker confidence")
    options = {**_DICT, **_DETECTION, "edge_shift": _edge_shift_option(
        0.5, "contour corners sit on the centres of the outermost dark pixels, ~0.5 px inside each edge")}
    position_tolerance_px = 1.5  # contour-pixel corners: integer-pixel accuracy (max 1.15 px measured)


class ArucoSubpix(ArucoBase):
    name = "aruco-subpix"
    description = ("OpenCV ArUco marker corners refined with cornerSubPix (CORNER_REFINE_SUBPIX), "
                   "ids marker_id*4+k; score = marker confidence")
    refinement = cv2.aruco.CORNER_REFINE_SUBPIX
    parameter_table = {**DETECTION_PARAMETERS, **SUBPIX_PARAMETERS}
    options = {**_DICT, **_DETECTION, **{k: opt for k, (_, opt) in SUBPIX_PARAMETERS.items()}}
    position_tolerance_px = 0.6


class ArucoContour(ArucoBase):
    name = "aruco-contour"
    description = ("OpenCV ArUco marker corners from lines fitted to the contour (CORNER_REFINE_CONTOUR), "
                   "ids marker_id*4+k; edges moved 0.5 px outward (edge_shift=0: stock OpenCV); "
                   "score = marker confidence")
    refinement = cv2.aruco.CORNER_REFINE_CONTOUR
    options = {**_DICT, **_DETECTION, "edge_shift": _edge_shift_option(
        0.5, "the fitted lines run through the centres of the outermost dark pixels, ~0.5 px inside each edge")}
    position_tolerance_px = 1.0


class ArucoApriltag(ArucoBase):
    name = "aruco-apriltag"
    description = ("OpenCV ArUco marker corners from the AprilTag quad fit (CORNER_REFINE_APRILTAG), "
                   "ids marker_id*4+k; score = marker confidence")
    refinement = cv2.aruco.CORNER_REFINE_APRILTAG
    convention_offset = 0.5  # AprilTag puts pixel centres at (0.5, 0.5): measured +0.46/+0.45 px
    parameter_table = {**DETECTION_PARAMETERS, **APRILTAG_PARAMETERS}
    options = {**_DICT, **_DETECTION, **{k: opt for k, (_, opt) in APRILTAG_PARAMETERS.items()}}
    position_tolerance_px = 1.0
