"""``charuco-synthetic``: 640x480 frames of a ChArUco board in perspective (frame mode).

The board (module constants below, shared with the ``charuco`` detector): a
``cv2.aruco.CharucoBoard`` of 7x5 squares of 0.04, markers 0.03, ``DICT_6X6_250``, not
the legacy pattern, on white paper with a margin of half a square. Its image comes from
``board.generateImage`` at ``UNITS_PER_SQUARE`` = 32 px per square, where every square
edge, marker edge and marker bit edge falls on a pixel edge (square 32, marker 24, bit 3,
margin in the square 4): that bitmap IS the ideal board, piecewise constant on whole
"units" (board-image pixels). Board point (X, Y) (object metres, x right, y down from
the board's top-left) is at unit (u, v) = PAPER_UNITS + (X, Y) / SQUARE_LENGTH * 32,
and unit cell (c, r) covers [c, c + 1) x [r, r + 1).

Rendering, geometrically exact and anti-aliased: the frame is a pinhole view of the board
(``Board``: roll, tilt about an in-plane axis, field of view, distance from the fill,
then a shift of the image keeping the board mostly inside), i.e. one homography ``H``
from units to frame pixel-centre coordinates. Each frame pixel (i, j) is the mean of the
S x S point samples of the ideal board at ``(j - 1/2 + (a + 1/2) / S, i - 1/2 + (b + 1/2) / S)``
mapped by H^-1 (S = ``SUPERSAMPLE``): exactly an S-times supersampled frame (fine pixel
p_hi at p = (p_hi + 1/2) / S - 1/2) area-averaged by S (INTER_AREA). A pixel whose
preimage's bounding box holds one colour is filled directly (the same value the
samples would give); only the others are sampled. All in numpy float64/float32
elementwise arithmetic, so the bytes are the same on every machine (no cv2 warp).
Black ink and white paper grey levels vary (contrast), the background outside the paper
is a photo crop or a smooth texture (``secchi_frames.FrameDataset.background``), then
the camera: light gradient, Gaussian blur (sigma 0-1.5), Gaussian noise (sigma 0-8).

Ground truth, option ``targets``:

* ``chessboard`` (default): the chessboard inner corners (ChArUco corners), ids = ChArUco
  corner ids (index in ``board.getChessboardCorners()``, 0..23), as
  ``CharucoDetector.detectBoard`` returns them;
* ``aruco``: the ArUco marker corners, ids = marker_id * 4 + corner_index with OpenCV's
  corner order TL, TR, BR, BL of ``board.getObjPoints()`` (= ``ArucoDetector``'s order),
  0..67. A marker's corners are kept only when all four are inside the frame (a marker
  cut by the edge cannot be decoded).

Points are kept only if at least ``MARGIN_PX`` = 2 px inside the image (edges at -0.5
and W - 0.5). Nothing occludes the board, so no other point is dropped.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar, Mapping

import numpy as np

from markerbench.dataset import SPLITS, block_rng
from markerbench.options import Option
from markerbench.datasets.synthetic.datasets import manifest_path
from markerbench.datasets.synthetic.secchi_frames import CHECKSUM_N, MARGIN_PX, FrameDataset, _lists, inside

# The board (shared with the ``charuco`` detector of markerbench-opencv).
BOARD_SQUARES = (7, 5)  # squares along x, y
SQUARE_LENGTH = 0.04  # board units (metres)
MARKER_LENGTH = 0.03
DICTIONARY = "DICT_6X6_250"  # name of the cv2.aruco predefined dictionary: getattr(cv2.aruco, DICTIONARY)
LEGACY_PATTERN = False
ARUCO_CORNERS = 4  # aruco target id = marker_id * ARUCO_CORNERS + corner_index (TL, TR, BR, BL)

UNITS_PER_SQUARE = 32  # board-image px per square: every edge on a whole px (see module doc)
PAPER_UNITS = 16  # white paper margin around the squares (half a square)
SUPERSAMPLE = 8  # S: point samples per pixel side where the board's colour varies
_SAMPLE_BATCH = 8192  # pixels sampled at a time (bounds the temporaries)
_F32 = np.float32

CHARUCO: dict[str, Any] = {
    "roll_deg": (0.0, 360.0),
    "tilt_deg": (0.0, 45.0),  # board plane tilt about tilt_axis (perspective)
    "tilt_axis_deg": (0.0, 180.0),
    "hfov_deg": (45.0, 75.0),  # horizontal field of view of the pinhole camera
    "fill": (0.3, 0.9),  # sqrt(paper area / frame area) before the tilt
    "shift": (0.0, 1.0),  # where the paper's bounding box sits in its allowed range, x and y
    "black": (0.0, 80.0),  # grey of the ink
    "white": (140.0, 250.0),  # grey of the paper
}


def make_board():
    """The ``cv2.aruco.CharucoBoard`` of this dataset (and of the ``charuco`` detector)."""
    import cv2

    board = cv2.aruco.CharucoBoard(BOARD_SQUARES, SQUARE_LENGTH, MARKER_LENGTH,
                                   cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY)))
    board.setLegacyPattern(LEGACY_PATTERN)
    return board


@lru_cache(maxsize=1)
def board_model() -> "BoardModel":
    """The board as units: black-ink bitmap, label codes, uniform radii, and the true points."""
    board = make_board()
    nx, ny = BOARD_SQUARES
    marker_units = MARKER_LENGTH / SQUARE_LENGTH * UNITS_PER_SQUARE
    bits = board.getDictionary().markerSize + 2
    if abs(marker_units - round(marker_units)) > 1e-9 or round(marker_units) % bits \
            or (UNITS_PER_SQUARE - round(marker_units)) % 2:
        raise ValueError("board geometry does not fall on whole units; change UNITS_PER_SQUARE")
    size = (nx * UNITS_PER_SQUARE + 2 * PAPER_UNITS, ny * UNITS_PER_SQUARE + 2 * PAPER_UNITS)
    img = board.generateImage(size, marginSize=PAPER_UNITS, borderBits=1)
    if img.shape != size[::-1] or not set(np.unique(img)) <= {0, 255}:
        raise ValueError("generateImage did not give a binary board bitmap")
    black = img == 0
    codes = np.zeros((black.shape[0] + 2, black.shape[1] + 2), dtype=np.int16)  # padded by one cell
    codes[1:-1, 1:-1] = np.where(black, 1 + 128, 1)
    radius = _uniform_radius(codes)
    ink_sum, paper_sum = (_integral(codes == 129), _integral(codes > 0))
    # OpenCV keeps object points in float32 (0.2 -> 0.19999999); every one lies on a whole
    # unit, so round to it (the true position, exactly).
    k = UNITS_PER_SQUARE / SQUARE_LENGTH
    chess = _whole_units(PAPER_UNITS + np.asarray(board.getChessboardCorners(), np.float64)[:, :2] * k)
    obj = np.asarray(board.getObjPoints(), np.float64)[:, :, :2]  # (markers, 4, 2)
    marker_ids = np.asarray(board.getIds(), np.int64).reshape(-1)
    aruco = _whole_units((PAPER_UNITS + obj * k).reshape(-1, 2))
    aruco_ids = (marker_ids[:, None] * ARUCO_CORNERS + np.arange(ARUCO_CORNERS)[None, :]).reshape(-1)
    return BoardModel(black=black, codes=codes, radius=radius, ink_sum=ink_sum, paper_sum=paper_sum, chess=chess,
                      chess_ids=np.arange(len(chess), dtype=np.int64), aruco=aruco, aruco_ids=aruco_ids)


def _whole_units(p: np.ndarray) -> np.ndarray:
    out = np.rint(p)
    if np.abs(out - p).max() > 1e-3:
        raise ValueError("board points do not fall on whole units")
    return out


@dataclass(frozen=True)
class BoardModel:
    black: np.ndarray  # (Hb, Wb) bool, unit cells of black ink (the rest is white paper)
    codes: np.ndarray  # (Hb + 2, Wb + 2) int16: 0 off the paper (a one-cell pad), 1 paper, 129 ink
    radius: np.ndarray  # (Hb + 2, Wb + 2) int16: largest k with the (2k+1)^2 cells around all one code
    ink_sum: np.ndarray  # (Hb + 3, Wb + 3) int64 integral images over the padded cells
    paper_sum: np.ndarray
    chess: np.ndarray  # (24, 2) ChArUco corners in units
    chess_ids: np.ndarray
    aruco: np.ndarray  # (68, 2) marker corners in units, marker-major, TL TR BR BL
    aruco_ids: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the paper in units."""
        return self.black.shape[1], self.black.shape[0]


def _integral(mask: np.ndarray) -> np.ndarray:
    out = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    out[1:, 1:] = mask.cumsum(0).cumsum(1)
    return out


def _uniform_radius(codes: np.ndarray) -> np.ndarray:
    """Per cell the largest k such that every cell within Chebyshev distance k has its code
    (cells beyond the map count as off the paper, code 0)."""
    import cv2

    out = np.zeros(codes.shape, np.int16)
    kernel = np.ones((3, 3), np.uint8)
    for value in np.unique(codes):
        mask = (codes == value).astype(np.uint8)
        k = 0
        while True:
            mask = cv2.erode(mask, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=int(value == 0))
            if not mask.any():
                break
            k += 1
            out[mask > 0] = k
    return out


def apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) through homography ``h`` (elementwise float64: the same bits everywhere)."""
    p = np.asarray(pts, np.float64).reshape(-1, 2)
    x, y = p[:, 0], p[:, 1]
    den = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return np.stack([(h[0, 0] * x + h[0, 1] * y + h[0, 2]) / den, (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / den],
                    axis=1)


# 3x3 products and inverse in Python floats: BLAS kernels (np.matmul, np.linalg) may round
# differently on different CPUs, and the ground truth is pinned to the last bit.
def _mm(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _inv3(m: np.ndarray) -> np.ndarray:
    (a, b, c), (d, e, f), (g, h, i) = [[float(v) for v in row] for row in m]
    co = [[e * i - f * h, c * h - b * i, b * f - c * e],
          [f * g - d * i, a * i - c * g, c * d - a * f],
          [d * h - e * g, b * g - a * h, a * e - b * d]]
    det = a * co[0][0] + b * co[1][0] + c * co[2][0]
    return np.array([[v / det for v in row] for row in co])


def board_homography(rng: np.random.Generator, shape: tuple[int, int], paper: tuple[int, int]
                     ) -> tuple[np.ndarray, dict[str, float]]:
    """Draw a view (roll, tilt, axis, hfov, fill, shift x, shift y: this order); return H and meta.

    H takes units to frame pixel-centre coordinates: a pinhole camera (focal length from the
    field of view, principal point at the frame centre) looking at the paper's centre,
    which is rotated by ``roll`` in its plane and tilted by ``tilt`` about an in-plane axis
    at ``tilt_axis``, from the distance that makes sqrt(paper area / frame area) = ``fill``
    untilted; then the image is shifted so the paper's bounding box sits at ``shift`` of
    its allowed range (wholly inside when it fits, covering the frame's width or height
    when not).
    """
    c = CHARUCO
    h, w = shape
    pw, ph = paper
    deg = {k: float(rng.uniform(*c[k])) for k in ("roll_deg", "tilt_deg", "tilt_axis_deg", "hfov_deg")}
    fill = float(rng.uniform(*c["fill"]))
    sx, sy = float(rng.uniform(*c["shift"])), float(rng.uniform(*c["shift"]))
    roll, tilt, axis, hfov = (math.radians(deg[k]) for k in ("roll_deg", "tilt_deg", "tilt_axis_deg", "hfov_deg"))
    f = (w / 2) / math.tan(hfov / 2)
    dist = f * math.sqrt(pw * ph / (w * h)) / fill
    cr, sr = math.cos(roll), math.sin(roll)
    rz = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]]
    ax, ay = math.cos(axis), math.sin(axis)
    kx = [[0.0, 0.0, ay], [0.0, 0.0, -ax], [-ay, ax, 0.0]]  # cross-product matrix of (ax, ay, 0)
    k2 = _mm(kx, kx)
    st, ct = math.sin(tilt), math.cos(tilt)
    rt = [[(i == j) + st * kx[i][j] + (1 - ct) * k2[i][j] for j in range(3)] for i in range(3)]  # Rodrigues
    r = _mm(rt, rz)
    cam = [[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]]
    pose = [[r[0][0], r[0][1], 0.0], [r[1][0], r[1][1], 0.0], [r[2][0], r[2][1], dist]]
    centre = [[1.0, 0.0, -pw / 2], [0.0, 1.0, -ph / 2], [0.0, 0.0, 1.0]]
    h0 = np.array(_mm(_mm(cam, pose), centre))
    corners = np.array([[0, 0], [pw, 0], [pw, ph], [0, ph]], np.float64)
    quad = apply_h(h0, corners)
    lo, hi = quad.min(axis=0), quad.max(axis=0)
    shift = []
    for s, extent, span in ((sx, hi[0] - lo[0], w), (sy, hi[1] - lo[1], h)):
        slack = float(span - extent)  # < 0: the paper is wider than the frame
        shift.append(-0.5 + min(0.0, slack) + s * abs(slack))
    move = [[1.0, 0.0, shift[0] - float(lo[0])], [0.0, 1.0, shift[1] - float(lo[1])], [0.0, 0.0, 1.0]]
    hm = np.array(_mm(move, h0.tolist()))
    hm /= hm[2, 2]
    q = apply_h(hm, corners).tolist()
    area = 0.5 * abs(sum(q[i][0] * q[(i + 1) % 4][1] - q[(i + 1) % 4][0] * q[i][1] for i in range(4)))
    meta = dict(deg, fill=fill, paper_area_fraction=area / (w * h),
                px_per_square=math.sqrt(area / (pw * ph)) * UNITS_PER_SQUARE)
    return hm, meta


def board_coverage(hm: np.ndarray, shape: tuple[int, int], model: BoardModel | None = None,
                   supersample: int = SUPERSAMPLE, full: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel fractions (paper, black ink) of the board seen through ``hm``; (H, W) float32 each.

    The mean over S x S point samples per pixel (see module doc). ``full=True`` samples
    every pixel (the reference the shortcut is tested against).
    """
    model = board_model() if model is None else model
    h, w = shape
    pw, ph = model.size
    n2 = supersample * supersample
    if n2 > 127:
        raise ValueError("supersample must be at most 11")
    paper = np.zeros(shape, _F32)
    ink = np.zeros(shape, _F32)
    inv = _inv3(hm)
    quad = apply_h(hm, np.array([[0, 0], [pw, 0], [pw, ph], [0, ph]], np.float64))
    j0 = max(0, int(np.floor(quad[:, 0].min() + 0.5)) - 1)
    j1 = min(w - 1, int(np.floor(quad[:, 0].max() + 0.5)) + 1)
    i0 = max(0, int(np.floor(quad[:, 1].min() + 0.5)) - 1)
    i1 = min(h - 1, int(np.floor(quad[:, 1].max() + 0.5)) + 1)
    if j0 > j1 or i0 > i1:
        return paper, ink
    if full:
        ii, jj = np.mgrid[i0:i1 + 1, j0:j1 + 1]
        mixed_i, mixed_j = ii.ravel(), jj.ravel()
    else:
        # Preimages of the pixel corners (x = j - 1/2, y = i - 1/2) as padded cell indices
        # (clipped to the one-cell pad: everything beyond it is off the paper too); a pixel
        # is one colour if the bounding box of its corners' cells lies in the uniform
        # square around its first cell (``radius``). The pixel's preimage is convex, so it
        # lies in that box.
        u, v = _to_units(inv, np.arange(j0, j1 + 2) - 0.5, np.arange(i0, i1 + 2) - 0.5)
        cu = (np.clip(u, -0.5, pw + 0.5) + 1.0).astype(np.int16)  # floor(u) + 1, in 0 .. pw + 1
        cv = (np.clip(v, -0.5, ph + 0.5) + 1.0).astype(np.int16)
        c0, c1 = _quad_range(cu)
        r0, r1 = _quad_range(cv)
        # Fast test: the square of cells within ``radius`` of the box's middle cell is one code.
        cm, rm = (c0 + c1) >> 1, (r0 + r1) >> 1
        flat = rm.astype(np.int32) * (pw + 2) + cm
        reach = model.radius.ravel()[flat]
        pure = (c1 - cm <= reach) & (r1 - rm <= reach)
        code = model.codes.ravel()[flat]
        # The rest: count the box's ink and paper cells exactly (integral images).
        ri, rj = np.nonzero(~pure)
        b0, b1, a0, a1 = c0[ri, rj], c1[ri, rj] + 1, r0[ri, rj], r1[ri, rj] + 1
        n_ink, n_paper = (t[a1, b1] - t[a0, b1] - t[a1, b0] + t[a0, b0] for t in (model.ink_sum, model.paper_sum))
        area = (b1 - b0).astype(np.int64) * (a1 - a0)
        one = (n_paper == 0) | ((n_paper == area) & ((n_ink == 0) | (n_ink == area)))
        pure[ri, rj] = one
        code[ri, rj] = np.where(n_ink > 0, 129, np.where(n_paper > 0, 1, 0))
        sub = (slice(i0, i1 + 1), slice(j0, j1 + 1))
        paper[sub] = pure & (code > 0)
        ink[sub] = pure & (code > 1)
        mi, mj = np.nonzero(~pure)
        mixed_i, mixed_j = mi + i0, mj + j0
    # Sample offsets within a pixel; per pixel the numerators and denominator are a base
    # (float64) plus a per-sample offset, then every sample is looked up in the padded
    # label table (0 outside the paper, 1 paper, 1 + 128 ink) and the codes summed.
    off = (np.arange(supersample) + 0.5) / supersample - 0.5
    ox = np.tile(off, supersample)[None, :]
    oy = np.repeat(off, supersample)[None, :]
    du, dv, dd = (inv[r, 0] * ox + inv[r, 1] * oy for r in range(3))
    table = model.codes.ravel()
    stride = pw + 2
    for a in range(0, len(mixed_i), _SAMPLE_BATCH):
        pi, pj = mixed_i[a:a + _SAMPLE_BATCH], mixed_j[a:a + _SAMPLE_BATCH]
        bu, bv, bd = (inv[r, 0] * pj + inv[r, 1] * pi + inv[r, 2] for r in range(3))
        den = bd[:, None] + dd
        u = bu[:, None] + du
        u /= den
        v = bv[:, None] + dv
        v /= den
        # floor(u) + 1 in 0 .. pw + 1: pad cells outside (u < 0 or u >= pw), likewise v.
        np.clip(u, -0.5, pw + 0.5, out=u)
        np.clip(v, -0.5, ph + 0.5, out=v)
        u += 1.0
        v += 1.0
        idx = v.astype(np.int32)
        idx *= stride
        idx += u.astype(np.int32)
        code = table[idx]
        if not (den > 0).all():  # samples beyond the board plane's horizon see no board
            code[den <= 0] = 0
        total = code.sum(axis=1, dtype=np.int32)
        paper[pi, pj] = (total & 127) * _F32(1.0 / n2)
        ink[pi, pj] = (total >> 7) * _F32(1.0 / n2)
    return paper, ink


def _to_units(inv: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grid (len(ys), len(xs)) of frame points through ``inv``; behind the camera -> far outside."""
    x, y = xs[None, :], ys[:, None]
    den = inv[2, 0] * x + inv[2, 1] * y + inv[2, 2]
    u = (inv[0, 0] * x + inv[0, 1] * y + inv[0, 2]) / den
    v = (inv[1, 0] * x + inv[1, 1] * y + inv[1, 2]) / den
    behind = den <= 0
    return np.where(behind, -1e9, u), np.where(behind, -1e9, v)


def _quad_range(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max over each cell's four corners of a (h + 1, w + 1) grid -> (h, w) each."""
    a, b, c, d = g[:-1, :-1], g[:-1, 1:], g[1:, :-1], g[1:, 1:]
    return np.minimum(np.minimum(a, b), np.minimum(c, d)), np.maximum(np.maximum(a, b), np.maximum(c, d))


class CharucoSynthetic(FrameDataset):
    """640x480 frames of the ChArUco board in random perspective over photos or textures."""

    name: ClassVar[str] = "charuco-synthetic"
    description: ClassVar[str] = ("640x480 frames of a 7x5 ChArUco board (DICT_6X6_250) in perspective, exact "
                                  "anti-aliased render, photo background, gradient, blur, noise")
    has_ids: ClassVar[bool] = True
    options: ClassVar[Mapping[str, Option]] = {
        "targets": Option("chessboard", "ground truth: chessboard corners (ChArUco ids) or aruco marker corners "
                          "(id = marker_id * 4 + corner)", str, choices=("chessboard", "aruco")),
        "clean": Option(False, "no light gradient, blur or noise (same scene; for checks)", bool),
    }

    def view(self, split: str, index: int) -> np.ndarray:
        """The homography (units -> frame pixel-centre coordinates) of frame ``index``."""
        self.check_split(split)
        rng = block_rng(self.seed, split, index)
        self.background(rng, self.shape)
        return board_homography(rng, self.shape, board_model().size)[0]

    def for_target(self, target: str) -> "CharucoSynthetic":
        """The same frames with ArUco marker corners as truth for marker-corner detectors."""
        wanted = "aruco" if target == "marker-corner" else "chessboard"
        if wanted == self.config["targets"]:
            return self
        return type(self)(seed=self.seed, **{**self.config, "targets": wanted})

    def ground_truth(self, split: str, index: int, targets: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(points, ids) of frame ``index`` for ``targets`` (default: this dataset's), without rendering."""
        targets = self.config["targets"] if targets is None else self.options["targets"].coerce(
            self.name, "targets", targets)
        return self._truth(self.view(split, index), targets)[:2]

    def _truth(self, hm: np.ndarray, targets: str) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
        model = board_model()
        chess = apply_h(hm, model.chess)
        keep_chess = inside(chess, self.shape)
        aruco = apply_h(hm, model.aruco)
        keep_aruco = np.repeat(inside(aruco, self.shape).reshape(-1, ARUCO_CORNERS).all(axis=1), ARUCO_CORNERS)
        if targets == "chessboard":
            points, ids = chess[keep_chess], model.chess_ids[keep_chess]
        else:
            points, ids = aruco[keep_aruco], model.aruco_ids[keep_aruco]
        counts = {"n_chessboard": int(keep_chess.sum()), "n_aruco_markers": int(keep_aruco.sum()) // ARUCO_CORNERS}
        return np.ascontiguousarray(points, dtype=np.float64), ids.astype(np.int64), counts

    def _render(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        c = CHARUCO
        model = board_model()
        # Fixed draw order: background, view, ink and paper greys, camera (then noise).
        bg, meta = self.background(rng, self.shape)
        hm, vmeta = board_homography(rng, self.shape, model.size)
        black = float(rng.uniform(*c["black"]))
        white = float(rng.uniform(*c["white"]))
        cam = self.camera_params(rng)
        paper, ink = board_coverage(hm, self.shape, model)
        img = bg.astype(_F32)
        img *= _F32(1) - paper
        img += _F32(white) * (paper - ink) + _F32(black) * ink
        image = self.camera(img, cam, rng, bool(self.config["clean"]))
        points, ids, counts = self._truth(hm, self.config["targets"])
        meta.update(vmeta)
        meta.update(black=black, white=white, contrast=white - black, **counts)
        meta.update(cam)
        return image, points, ids, meta

    def manifest_extra(self) -> dict[str, Any]:
        return {
            "board": {"squares": list(BOARD_SQUARES), "square_length": SQUARE_LENGTH, "marker_length": MARKER_LENGTH,
                      "dictionary": DICTIONARY, "legacy_pattern": LEGACY_PATTERN, "units_per_square": UNITS_PER_SQUARE,
                      "paper_margin_units": PAPER_UNITS},
            "distribution": _lists(CHARUCO),
            "rendering": (f"exact point sampling of the generateImage bitmap through the view homography, "
                          f"{SUPERSAMPLE}x{SUPERSAMPLE} samples per pixel where the colour varies, box mean"),
            "ground_truth": {"chessboard": "ChArUco corners, ids = ChArUco corner id (0..23)",
                             "aruco": "marker corners TL,TR,BR,BL, ids = marker_id * 4 + corner (0..67); markers "
                                      "wholly inside only",
                             "margin_px": MARGIN_PX},
            "ground_truth_checksums": {split: {t: truth_checksums(self, split, CHECKSUM_N, t)
                                               for t in ("chessboard", "aruco")} for split in SPLITS},
        }


def truth_checksums(ds: CharucoSynthetic, split: str, n: int, targets: str) -> dict[str, Any]:
    """sha256 of the first ``n`` frames' points (count, then float64 xy) and ids (int64), in order."""
    hp, hi = hashlib.sha256(), hashlib.sha256()
    for i in range(n):
        pts, ids = ds.ground_truth(split, i, targets)
        hp.update(np.int64(len(pts)).astype("<i8").tobytes())
        hp.update(np.ascontiguousarray(pts, dtype="<f8").tobytes())
        hi.update(np.ascontiguousarray(ids, dtype="<i8").tobytes())
    return {"n": n, "points_sha256": hp.hexdigest(), "ids_sha256": hi.hexdigest()}


def write_manifest() -> str:
    """Regenerate datasets/charuco-synthetic/v1.json (python -m markerbench.datasets.synthetic.charuco_frames)."""
    path = manifest_path(CharucoSynthetic)  # type: ignore[arg-type]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(CharucoSynthetic().manifest(), indent=2) + "\n")
    return str(path)


if __name__ == "__main__":
    print(write_manifest())
