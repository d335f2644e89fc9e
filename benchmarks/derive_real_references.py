#!/usr/bin/env python
"""Derive the reference points of the real datasets in markerbench/data/real/ from the upstream data.

    python benchmarks/derive_real_references.py [SRC] [--out DIR] [--check]

SRC (default /work/shared/datasets/real) holds the upstream folders, each with its
SOURCE.md. Without --check the script copies the images (unchanged bytes) and writes,
per dataset, annotations.csv (``file,x,y,id``), dataset.json and SOURCE.md (the upstream
SOURCE.md plus a section on what was derived here), then markerbench/data/real/README.md.
With --check it writes nothing: it recomputes every reference and verifies that the
committed annotations.csv files are reproduced (same files and ids, coordinates within
1e-4 px) and that the committed images are byte-identical to the upstream ones; exit 1
if not.

All coordinates are OpenCV's: x right, y down, (0, 0) the CENTRE of the top-left pixel
(docs/design.md). Images are decoded as markerbench's folder datasets decode them
(cv2.imdecode, then cvtColor to grey), so the references refer to the same pixels a
detector sees.

Methods (details and numbers in each dataset's dataset.json and SOURCE.md):

* real-chessboard: findChessboardCornersSB(9x6, CALIB_CB_ACCURACY), then cornerSubPix
  (11x11 window), then one calibrateCamera per camera (left, right; 5-parameter
  radial/tangential model) over its 13 views; the reference is the 9x6 board layout
  reprojected through each view's fitted pose and the lens model.
* real-charuco: CharucoDetector corners (5x7 squares, DICT_6X6_250) of the 5 views, one
  calibrateCamera over all of them; reference = reprojected board corners.
* real-aruco, real-aruco-gridboard: a photometric model fit per marker: the marker's
  known cell pattern (black border + bits, 1 white cell around) mapped by a homography
  (its 4 corners are the unknowns), edges blurred by a logistic of fitted width, grey
  levels a + b*pattern + a linear illumination gradient; Levenberg-Marquardt on the
  pixel residuals. cv2.aruco (CORNER_REFINE_SUBPIX) only seeds it. On synthetic renders
  it recovers the corners to ~0.02 px; no corner detector's bias enters it.
* real-apriltag: the AprilTag-3 corners in AprilRobotics' test .txt files, moved by
  -0.5 px (AprilTag puts pixel centres at (0.5, 0.5)) and reordered to OpenCV's corner
  order.
* real-quadrant: QuadLoco's manual (row, col) centres, moved by -0.5 px (QuadLoco's
  pixel centres are at +0.5, see its sim::Sampler and the test below).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import re
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SRC = Path("/work/shared/datasets/real")
TOL_PX = 1e-4
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)


# ----------------------------------------------------------------------------- helpers

def read_grey(path: Path) -> np.ndarray:
    """Decode like markerbench.folder_dataset.decode_grey (imdecode ANYCOLOR, cvtColor)."""
    img = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH)
    if img is None or img.dtype != np.uint8:
        raise SystemExit(f"{path}: cannot decode as 8-bit")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return np.ascontiguousarray(img)


def rms(d: np.ndarray) -> float:
    """RMS Euclidean length of an (N, 2) array of differences."""
    d = np.asarray(d, float).reshape(-1, 2)
    return float(np.sqrt((d ** 2).sum(1).mean())) if d.size else float("nan")


def r4(v: float) -> float:
    return float(round(float(v), 4))


def aruco_detect(grey: np.ndarray, dictionary, method: int) -> dict[int, np.ndarray]:
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = method
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, p).detectMarkers(grey)
    if ids is None:
        return {}
    out = {}
    for c, i in zip(corners, ids.ravel()):
        if int(i) in out:
            raise SystemExit(f"marker id {int(i)} found twice")
        out[int(i)] = c.reshape(4, 2).astype(np.float64)
    return out


def read_dictionary_yml(path: Path):
    d = cv2.aruco.Dictionary()
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not d.readDictionary(fs.root()):
        raise SystemExit(f"{path}: not a dictionary")
    return d


# ------------------------------------------------------------- photometric marker fit

def homog4(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Exact float64 homographies taking 4 src points to 4 dst points; dst (..., 4, 2) -> (..., 3, 3)."""
    src = np.asarray(src, float); dst = np.asarray(dst, float)
    batch = dst.shape[:-2]
    x, y = src[:, 0], src[:, 1]
    X, Y = dst[..., 0], dst[..., 1]
    a = np.zeros(batch + (8, 8)); b = np.zeros(batch + (8,))
    a[..., 0::2, 0], a[..., 0::2, 1], a[..., 0::2, 2] = x, y, 1
    a[..., 1::2, 3], a[..., 1::2, 4], a[..., 1::2, 5] = x, y, 1
    a[..., 0::2, 6], a[..., 0::2, 7] = -X * x, -X * y
    a[..., 1::2, 6], a[..., 1::2, 7] = -Y * x, -Y * y
    b[..., 0::2], b[..., 1::2] = X, Y
    h = np.linalg.solve(a, b[..., None])[..., 0]
    return np.concatenate([h, np.ones(batch + (1,))], -1).reshape(batch + (3, 3))


def marker_cells(dictionary, marker_id: int) -> tuple[np.ndarray, int]:
    """Cells of a marker (1 white, 0 black), black border included, one white cell around."""
    n = dictionary.markerSize + 2
    m = cv2.aruco.generateImageMarker(dictionary, int(marker_id), n, borderBits=1)
    return np.pad((m > 127).astype(np.float64), 1, constant_values=1.0), n


def _render(params, x, y, cells, n):
    """Model pattern (0 black .. 1 white) at pixel centres (x, y) for parameter sets params (m, 9):
    the 4 image corners of the marker (OpenCV order) and log(edge width - 0.02) in cells. -> (m, N)."""
    params = np.atleast_2d(params)
    corners = params[:, :8].reshape(-1, 4, 2)
    s = (0.02 + np.exp(params[:, 8]))[:, None, None]           # edge width (cells), >= 0.02
    src = np.float64([[0, 0], [n, 0], [n, n], [0, n]])
    # image -> marker homographies: solve marker -> image, then invert
    hinv = np.linalg.inv(homog4(src, corners))
    w = hinv[:, 2, 0, None] * x + hinv[:, 2, 1, None] * y + hinv[:, 2, 2, None]
    u = (hinv[:, 0, 0, None] * x + hinv[:, 0, 1, None] * y + hinv[:, 0, 2, None]) / w
    v = (hinv[:, 1, 0, None] * x + hinv[:, 1, 1, None] * y + hinv[:, 1, 2, None]) / w
    edges = np.arange(-1, n + 2, dtype=np.float64)          # cell edges, marker units
    fu = 0.5 * (1.0 + np.tanh((u[..., None] - edges) / (2 * s)))  # logistic edge profile
    fv = 0.5 * (1.0 + np.tanh((v[..., None] - edges) / (2 * s)))
    bu, bv = fu[..., :-1] - fu[..., 1:], fv[..., :-1] - fv[..., 1:]
    covered = bu.sum(-1) * bv.sum(-1)
    return ((bv @ cells) * bu).sum(-1) + (1.0 - covered)


def fit_marker(grey: np.ndarray, seed: np.ndarray, cells: np.ndarray, n: int, roi_margin: float = 0.8,
               max_iter: int = 60) -> dict:
    """Levenberg-Marquardt fit of the marker model to the pixels around the marker.

    Returns the 4 corners (OpenCV order, pixel-centre convention), the formal 1-sigma
    corner uncertainty, the grey-level RMS residual and the number of pixels used.
    """
    img = grey.astype(np.float64)
    seed = np.asarray(seed, np.float64).reshape(4, 2)
    h = homog4(np.float64([[0, 0], [n, 0], [n, n], [0, n]]), seed)
    m = roi_margin
    box = np.float64([[-m, -m], [n + m, -m], [n + m, n + m], [-m, n + m]])
    poly = cv2.perspectiveTransform(box[None], h)[0]
    mask = np.zeros(img.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(poly * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    yy, xx = np.nonzero(mask)
    x, y, z = xx.astype(np.float64), yy.astype(np.float64), img[yy, xx]
    xc, yc = x.mean(), y.mean()

    def resid(P):
        """Residuals (m, N) for parameter sets P (m, 9); grey = a + b*pattern + gradient, solved exactly."""
        pat = _render(P, x, y, cells, n)
        A = np.stack([np.ones_like(pat), pat, np.broadcast_to(x - xc, pat.shape),
                      np.broadcast_to(y - yc, pat.shape)], -1)          # (m, N, 4)
        At = np.swapaxes(A, 1, 2)
        coef = np.linalg.solve(At @ A, At @ z[:, None])
        return z - (A @ coef)[..., 0]

    p = np.concatenate([seed.ravel(), [np.log(0.1)]])
    r = resid(p)[0]
    cost, lam, hstep = r @ r, 1e-3, 1e-4
    jtj = None
    eye = np.eye(p.size) * hstep
    for _ in range(max_iter):
        rr = resid(np.concatenate([p + eye, p - eye]))         # central differences, one batch
        jac = ((rr[:p.size] - rr[p.size:]) / (2 * hstep)).T
        jtj, g = jac.T @ jac, jac.T @ r
        accepted = False
        while lam < 1e8:
            step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), -g)
            rn = resid(p + step)[0]
            if rn @ rn < cost:
                p, r, cost, lam, accepted = p + step, rn, rn @ rn, max(lam / 3, 1e-9), True
                break
            lam *= 4
        if not accepted or np.abs(step[:8]).max() < 2e-6:
            break
    dof = max(r.size - p.size - 4, 1)
    cov = (cost / dof) * np.linalg.pinv(jtj)
    return {"corners": p[:8].reshape(4, 2), "sigma_px": np.sqrt(np.diag(cov)[:8]).reshape(4, 2),
            "edge_width_cells": float(0.02 + np.exp(p[8])), "grey_rms": float(np.sqrt(cost / r.size)),
            "n_pixels": int(r.size)}


# --------------------------------------------------------------------------- datasets

def derive_chessboard(src: Path) -> dict:
    """26 chessboard photos, 9x6 inner corners; per-camera calibrateCamera reference."""
    d = src / "opencv_samples_data" / "chessboard_stereo"
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)       # id = row*9 + col, unit squares
    rows, per_image, cams, sb_only = [], {}, {}, {}
    upstream = {}
    with open(d / "reference_opencv_calibfit.csv", newline="") as f:
        for r in csv.DictReader(f):
            upstream.setdefault(r["image"], []).append((float(r["x_ref"]), float(r["y_ref"])))
    all_res, up_diff, sb_ref_diff, sb_sp_diff, sb_res = [], [], [], [], []
    files = []
    for cam in ("left", "right"):
        names = sorted(p.name for p in d.glob(f"{cam}*.jpg"))
        pts_sb, pts = [], []
        for name in names:
            g = read_grey(d / name)
            ok, c = cv2.findChessboardCornersSB(g, (9, 6), flags=cv2.CALIB_CB_ACCURACY)
            if not ok:
                raise SystemExit(f"{name}: chessboard not found")
            c = c.reshape(-1, 2).astype(np.float32)
            # Canonical board orientation (SB may return the 180-degree-rotated order): the
            # square diagonally inside corner 0 is white on this 10x7 board; 180 degrees
            # swaps that colour. The order must be right-handed in the image (no mirror).
            a, b = c[1] - c[0], c[9] - c[0]
            q = c[0] + 0.5 * a + 0.5 * b
            if g[int(round(q[1])), int(round(q[0]))] < np.median(g):
                c = c[::-1].copy()
                a, b = c[1] - c[0], c[9] - c[0]
            if a[0] * b[1] - a[1] * b[0] <= 0:
                raise SystemExit(f"{name}: mirrored corner order")
            sp = cv2.cornerSubPix(g, c.reshape(-1, 1, 2).copy(), (5, 5), (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2)
            pts_sb.append(c); pts.append(sp)
            sb_sp_diff.append(np.linalg.norm(sp - c, axis=1))
        flags = 0
        rms_cv, K, dist, rvecs, tvecs = cv2.calibrateCamera([obj] * len(pts), [p.reshape(-1, 1, 2) for p in pts],
                                                            (640, 480), None, None, flags=flags)
        # the same fit on the SB corners alone (the upstream CSV's recipe) for comparison
        _, K0, dist0, rv0, tv0 = cv2.calibrateCamera([obj] * len(pts), [p.reshape(-1, 1, 2) for p in pts_sb],
                                                     (640, 480), None, None, flags=flags)
        cams[cam] = {"rms_px": r4(rms_cv), "fx": r4(K[0, 0]), "fy": r4(K[1, 1]), "cx": r4(K[0, 2]),
                     "cy": r4(K[1, 2]), "dist_k1_k2_p1_p2_k3": [round(float(v), 5) for v in dist.ravel()]}
        for k, name in enumerate(names):
            ref = cv2.projectPoints(obj, rvecs[k], tvecs[k], K, dist)[0].reshape(-1, 2)
            res = pts[k] - ref
            all_res.append(res)
            per_image[name] = r4(rms(res))
            ref0 = cv2.projectPoints(obj, rv0[k], tv0[k], K0, dist0)[0].reshape(-1, 2)
            sb_res.append(pts_sb[k] - ref0)
            sb_ref_diff.append(np.linalg.norm(ref - ref0, axis=1))
            up = np.array(upstream[name])
            # upstream rows are in SB order; match by nearest point (order-independent)
            dd = np.linalg.norm(ref[:, None, :] - up[None, :, :], axis=2).min(1)
            up_diff.append(dd)
            sb_only[name] = float(np.linalg.norm(ref0[:, None] - up[None], axis=2).min(1).max())
            for i, (x, y) in enumerate(ref):
                rows.append((name, float(x), float(y), i))
            files.append(name)
    all_res, sb_res = np.concatenate(all_res), np.concatenate(sb_res)
    up_diff, sb_ref_diff, sb_sp_diff = map(np.concatenate, (up_diff, sb_ref_diff, sb_sp_diff))
    worst = max(per_image, key=per_image.get)
    edge = np.zeros(54, bool)
    ij = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    edge[(ij[:, 0] == 0) | (ij[:, 0] == 8) | (ij[:, 1] == 0) | (ij[:, 1] == 5)] = True
    split = lambda res: (rms(res.reshape(-1, 54, 2)[:, ~edge]), rms(res.reshape(-1, 54, 2)[:, edge]))
    (sp_in, sp_edge), (sb_in, sb_edge) = split(all_res), split(sb_res)
    sb_max = float(np.linalg.norm(sb_res, axis=1).max())
    meta = {
        "name": "real-chessboard", "version": "1",
        "description": "26 real photos (13 stereo pairs, 640x480 grey) of a 10x7-square chessboard: 54 inner "
                       "X-corners each, with a camera-model-fit reference",
        "mode": "frame", "origin": "center",
        "licence": "Apache-2.0 AND BSD-3-Clause (OpenCV samples/data, via Debian opencv-doc 4.6.0+dfsg-12); "
                   "image origins third-party, see SOURCE.md",
        "source": "opencv/opencv 4.6.0 samples/data/left*.jpg, right*.jpg",
        "target": {"type": "chessboard", "squares": [10, 7], "inner_corners": [9, 6], "ids": "row*9+col"},
        "reference": {
            "method": "cv2.findChessboardCornersSB(9x6, CALIB_CB_ACCURACY) then cv2.cornerSubPix (winSize 5,5 = "
                      "11x11 px), then cv2.calibrateCamera per camera (left, right separately; 13 views each; "
                      "k1,k2,p1,p2,k3) with the 9x6 unit-square layout; reference = layout reprojected through each "
                      "view's pose and the lens model. ids = row*9+col in a canonical board orientation (the square "
                      "diagonally inside corner 0 is white).",
            "seeded_by": "cv2.findChessboardCornersSB + cv2.cornerSubPix",
            "fit_residual_px": r4(rms(all_res)),
            "per_image_residual_px": per_image,
            "residual_definition": "RMS Euclidean distance between the cornerSubPix corners and the reprojected "
                                   "reference, per image and over all 1404 points",
            "worst_image": {worst: per_image[worst]},
            "residual_interior_vs_edge_px": {"interior": r4(sp_in), "edge": r4(sp_edge)},
            "sb_only_fit_residual_interior_vs_edge_px": {"interior": r4(sb_in), "edge": r4(sb_edge),
                                                         "max": r4(sb_max)},
            "cameras": cams,
            "comparisons": {
                "upstream_reference_opencv_calibfit_csv": {
                    "max_px": r4(up_diff.max()), "rms_px": r4(rms(np.c_[up_diff, 0 * up_diff])),
                    "note": "upstream CSV = SB corners without cornerSubPix + the same calibrateCamera; this "
                            "script reproduces it to %.1e px when cornerSubPix is left out" % max(sb_only.values())},
                "reference_from_sb_only_vs_this_px": {"max": r4(sb_ref_diff.max()),
                                                      "rms": r4(np.sqrt((sb_ref_diff ** 2).mean()))},
                "cornersubpix_moves_sb_corners_px": {"max": r4(sb_sp_diff.max()),
                                                     "rms": r4(np.sqrt((sb_sp_diff ** 2).mean()))},
            },
            "bias_note": "A reference from one detector plus a model fit is not ground truth. The fit removes "
                         "random per-corner error but keeps any systematic bias of the seeding detector that the "
                         "lens model can absorb, so it favours detectors that behave like cv2.cornerSubPix with "
                         "an 11x11 window (markerbench's corner-subpix family) by an unknown share of the fit "
                         "residual. SB corners alone fit the lens model worse at the board's edge rows and columns "
                         "(edge-corner residual %.2f px with SB vs %.2f with cornerSubPix; worst SB corner %.2f "
                         "px off the model), which is why cornerSubPix is used; the SB-only reference differs "
                         "from this one by the amounts in comparisons." % (sb_edge, sp_edge, sb_max),
        },
    }
    corr = ("Only chessboard_stereo/ is used here (the negatives and the video are not copied). The upstream "
            "reference_opencv_calibfit.csv is reproduced to %.1e px by the same fit on the raw SB corners; this "
            "dataset adds cornerSubPix before the fit, which moves the reference by up to %.2f px (RMS %.2f px; "
            "%.2f px at the board's outer rows and columns, where SB fits the lens model worst, %.2f px inside)." % (
                max(sb_only.values()), up_diff.max(), np.sqrt((up_diff ** 2).mean()),
                np.sqrt((up_diff.reshape(-1, 54)[:, edge] ** 2).mean()),
                np.sqrt((up_diff.reshape(-1, 54)[:, ~edge] ** 2).mean())))
    return {"dir": "real-chessboard", "src": d, "files": files, "rows": rows, "meta": meta,
            "upstream_source": src / "opencv_samples_data" / "SOURCE.md", "corrections": corr}


CHARUCO_FILES = ["img_00.jpg", "img_01.jpg", "img_02.jpg", "img_03.jpg", "chocclusion_original.jpg"]


def _charuco_fit(d: Path):
    dic = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, dic)
    det = cv2.aruco.CharucoDetector(board)
    objs, imgs, ids = [], [], []
    for name in CHARUCO_FILES:
        cc, ci, _, _ = det.detectBoard(read_grey(d / name))
        ci = ci.ravel()
        o, i = board.matchImagePoints(cc.reshape(-1, 1, 2), ci)
        objs.append(o); imgs.append(i); ids.append(ci)
    rms_cv, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, (640, 480), None, None)
    return board, objs, imgs, ids, K, dist, rvecs, tvecs, rms_cv


def derive_charuco(src: Path) -> dict:
    d = src / "opencv_contrib_aruco_tutorial"
    board, objs, imgs, ids, K, dist, rvecs, tvecs, rms_cv = _charuco_fit(d)
    upstream = {}
    with open(d / "charuco_reference_opencv_calibfit.csv", newline="") as f:
        for r in csv.DictReader(f):
            upstream[(r["image"], int(r["charuco_id"]))] = (float(r["x_ref"]), float(r["y_ref"]))
    rows, per_image, all_res, up_d, hom = [], {}, [], [], {}
    for k, name in enumerate(CHARUCO_FILES):
        ref = cv2.projectPoints(objs[k], rvecs[k], tvecs[k], K, dist)[0].reshape(-1, 2)
        det = imgs[k].reshape(-1, 2).astype(np.float64)
        all_res.append(det - ref)
        per_image[name] = r4(rms(det - ref))
        up_d += [np.hypot(*(np.array(upstream[(name, int(c))]) - ref[j])) for j, c in enumerate(ids[k])]
        # for comparison: a plain homography per image (no lens model)
        o2 = objs[k].reshape(-1, 3)[:, :2].astype(np.float64)
        H, _ = cv2.findHomography(o2, det, 0)
        hom[name] = r4(rms(det - cv2.perspectiveTransform(o2[None], H)[0]))
        for j, c in enumerate(ids[k]):
            rows.append((name, float(ref[j, 0]), float(ref[j, 1]), int(c)))
    all_res = np.concatenate(all_res)
    up_d = np.array(up_d)
    worst = max(per_image, key=per_image.get)
    meta = {
        "name": "real-charuco", "version": "1",
        "description": "5 real photos (640x480 colour) of OpenCV's tutorial ChArUco board (5x7 squares, "
                       "DICT_6X6_250; one partly covered by a mouse): ChArUco X-corners, camera-model-fit reference",
        "mode": "frame", "origin": "center",
        "licence": "Apache-2.0 (opencv/opencv_contrib)",
        "source": "opencv/opencv_contrib@9d733ef5 modules/aruco/tutorials/{aruco_calibration/images/img_00..03.jpg,"
                  "charuco_detection/images/chocclusion_original.jpg}",
        "target": {"type": "charuco", "squares_x": 5, "squares_y": 7, "square_length": 0.04, "marker_length": 0.02,
                   "dictionary": "DICT_6X6_250", "legacy_pattern": False,
                   "markerbench_options": "-O charuco.squares_x=5 -O charuco.squares_y=7 -O charuco.marker_length=0.02"},
        "reference": {
            "method": "cv2.aruco.CharucoDetector (CharucoBoard 5x7, square 0.04, marker 0.02, DICT_6X6_250) on all "
                      "5 images, one cv2.calibrateCamera over all detected corners of the 5 views (k1,k2,p1,p2,k3); "
                      "reference = board corners reprojected through each view's pose and the lens model. Only "
                      "the corners CharucoDetector returns are listed (24 per full view, 16 in the occluded one); "
                      "ids = ChArUco corner ids (row*4+col of the 4x6 inner corners).",
            "seeded_by": "cv2.aruco.CharucoDetector (its cornerSubPix-refined interpolated corners)",
            "fit_residual_px": r4(rms(all_res)),
            "per_image_residual_px": per_image,
            "residual_definition": "RMS Euclidean distance between the CharucoDetector corners and the "
                                   "reprojected reference",
            "worst_image": {worst: per_image[worst]},
            "camera": {"rms_px": r4(rms_cv), "fx": r4(K[0, 0]), "fy": r4(K[1, 1]), "cx": r4(K[0, 2]),
                       "cy": r4(K[1, 2]), "dist_k1_k2_p1_p2_k3": [round(float(v), 5) for v in dist.ravel()]},
            "comparisons": {
                "upstream_charuco_reference_opencv_calibfit_csv": {
                    "max_px": r4(up_d.max()), "rms_px": r4(np.sqrt((up_d ** 2).mean())),
                    "note": "upstream calibrated on img_00..03 only and posed chocclusion_original by solvePnP; "
                            "this fit uses all 5 views"},
                "per_image_homography_residual_px": hom,
            },
            "bias_note": "Seeded by one detector (CharucoDetector, i.e. cornerSubPix on the X-corners) and a lens "
                         "model fitted on only 5 views (117 points for 9 intrinsic + 30 pose parameters), so it "
                         "favours cornerSubPix-like detectors and may carry lens-model error near the image border. "
                         "Only ChArUco corners are listed: X-like junctions inside the markers' bit patterns are "
                         "not in the reference and count as false positives for a generic X-corner detector.",
        },
    }
    return {"dir": "real-charuco", "src": d, "files": list(CHARUCO_FILES), "rows": rows, "meta": meta,
            "upstream_source": d / "SOURCE.md"}


def _photofit_images(d: Path, images: list[tuple[str, object]], gold: dict, xmodel: dict | None) -> dict:
    """Photometric fits of every marker cv2.aruco finds in the images, plus comparisons."""
    rows, fits, comp = [], {}, {}
    for name, dic in images:
        g = read_grey(d / name)
        seeds = aruco_detect(g, dic, cv2.aruco.CORNER_REFINE_SUBPIX)
        dets = {lab: aruco_detect(g, dic, m) for lab, m in
                (("none", cv2.aruco.CORNER_REFINE_NONE), ("contour", cv2.aruco.CORNER_REFINE_CONTOUR),
                 ("apriltag", cv2.aruco.CORNER_REFINE_APRILTAG))}
        dets["subpix"] = seeds
        pf, info = {}, []
        for mid in sorted(seeds):
            cells, n = marker_cells(dic, mid)
            f = fit_marker(g, seeds[mid], cells, n)
            pf[mid] = f["corners"]
            info.append((f["sigma_px"].max(), f["grey_rms"], np.abs(f["corners"] - seeds[mid]).max()))
            for k in range(4):
                rows.append((name, float(f["corners"][k, 0]), float(f["corners"][k, 1]), mid * 4 + k))
        fits[name] = pf
        info = np.array(info)

        def diff(other: dict, shift: float = 0.0) -> dict:
            common = [m for m in sorted(pf) if m in other]
            dd = np.concatenate([other[m] - shift - pf[m] for m in common]) if common else np.zeros((0, 2))
            return {"n_markers": len(common), "rms_px": r4(rms(dd)), "mean_dx_dy_px": [r4(v) for v in dd.mean(0)],
                    "max_abs_px": r4(np.abs(dd).max())} if common else {"n_markers": 0}

        c = {"n_markers": len(pf), "formal_sigma_px_max": r4(info[:, 0].max()),
             "grey_residual_rms_dn_range": [round(float(info[:, 1].min()), 1), round(float(info[:, 1].max()), 1)],
             "detector_minus_reference": {lab: diff(v) for lab, v in dets.items()}}
        c["detector_minus_reference"]["apriltag_minus_0.5"] = diff(dets["apriltag"], 0.5)
        if name in gold:
            c["gold_int_minus_reference"] = diff(gold[name])
        if xmodel is not None and name in xmodel:
            c["charuco_xcorner_model_minus_reference"] = diff(xmodel[name])
        comp[name] = c
    return {"rows": rows, "fits": fits, "comp": comp}


def _gold(d: Path) -> dict:
    gold = {}
    with open(d / "gold_marker_corners_int_from_opencv_tests.csv", newline="") as f:
        for r in csv.DictReader(f):
            gold.setdefault(r["image"], {})[int(r["marker_id"])] = np.array(
                [float(r[k]) for k in ("x0", "y0", "x1", "y1", "x2", "y2", "x3", "y3")]).reshape(4, 2)
    return gold


ARUCO_FILES = ["singlemarkersoriginal.jpg", "choriginal.jpg", "chocclusion_original.jpg",
               "img_00.jpg", "img_02.jpg", "img_03.jpg"]


def derive_aruco(src: Path) -> dict:
    d = src / "opencv_contrib_aruco_tutorial"
    d6 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    # ChArUco X-corner camera model (independent of marker-corner detection) for comparison
    board, objs, imgs, ids, K, dist, rvecs, tvecs, _ = _charuco_fit(d)
    objm, bids = board.getObjPoints(), list(board.getIds().ravel())
    view = {"img_00.jpg": 0, "choriginal.jpg": 1, "img_02.jpg": 2, "img_03.jpg": 3, "chocclusion_original.jpg": 4}
    xmodel = {name: {int(m): cv2.projectPoints(np.array(objm[j], np.float64), rvecs[k], tvecs[k], K, dist)[0]
                     .reshape(4, 2) for j, m in enumerate(bids)} for name, k in view.items()}
    out = _photofit_images(d, [(f, d6) for f in ARUCO_FILES], _gold(d), xmodel)
    per_image = {}
    for name, c in out["comp"].items():
        x = c.get("charuco_xcorner_model_minus_reference")
        per_image[name] = x["rms_px"] if x else None
    # singlemarkers has no independent model: report the subpix-vs-reference RMS there
    per_image["singlemarkersoriginal.jpg"] = out["comp"]["singlemarkersoriginal.jpg"]["detector_minus_reference"][
        "subpix"]["rms_px"]
    vals = np.array(list(per_image.values()))
    worst = max(per_image, key=per_image.get)
    meta = {
        "name": "real-aruco", "version": "1",
        "description": "6 real photos (640x480 colour) from OpenCV's ArUco tutorials: 6 single markers and the "
                       "ChArUco board's markers (DICT_6X6_250); all 4 corners of each marker, photometric-fit "
                       "reference",
        "mode": "frame", "origin": "center",
        "licence": "Apache-2.0 (opencv/opencv_contrib)",
        "source": "opencv/opencv_contrib@9d733ef5 modules/aruco/tutorials/{aruco_detection/images/"
                  "singlemarkersoriginal.jpg, charuco_detection/images/choriginal.jpg, chocclusion_original.jpg, "
                  "aruco_calibration/images/img_00,02,03.jpg}",
        "dictionary": "DICT_6X6_250",
        "target": {"type": "aruco", "dictionary": "DICT_6X6_250", "ids": "marker_id*4+k"},
        "reference": {
            "method": "Per-marker photometric model fit: the marker's known cells (black border + 6x6 bits, one "
                      "white cell around) mapped into the image by a homography whose 4 corner positions are the "
                      "unknowns; edges blurred by a fitted logistic width; grey = a + b*pattern + linear "
                      "illumination gradient; Levenberg-Marquardt over all pixels within 0.8 cell of the marker. "
                      "Recovers corners to ~0.02 px on synthetic renders. Every marker cv2.aruco finds is listed "
                      "(the set is complete for these images). ids = marker_id*4 + k, k = 0..3 in OpenCV's corner "
                      "order (the marker's own TL, TR, BR, BL).",
            "seeded_by": "cv2.aruco.ArucoDetector (DICT_6X6_250, CORNER_REFINE_SUBPIX) as the starting point only",
            "fit_residual_px": r4(np.sqrt((vals ** 2).mean())),
            "per_image_residual_px": per_image,
            "residual_definition": "no fit residual in px exists for a per-marker fit (its formal 1-sigma "
                                   "uncertainty is <= 0.12 px). Given instead: for the 5 ChArUco views the RMS "
                                   "difference to the marker corners predicted by the ChArUco X-corner camera "
                                   "model (an independent measurement; it extrapolates for the outer markers and "
                                   "assumes a perfect print); for singlemarkersoriginal.jpg the RMS difference to "
                                   "cv2.aruco CORNER_REFINE_SUBPIX. Read it as the reference's uncertainty scale "
                                   "(~0.3-0.5 px), not as a residual.",
            "worst_image": {worst: per_image[worst]},
            "gold_integer_corners": "The upstream integer 'gold' corners (opencv_contrib test_aruco_tutorial.cpp, "
                                    "checked there to +-1 px) equal cv2.aruco CORNER_REFINE_NONE output exactly: "
                                    "integer contour vertices, quantised to 1 px and ~0.5 px inside each edge. "
                                    "They are not used as the reference; their RMS difference to it is in "
                                    "comparisons (gold_int_minus_reference).",
            "comparisons": out["comp"],
            "bias_note": "Not seeded by any corner detector's estimate (the seed only starts the fit), so it does "
                         "not favour one refinement method. Its own assumptions: a planar, sharp-cornered print with "
                         "square cells, one symmetric edge profile, locally affine illumination, no lens curvature "
                         "across one marker; JPEG blocking and colour demosaicing (cells ~2.7-4 px) limit it on "
                         "these images. cv2.aruco's CORNER_REFINE_APRILTAG sits +0.5 px off in x and y (AprilTag "
                         "convention); compare after subtracting 0.5.",
        },
    }
    corr = ("choriginal.jpg is byte-identical to img_01.jpg (kept under the name the gold corners use). The "
            "upstream gold corners are exactly cv2.aruco's CORNER_REFINE_NONE output (integer contour vertices), "
            "so they are not used as the reference (see dataset.json gold_int_minus_reference).")
    return {"dir": "real-aruco", "src": d, "files": list(ARUCO_FILES), "rows": out["rows"], "meta": meta,
            "upstream_source": d / "SOURCE.md", "corrections": corr}


def derive_aruco_gridboard(src: Path) -> dict:
    d = src / "opencv_contrib_aruco_tutorial"
    cd = read_dictionary_yml(d / "tutorial_dict.yml")
    name = "gboriginal.png"
    out = _photofit_images(d, [(name, cd)], _gold(d), None)
    pf = out["fits"][name]
    ks = sorted(pf)
    im = np.concatenate([pf[k] for k in ks])
    uv = np.float64([[0, 0], [1, 0], [1, 1], [0, 1]])
    best = None
    for sep in np.arange(0.15, 0.3501, 0.005):   # marker separation / marker side, fitted
        o = np.concatenate([np.array([(k % 5) * (1 + sep), (k // 5) * (1 + sep)]) + uv for k in ks])
        H, _ = cv2.findHomography(o, im, 0)
        r = rms(im - cv2.perspectiveTransform(o[None], H)[0])
        if best is None or r < best[0]:
            best = (r, sep)
    comp = out["comp"]
    comp[name]["gridboard_homography_fit_to_reference"] = {
        "rms_px": r4(best[0]), "separation_ratio": round(float(best[1]), 3),
        "note": "one homography over the 140 fitted corners of the 5x7 GridBoard layout (ids 0..34, marker "
                "separation fitted; the tutorial's 0.01/0.04 = 0.25 fits worse); residual is paper "
                "non-flatness plus per-corner noise (a radial lens term does not reduce it)"}
    meta = {
        "name": "real-aruco-gridboard", "version": "1",
        "description": "1 real photo (640x480) of OpenCV's tutorial ArUco GridBoard (5x7 markers, ids 0..34, "
                       "custom 6x6-bit dictionary tutorial_dict.yml): all 4 corners of 35 markers, photometric-fit "
                       "reference",
        "mode": "frame", "origin": "center",
        "licence": "Apache-2.0 (opencv/opencv_contrib)",
        "source": "opencv/opencv_contrib@9d733ef5 modules/aruco/tutorials/aruco_board_detection/images/"
                  "gboriginal.png; dictionary modules/aruco/samples/tutorial_dict.yml@b042744a",
        "dictionary": "tutorial_dict.yml (custom, 35 markers of 6x6 bits; in this folder)",
        "target": {"type": "aruco-gridboard", "markers_x": 5, "markers_y": 7, "dictionary_file": "tutorial_dict.yml",
                   "ids": "marker_id*4+k"},
        "reference": {
            "method": "Per-marker photometric model fit, as in real-aruco (see there), with the markers' cells "
                      "from tutorial_dict.yml. ids = marker_id*4 + k, k = 0..3 in OpenCV's corner order.",
            "seeded_by": "cv2.aruco.ArucoDetector (tutorial_dict.yml, CORNER_REFINE_SUBPIX) as the starting point "
                         "only",
            "fit_residual_px": r4(best[0]),
            "per_image_residual_px": {name: r4(best[0])},
            "residual_definition": "RMS residual of one GridBoard-layout homography fitted to the 140 reference "
                                   "corners (an external consistency check; formal 1-sigma of the per-marker fits "
                                   "<= %.2f px)" % comp[name]["formal_sigma_px_max"],
            "comparisons": comp,
            "bias_note": "As real-aruco: not seeded by any corner detector's estimate. Separate from real-aruco "
                         "because it needs the custom dictionary tutorial_dict.yml (copied here), which the "
                         "predefined-dictionary detectors cannot decode.",
        },
    }
    return {"dir": "real-aruco-gridboard", "src": d, "files": [name], "rows": out["rows"], "meta": meta,
            "upstream_source": d / "SOURCE.md", "extra_files": ["tutorial_dict.yml"]}


# OpenCV's corner j of a tag = the .txt's corner APRIL_TO_CV[j]. AprilTag winds the other way round
# the tag (its lb, rb, rt, lt); measured here: with this permutation every tag cv2.aruco
# (DICT_APRILTAG_36h11) finds matches, none needs another.
APRIL_TO_CV = (1, 0, 3, 2)


def derive_apriltag(src: Path) -> dict:
    d = src / "apriltag_test_nasa_swarmathon"
    dic = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    rows, files, per_image, comp = [], [], {}, {}
    all_cv, all_cv_raw, all_sub, all_pf = [], [], [], []
    for txt in sorted(d.glob("*.txt")):
        name = txt.with_suffix(".jpg").name
        g = read_grey(d / name)
        tags = []
        for line in txt.read_text().splitlines():
            if not line.strip():
                continue
            nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
            if len(nums) != 9:
                raise SystemExit(f"{txt.name}: unexpected line {line!r}")
            q = np.array(nums[1:]).reshape(4, 2)[list(APRIL_TO_CV)] - 0.5   # -> OpenCV convention and order
            tags.append((int(nums[0]), q))
        files.append(name)
        for tid, q in tags:
            for k in range(4):
                rows.append((name, float(q[k, 0]), float(q[k, 1]), tid * 4 + k))
        # verification against cv2.aruco (matched by tag centre within 5 px)
        c = {"n_reference_tags": len(tags)}
        for lab, m in (("apriltag", cv2.aruco.CORNER_REFINE_APRILTAG), ("subpix", cv2.aruco.CORNER_REFINE_SUBPIX)):
            p = cv2.aruco.DetectorParameters(); p.cornerRefinementMethod = m
            corners, ids, _ = cv2.aruco.ArucoDetector(dic, p).detectMarkers(g)
            cs = [x.reshape(4, 2).astype(np.float64) for x in corners]
            dd, wrong_order = [], 0
            for _, q in tags:
                near = [x for x in cs if np.linalg.norm(x.mean(0) - q.mean(0)) < 5]
                if near:
                    dd.append(near[0] - q)
                    # is the converted order the best of the 8 cyclic/reversed orders?
                    orders = [np.roll(q, s_, 0) for s_ in range(4)] + [np.roll(q[::-1], s_, 0) for s_ in range(4)]
                    wrong_order += int(np.argmin([np.abs(near[0] - o).max() for o in orders]) != 0)
            dd = np.concatenate(dd) if dd else np.zeros((0, 2))
            c[f"cv2_{lab}_corner_order_mismatches"] = wrong_order
            c[f"cv2_{lab}_found"] = len(cs)
            c[f"cv2_{lab}_matched"] = len(dd) // 4
            c[f"cv2_{lab}_minus_reference"] = {"rms_px": r4(rms(dd)), "mean_dx_dy_px": [r4(v) for v in dd.mean(0)]}
            if lab == "apriltag":
                all_cv_raw.append(dd)
                all_cv.append(dd - 0.5)
                c["cv2_apriltag_minus_0.5_minus_reference"] = {"rms_px": r4(rms(dd - 0.5))}
            else:
                all_sub.append(dd)
        # an independent check: the photometric marker fit (as in real-aruco) seeded at the reference
        cells, n = marker_cells(dic, 0)
        pdd = np.concatenate([fit_marker(g, q, cells, n)["corners"] - q for _, q in tags])
        all_pf.append(pdd)
        c["photometric_fit_minus_reference"] = {"rms_px": r4(rms(pdd)), "median_abs_px": r4(np.median(np.abs(pdd))),
                                                "mean_dx_dy_px": [r4(v) for v in pdd.mean(0)]}
        per_image[name] = r4(rms(pdd))
        comp[name] = c
    cv_raw, cv_cor, sub, pfd = (np.concatenate(a) for a in (all_cv_raw, all_cv, all_sub, all_pf))
    comp["all_images"] = {
        "cv2_apriltag_minus_reference": {"n_corners": len(cv_raw), "rms_px": r4(rms(cv_raw)),
                                         "mean_dx_dy_px": [r4(v) for v in cv_raw.mean(0)]},
        "cv2_apriltag_minus_0.5_minus_reference": {"rms_px": r4(rms(cv_cor)),
                                                   "mean_dx_dy_px": [r4(v) for v in cv_cor.mean(0)]},
        "cv2_subpix_minus_reference": {"n_corners": len(sub), "rms_px": r4(rms(sub)),
                                       "mean_dx_dy_px": [r4(v) for v in sub.mean(0)]},
        "photometric_fit_minus_reference": {"n_corners": len(pfd), "rms_px": r4(rms(pfd)),
                                            "median_abs_px": r4(np.median(np.abs(pfd))),
                                            "mean_dx_dy_px": [r4(v) for v in pfd.mean(0)]},
    }
    worst = max(per_image, key=per_image.get)
    meta = {
        "name": "real-apriltag", "version": "1",
        "description": "3 real outdoor photos (799x533 colour) of NASA Swarmathon cubes with small tag36h11 tags "
                       "(id 0, ~10-45 px): 4 corners per tag of the 47 tags AprilTag 3 detects",
        "mode": "frame", "origin": "center",
        "licence": "images CC BY-SA 2.0 (NASA Kennedy, Flickr; share-alike applies to these images); corner "
                   "data BSD-2-Clause (AprilRobotics/apriltag test data)",
        "source": "AprilRobotics/apriltag@1c21707a test/data/{33369213973_9d9bb4cc96_c,34085369442_304b6bafd9_c,"
                  "34139872896_defdb2f8d9_c}.{jpg,txt}; images from https://www.flickr.com/photos/nasakennedy/",
        "dictionary": "DICT_APRILTAG_36h11",
        "target": {"type": "apriltag", "dictionary": "DICT_APRILTAG_36h11", "ids": "tag_id*4+k",
                   "markerbench_options": "-O aruco-apriltag.dictionary=DICT_APRILTAG_36h11 (likewise for the "
                                          "other aruco-* detectors)"},
        "reference": {
            "method": "AprilTag 3's own corners (the regression outputs test/test_detection.c checks), converted: "
                      "-0.5 px in x and y (AprilTag puts pixel centres at (0.5, 0.5); AprilRobotics/apriltag#121) "
                      "and reordered to OpenCV's corner order (OpenCV corner j = .txt corner (1,0,3,2)[j]). "
                      "ids = tag_id*4 + k; every tag is id 0, so ids repeat within an image (match by position).",
            "seeded_by": "AprilTag 3 detector (AprilRobotics/apriltag), no fit",
            "fit_residual_px": r4(rms(pfd)),
            "per_image_residual_px": per_image,
            "residual_definition": "no fit: RMS difference between the reference and an independent photometric "
                                   "marker fit (as in real-aruco) seeded at the reference; dominated by a few "
                                   "grazing-angle tags (median |dx|,|dy| in comparisons)",
            "worst_image": {worst: per_image[worst]},
            "comparisons": comp,
            "completeness_note": "The reference lists only the tags AprilTag 3 detects (12, 25 and 10). Many more "
                                 "tags are visible (side faces, distant cubes); a detector that finds them scores "
                                 "false positives here, so precision is understated. Recall and localisation "
                                 "error on matched corners are meaningful.",
            "bias_note": "The reference is one detector's output (AprilTag 3 with edge refinement), so it favours "
                         "AprilTag-style quad fitting: cv2.aruco's CORNER_REFINE_APRILTAG reproduces it to %.2f px RMS "
                         "(the %d tags it finds) after its own +0.5 px offset is removed. On average it sits "
                         "(%+.2f, %+.2f) px from the photometric fit (fit minus reference)."
                         % (rms(cv_cor), len(cv_cor) // 4, *pfd.mean(0)),
        },
    }
    corr = ("The upstream note above says the agreement with OpenCV's CORNER_REFINE_APRILTAG shows the .txt "
            "convention matches OpenCV's. It does not: OpenCV's AprilTag refinement shares AprilTag's pixel-centre-"
            "at-(0.5, 0.5) convention, and both sit +0.5 px in x and y from OpenCV's own convention (measured here: "
            "cv2 APRILTAG minus .txt = (%+.3f, %+.3f) px, while cv2 SUBPIX minus (.txt - 0.5) = (%+.2f, %+.2f) px "
            "and the photometric fit minus (.txt - 0.5) = (%+.2f, %+.2f) px). The agreement is %.3f px RMS "
            "(not 0.01) after the shift. The .txt corners also wind the other way: OpenCV corner j = .txt corner "
            "(1,0,3,2)[j]." % (*cv_raw.mean(0), *sub.mean(0), *pfd.mean(0), rms(cv_cor)))
    return {"dir": "real-apriltag", "src": d, "files": files, "rows": rows, "meta": meta,
            "upstream_source": d / "SOURCE.md", "extra_files": ["README.md"], "corrections": corr}


def _symmetry_centre(g: np.ndarray, seed, radius: int = 5) -> np.ndarray:
    """Centre of 180-degree point symmetry (bilinear samples within a disc), coarse-to-fine search."""
    g = g.astype(np.float64)
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    m = (xx ** 2 + yy ** 2 <= radius ** 2) & ((xx != 0) | (yy != 0))
    dx, dy = xx[m].astype(float), yy[m].astype(float)

    def bil(x, y):
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        return (g[y0, x0] * (1 - fx) * (1 - fy) + g[y0, x0 + 1] * fx * (1 - fy)
                + g[y0 + 1, x0] * (1 - fx) * fy + g[y0 + 1, x0 + 1] * fx * fy)

    best = np.array(seed, float)
    for step in (0.2, 0.05, 0.01, 0.002):
        grid = [best + (i * step, j * step) for i in range(-6, 7) for j in range(-6, 7)]
        best = grid[int(np.argmin([np.sum((bil(c[0] + dx, c[1] + dy) - bil(c[0] - dx, c[1] - dy)) ** 2)
                                   for c in grid]))]
    return best


QUAD_FILES = ["p5q5.pgm", "p5q6.pgm", "p5q6r90.pgm"]


def derive_quadrant(src: Path) -> dict:
    d = src / "quadloco_quad_targets"
    manual = {}
    with open(d / "manual_centres.csv", newline="") as f:
        for r in csv.DictReader(f):
            manual[r["image"]] = (float(r["row"]), float(r["col"]))
    rows, comp, hyp = [], {}, {"pixel_corner": [], "pixel_centre": []}
    for name in QUAD_FILES:
        g = read_grey(d / name)
        row, col = manual[name]
        x, y = col - 0.5, row - 0.5               # QuadLoco (row, col), pixel centres at +0.5
        sub = cv2.cornerSubPix(g, np.float32([[[x, y]]]), (5, 5), (-1, -1), (3, 200, 1e-6)).reshape(2)
        sym = _symmetry_centre(g, (x, y))
        for key, (hx, hy) in (("pixel_corner", (x, y)), ("pixel_centre", (col, row))):
            hyp[key].append([hx - sub[0], hy - sub[1], hx - sym[0], hy - sym[1]])
        comp[name] = {"upstream_row_col": [row, col], "reference_xy": [r4(x), r4(y)],
                      "cornerSubPix_11x11_xy": [r4(v) for v in sub], "symmetry_centre_r5_xy": [r4(v) for v in sym],
                      "reference_minus_cornerSubPix_px": r4(np.hypot(x - sub[0], y - sub[1])),
                      "reference_minus_symmetry_px": r4(np.hypot(x - sym[0], y - sym[1]))}
        rows.append((name, float(x), float(y), None))
    # rotation consistency: p5q6r90 = rot90(p5q6, 1): (x, y) -> (y, W-1-x) in the pixel-centre convention
    w = read_grey(d / "p5q6.pgm").shape[1]
    x6, y6 = rows[1][1], rows[1][2]
    rot_pred = np.array([y6, w - 1 - x6])
    rot_diff = float(np.hypot(*(rot_pred - np.array(rows[2][1:3]))))
    rot_pred_c = np.array([manual["p5q6.pgm"][0], w - 1 - manual["p5q6.pgm"][1]])
    rot_diff_c = float(np.hypot(*(rot_pred_c - np.array(manual["p5q6r90.pgm"][::-1]))))
    h = {k: np.array(v) for k, v in hyp.items()}
    hyp_summary = {k: {"rms_vs_cornerSubPix_px": r4(rms(v[:, :2])), "rms_vs_symmetry_px": r4(rms(v[:, 2:])),
                       "mean_vs_symmetry_dx_dy_px": [r4(t) for t in v[:, 2:].mean(0)]} for k, v in h.items()}
    per_image = {n: comp[n]["reference_minus_symmetry_px"] for n in QUAD_FILES}
    meta = {
        "name": "real-quadrant", "version": "1",
        "description": "3 real 50x50 crops of photographed quadrant (Secchi-like X) targets from QuadLoco, one "
                       "centre each, manual reference (+-0.5 px)",
        "mode": "frame", "origin": "center",
        "licence": "MIT (Copyright (c) 2024 Stellacore)",
        "source": "Stellacore/QuadLoco@ca3a118a data/p5q5.pgm, p5q6.pgm, p5q6r90.pgm; centres from "
                  "test/test_appRealData.cpp",
        "target": {"type": "quadrant X-corner (two dark squares meeting at a corner)", "ids": "none"},
        "reference": {
            "method": "QuadLoco's manual centres img::Spot{row, col}, converted as x = col - 0.5, y = row - 0.5: "
                      "QuadLoco's pixel (r, c) covers [r, r+1) x [c, c+1) (its simulator samples pixel (r, c) at "
                      "(r+0.5, c+0.5), include/QuadLoco/simSampler.hpp), and the data agree: against the "
                      "cornerSubPix and point-symmetry centres of each crop the pixel-corner reading is 3x closer "
                      "than the pixel-centre reading (comparisons.hypotheses). p5q6r90.pgm is exactly "
                      "numpy.rot90(p5q6.pgm, 1) with its own manual centre, so it is not an independent photo.",
            "seeded_by": "none (manual measurement by QuadLoco's author)",
            "fit_residual_px": 0.5,
            "per_image_residual_px": per_image,
            "residual_definition": "fit_residual_px is the manual labels' uncertainty (+-0.5 px, as upstream's "
                                   "1 px test tolerance and the rotated copy's disagreement suggest); "
                                   "per_image_residual_px is the distance to the crop's 180-degree point-symmetry "
                                   "centre (disc radius 5 px) for scale",
            "worst_image": {max(per_image, key=per_image.get): max(per_image.values())},
            "comparisons": {"per_image": comp, "hypotheses": hyp_summary,
                            "rotated_copy_disagreement_px": {"pixel_corner": r4(rot_diff),
                                                             "pixel_centre": r4(rot_diff_c)}},
            "bias_note": "Manual, about +-0.5 px: good for detection and coarse localisation checks, not for "
                         "sub-0.1 px claims; any detector within ~0.5 px of it is consistent with it.",
        },
    }
    corr = ("The origin convention left open above is settled here: QuadLoco's Spot{row, col} has pixel centres "
            "at +0.5 (x = col - 0.5, y = row - 0.5 in OpenCV's convention). Evidence: QuadLoco's simulator samples "
            "pixel (r, c) at (r + 0.5, c + 0.5) (include/QuadLoco/simSampler.hpp); against each crop's "
            "cornerSubPix and point-symmetry centres the pixel-corner reading is %.2f / %.2f px RMS away, the "
            "pixel-centre reading %.2f / %.2f px; the rotated copy disagrees with the original by %.2f px under the "
            "pixel-corner reading and %.2f px under the pixel-centre one. manual_centres.csv's x=col, y=row columns "
            "are therefore NOT in OpenCV's convention." % (
                hyp_summary["pixel_corner"]["rms_vs_cornerSubPix_px"], hyp_summary["pixel_corner"]["rms_vs_symmetry_px"],
                hyp_summary["pixel_centre"]["rms_vs_cornerSubPix_px"], hyp_summary["pixel_centre"]["rms_vs_symmetry_px"],
                rot_diff, rot_diff_c))
    return {"dir": "real-quadrant", "src": d, "files": list(QUAD_FILES), "rows": rows, "meta": meta,
            "upstream_source": d / "SOURCE.md", "corrections": corr}


DERIVERS = (derive_chessboard, derive_charuco, derive_aruco, derive_aruco_gridboard, derive_apriltag,
            derive_quadrant)


# ------------------------------------------------------------------------ writing/checks

def fmt(v) -> str:
    return "" if v is None else f"{v:.6f}"


def write_csv(path: Path, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["file", "x", "y", "id"])
        for name, x, y, i in rows:
            w.writerow([name, fmt(x), fmt(y), "" if i is None else int(i)])


def read_csv(path: Path) -> list[tuple]:
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            out.append((r["file"], float(r["x"]) if r["x"] else None, float(r["y"]) if r["y"] else None,
                        int(r["id"]) if r["id"] else None))
    return out


def check_dataset(ds: dict, out: Path) -> list[str]:
    problems = []
    folder = out / ds["dir"]
    csv_path = folder / "annotations.csv"
    if not csv_path.is_file():
        return [f"{csv_path}: missing"]
    have = read_csv(csv_path)
    want = [(n, x, y, i) for n, x, y, i in ds["rows"]]
    if len(have) != len(want):
        problems.append(f"{csv_path}: {len(have)} rows, expected {len(want)}")
    else:
        worst = 0.0
        for a, b in zip(have, want):
            if a[0] != b[0] or a[3] != b[3]:
                problems.append(f"{csv_path}: row {a} vs expected file/id {b[0]}/{b[3]}")
                break
            if b[1] is not None:
                worst = max(worst, abs(a[1] - b[1]), abs(a[2] - b[2]))
        if worst > TOL_PX:
            problems.append(f"{csv_path}: coordinates differ by up to {worst:.2e} px (> {TOL_PX} px)")
        print(f"  {ds['dir']}: {len(have)} points, max |difference| {worst:.1e} px")
    for name in ds["files"] + ds.get("extra_files", []):
        a, b = folder / name, ds["src"] / name
        if not a.is_file() or a.read_bytes() != b.read_bytes():
            problems.append(f"{a}: missing or not byte-identical to {b}")
    return problems


def derived_section(ds: dict) -> str:
    m = ds["meta"]; ref = m["reference"]
    n_img = len(ds["files"]); n_pts = len(ds["rows"])
    lines = ["", "---", "", f"## Derived in markerbench: `{m['name']}` (markerbench/data/real/{ds['dir']}/)", "",
             f"{m['description']}.", "",
             f"- **Files copied** (unchanged bytes): {', '.join(ds['files'] + ds.get('extra_files', []))}.",
             f"- **annotations.csv**: {n_pts} points over {n_img} images, `file,x,y,id`, OpenCV pixel-centre "
             "convention ((0,0) = centre of the top-left pixel), 6 decimals.",
             f"- **Reference method:** {ref['method']}",
             f"- **Seeded by:** {ref['seeded_by']}.",
             f"- **Residual:** {ref['fit_residual_px']} px overall. {ref['residual_definition']}.",
             f"- **Bias:** {ref['bias_note']}"]
    if "completeness_note" in ref:
        lines.append(f"- **Completeness:** {ref['completeness_note']}")
    if ds.get("corrections"):
        lines.append(f"- **Notes on the upstream text above:** {ds['corrections']}")
    if "gold_integer_corners" in ref:
        lines.append(f"- **Gold corners:** {ref['gold_integer_corners']}")
    lines += ["- Per-image residuals and comparisons with the upstream references and with OpenCV's detectors are "
              "in `dataset.json` (`reference.per_image_residual_px`, `reference.comparisons`).",
              f"- **Licence of this folder:** {m['licence']}.",
              "- Regenerate with `python benchmarks/derive_real_references.py` (verify with `--check`; OpenCV "
              f"{cv2.__version__}, numpy {np.__version__}).", ""]
    return "\n".join(lines)


#: dataset.json keys that say how to run the dataset, not how its reference was made.
RUN_SETTINGS = ("dataset_options", "detector_options")


def write_dataset(ds: dict, out: Path) -> None:
    folder = out / ds["dir"]
    folder.mkdir(parents=True, exist_ok=True)
    for name in ds["files"] + ds.get("extra_files", []):
        shutil.copyfile(ds["src"] / name, folder / name)
    write_csv(folder / "annotations.csv", ds["rows"])
    meta = dict(ds["meta"])
    old = folder / "dataset.json"
    if old.is_file():  # run settings (dataset_options, detector_options) are kept as edited by hand
        previous = json.loads(old.read_text(encoding="utf-8"))
        meta.update({k: previous[k] for k in RUN_SETTINGS if k in previous})
    (folder / "dataset.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    upstream = ds["upstream_source"].read_text(encoding="utf-8").rstrip("\n")
    (folder / "SOURCE.md").write_text(upstream + "\n" + derived_section(ds), encoding="utf-8")


def write_readme(dsets: list[dict], out: Path) -> None:
    lines = ["# Real datasets", "",
             "Real photos with reference points, in markerbench's folder-dataset format (`annotations.csv` "
             "`file,x,y,id`, `dataset.json`, `SOURCE.md` with attribution and licence). Every dataset here is "
             "registered by name (`--dataset real-chessboard`). Coordinates: OpenCV's, (0,0) = centre of the "
             "top-left pixel. None of these references is independent ground truth: each comes from a detector "
             "plus a fit, a photometric model fit, another library's detector, or a manual label; read the "
             "residual column as the reference's own uncertainty scale and each dataset.json's `bias_note` "
             "before comparing detectors at that level.", "",
             "Regenerate or verify: `python benchmarks/derive_real_references.py [SRC] [--check]` "
             "(SRC defaults to /work/shared/datasets/real). Sources that may not be copied (GPL, LGPL, no "
             "licence) are listed in EXTENDED.md.", "",
             "| name | images | points | reference method | residual (px): overall / worst image | licence |",
             "|---|---|---|---|---|---|"]
    total = 0
    for ds in dsets:
        m = ds["meta"]; ref = m["reference"]
        size = sum((out / ds["dir"] / f).stat().st_size for f in ds["files"])
        total += size
        worst = ref.get("worst_image") or {}
        wtxt = ", ".join(f"{v} ({k})" for k, v in worst.items()) if worst else "-"
        short = {"real-chessboard": "SB + cornerSubPix, calibrateCamera per camera, reprojected layout",
                 "real-charuco": "CharucoDetector, calibrateCamera over the 5 views, reprojected layout",
                 "real-aruco": "per-marker photometric model fit (seeded by cv2.aruco)",
                 "real-aruco-gridboard": "per-marker photometric model fit (seeded by cv2.aruco)",
                 "real-apriltag": "AprilTag 3 corners (-0.5 px, OpenCV order)",
                 "real-quadrant": "manual centres (QuadLoco), -0.5 px"}[m["name"]]
        lines.append(f"| `{m['name']}` | {len(ds['files'])} | {len(ds['rows'])} | {short} | "
                     f"{ref['fit_residual_px']} / {wtxt} | {m['licence'].split(';')[0] if m['name'] != 'real-apriltag' else 'images CC BY-SA 2.0, corners BSD-2-Clause'} |")
    lines += ["", f"Images total: {sum(len(d['files']) for d in dsets)}, "
                  f"{sum(len(d['rows']) for d in dsets)} points, {total / 1e6:.2f} MB.", "",
              "Residual meanings differ by method (each dataset.json's `reference.residual_definition`): "
              "model-fit residual of the seeding detector (chessboard, charuco); RMS difference to an "
              "independent measurement (aruco: the ChArUco X-corner model, or a GridBoard homography; apriltag: "
              "a photometric fit); the manual labels' stated uncertainty (quadrant).", "",
              "Using them: the folder loader splits images by a hash of the file name (a third tune, two thirds "
              "test), so the small sets (real-aruco, real-aruco-gridboard, real-apriltag, and any of them "
              "whose tune or test split comes out empty) need `-D tune_on_test=true`. Detectors must be told the "
              "target (each dataset.json's `target`): real-charuco `-O charuco.squares_x=5 -O "
              "charuco.squares_y=7 -O charuco.marker_length=0.02`; real-apriltag `-O "
              "aruco-apriltag.dictionary=DICT_APRILTAG_36h11` (likewise other aruco-* detectors); "
              "real-aruco-gridboard needs its custom dictionary (tutorial_dict.yml), which the built-in "
              "aruco-* detectors (predefined dictionaries only) cannot use. In real-apriltag every tag is id 0, "
              "so ids repeat within an image.", ""]
    (out / "README.md").write_text("\n".join(lines), encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", nargs="?", default=str(DEFAULT_SRC), help="upstream real-data folder")
    ap.add_argument("--out", default=str(ROOT / "markerbench" / "data" / "real"), help="where the datasets live")
    ap.add_argument("--check", action="store_true", help="verify the committed CSVs and images; write nothing")
    args = ap.parse_args(argv)
    src, out = Path(args.src), Path(args.out)
    t0 = time.time()
    dsets = []
    for derive in DERIVERS:
        ds = derive(src)
        dsets.append(ds)
        print(f"{ds['meta']['name']}: {len(ds['files'])} images, {len(ds['rows'])} points, "
              f"residual {ds['meta']['reference']['fit_residual_px']} px  ({time.time() - t0:.1f} s)")
    if args.check:
        problems = [p for ds in dsets for p in check_dataset(ds, out)]
        for p in problems:
            print("FAIL:", p)
        print("check:", "FAILED" if problems else f"OK (within {TOL_PX} px)")
        return 1 if problems else 0
    out.mkdir(parents=True, exist_ok=True)
    for ds in dsets:
        write_dataset(ds, out)
    write_readme(dsets, out)
    print(f"wrote {len(dsets)} datasets under {out} in {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
