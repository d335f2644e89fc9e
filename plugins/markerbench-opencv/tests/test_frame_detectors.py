"""Frame-mode detectors: ArUco (four refinements), ChArUco, Shi-Tomasi / Harris + cornerSubPix.

Scenes are rendered at exactly known sub-pixel poses (markerbench_opencv._scene: the board
image warped at 8x and box-filtered down, pixel-centre convention), so the bounds below
would catch a half-pixel convention error. The default-option contract runs in
test_contract.py; the contract classes here use other options.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import markerbench
import markerbench_opencv
from markerbench import UsageError
from markerbench.testing import DetectorContract
from markerbench_opencv._scene import render_board, render_warped
from markerbench_opencv.aruco import (Aruco, ArucoApriltag, ArucoContour, ArucoSubpix, dictionary_name,
                                      shift_edges)
from markerbench_opencv.charuco import Charuco
from markerbench_opencv.frame_subpix import HarrisSubpix, ShiTomasiSubpix, merge_close

A = cv2.aruco
FRAME = {"aruco", "aruco-subpix", "aruco-contour", "aruco-apriltag", "charuco", "shi-tomasi-subpix",
         "harris-subpix"}
CLASSES = {c.name: c for c in markerbench_opencv.register_detectors()}


# --- the contract, with non-default options (contract_scene follows them) -------------------------

class TestArucoSubpix4x4Contract(DetectorContract):
    detector_name = "aruco-subpix"
    detector_options = {"dictionary": "DICT_4X4_50"}


class TestArucoApriltag36h11Contract(DetectorContract):
    detector_name = "aruco-apriltag"
    detector_options = {"dictionary": "DICT_APRILTAG_36h11"}


class TestCharucoOtherBoardContract(DetectorContract):
    detector_name = "charuco"
    detector_options = {"squares_x": 5, "squares_y": 4, "marker_length": 0.028, "dictionary": "DICT_5X5_100",
                        "legacy_pattern": True}


class TestHarrisSubpixContract(DetectorContract):
    detector_name = "harris-subpix"
    detector_options = {"max_corners": 50, "score_radius": 4}


def test_registered_frame_only_with_declared_options():
    assert FRAME <= set(CLASSES)
    for name in FRAME:
        cls = CLASSES[name]
        assert issubclass(cls, markerbench.Detector) and cls.modes == frozenset({"frame"}) and cls.description
        assert not cls.oracle
        for key, opt in cls.options.items():
            assert isinstance(opt, markerbench.Option), key
            assert opt.search or "Not searched" in opt.help, f"{name}.{key} has no search values"
            opt.coerce(name, key, opt.default)


# --- ArUco ----------------------------------------------------------------------------------------

GRID_QUADS = [np.array([[40.3, 35.2], [281.6, 41.7], [286.1, 204.4], [34.8, 199.9]]),
              np.array([[52.7, 20.1], [270.2, 33.6], [262.9, 221.3], [44.4, 208.6]]),
              # rotated 90 degrees: the board's top-left lands at the image's top-right
              np.array([[250.6, 18.3], [255.2, 221.7], [100.1, 218.8], [94.5, 22.2]])]


@pytest.fixture(scope="module")
def grid_scenes():
    board = A.GridBoard((4, 3), 0.04, 0.01, A.getPredefinedDictionary(A.DICT_6X6_250))
    return [render_board(board, q, (240, 320), px_per_unit=3200) for q in GRID_QUADS]


#: RMS corner error measured on these scenes (max in brackets): none 0.50 (0.97), subpix 0.24
#: (0.32), contour 0.32 (0.81), apriltag 0.30 (0.76) px; scripts/aruco_convention.py gives about
#: the same on random poses. A half-pixel convention error adds 0.71 px (and fails the bias bound).
ARUCO_RMS = {Aruco: 0.65, ArucoSubpix: 0.3, ArucoContour: 0.42, ArucoApriltag: 0.38}


@pytest.mark.parametrize("cls", list(ARUCO_RMS), ids=lambda c: c.name)
def test_aruco_corner_ids_and_accuracy(cls, grid_scenes):
    det = cls()
    errs = []
    for sc in grid_scenes:
        got = det.detect(sc.image)
        truth = sc.marker_corners.reshape(-1, 2)
        true_ids = (sc.marker_ids[:, None] * 4 + np.arange(4)).reshape(-1)
        assert got.ids is not None and sorted(got.ids.tolist()) == sorted(true_ids.tolist())
        assert np.all((got.score > 0.5) & (got.score <= 1.0))  # the marker confidence
        lut = dict(zip(true_ids.tolist(), truth))
        errs.append(got.xy - np.array([lut[i] for i in got.ids.tolist()]))
    e = np.concatenate(errs)
    bias = e.mean(axis=0)
    rms = float(np.sqrt((e ** 2).sum(axis=1).mean()))
    assert np.abs(bias).max() < 0.12, f"{cls.name}: mean offset {bias} (a convention error gives 0.5)"
    assert rms < ARUCO_RMS[cls], f"{cls.name}: rms {rms:.3f} px"


def test_raw_apriltag_refinement_is_half_a_pixel_off(grid_scenes):
    """Why aruco-apriltag subtracts 0.5: raw CORNER_REFINE_APRILTAG corners are +0.5 px in x and y."""
    params = A.DetectorParameters()
    params.cornerRefinementMethod = A.CORNER_REFINE_APRILTAG
    raw = A.ArucoDetector(A.getPredefinedDictionary(A.DICT_6X6_250), params)
    sc = grid_scenes[0]
    corners, ids, _ = raw.detectMarkers(sc.image)
    order = np.argsort(ids.ravel())
    e = np.asarray(corners, np.float64).reshape(-1, 4, 2)[order] - sc.marker_corners[np.sort(ids.ravel())]
    assert np.allclose(e.reshape(-1, 2).mean(axis=0), 0.5, atol=0.1)


def test_edge_shift_moves_edges_outwards():
    square = np.array([[[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]]])
    np.testing.assert_allclose(shift_edges(square, 0.5), [[[9.5, 9.5], [20.5, 9.5], [20.5, 20.5], [9.5, 20.5]]])
    np.testing.assert_allclose(shift_edges(square[:, ::-1], 0.5), shift_edges(square, 0.5)[:, ::-1])  # either winding
    assert shift_edges(square, 0.0) is square
    assert np.allclose(ArucoContour(edge_shift=0).detect(np.zeros((40, 40), np.uint8)).xy.shape, (0, 2))


def test_dictionary_names():
    assert dictionary_name("DICT_APRILTAG_36h11") == "DICT_APRILTAG_36H11"
    assert dictionary_name(" 4x4_50 ") == "DICT_4X4_50"
    assert Aruco(dictionary="dict_apriltag_16h5").config["dictionary"] == "DICT_APRILTAG_16H5"
    for bad in ("DICT_9X9_50", "apriltag"):
        with pytest.raises(UsageError):
            Aruco(dictionary=bad)
    with pytest.raises(UsageError):
        Charuco(marker_length=0.05)  # larger than the square


def test_aruco_wrong_dictionary_finds_nothing(grid_scenes):
    assert len(Aruco(dictionary="DICT_4X4_50").detect(grid_scenes[0].image)) == 0


# --- ChArUco --------------------------------------------------------------------------------------

@pytest.mark.parametrize("quad", [np.array([[30.4, 28.9], [291.2, 24.6], [295.7, 214.3], [24.1, 209.8]]),
                                  np.array([[60.2, 40.7], [250.9, 52.3], [244.6, 190.1], [55.5, 180.35]])])
def test_charuco_ids_and_positions(quad):
    det = Charuco()
    sc = render_board(det.make_board(det.config), quad, (240, 320), px_per_unit=3200)
    got = det.detect(sc.image)
    assert got.ids.tolist() == list(range(24))  # every inner corner of the 7x5 board, in id order
    err = np.hypot(*(got.xy - sc.chessboard_corners[got.ids]).T)
    # measured: max 0.11 px on both poses, mean offset <= 0.02 px
    assert err.max() < 0.25 and np.abs((got.xy - sc.chessboard_corners).mean(axis=0)).max() < 0.05
    assert np.all(got.score > 0)  # X-corner symmetry evidence


def test_charuco_legacy_pattern_must_match():
    """An even number of rows: the pre-4.6 layout differs; the legacy_pattern option selects it."""
    quad = np.array([[30.4, 28.9], [291.2, 24.6], [295.7, 214.3], [24.1, 209.8]])
    legacy = Charuco(squares_y=6, legacy_pattern=True)
    sc = render_board(legacy.make_board(legacy.config), quad, (240, 320), px_per_unit=3200)
    assert len(legacy.detect(sc.image)) == 6 * 5
    assert len(Charuco(squares_y=6).detect(sc.image)) == 0


# --- Shi-Tomasi / Harris + cornerSubPix over the whole frame --------------------------------------

def chessboard(squares=(9, 7), px=16):
    """A chessboard image, ``px`` px per square, and its inner corners in its pixel-centre coordinates."""
    cols, rows = squares
    yy, xx = np.mgrid[0 : rows * px, 0 : cols * px]
    img = np.where(((yy // px) + (xx // px)) % 2 == 0, 40.0, 215.0)
    gy, gx = np.mgrid[1:rows, 1:cols]
    return img, np.c_[gx.ravel(), gy.ravel()] * px - 0.5  # square edges fall between pixels


@pytest.mark.parametrize("cls", [ShiTomasiSubpix, HarrisSubpix], ids=lambda c: c.name)
def test_frame_subpix_finds_chessboard_x_corners(cls):
    src, corners = chessboard()
    h = np.array([[1.62, 0.21, 21.3], [-0.15, 1.58, 17.8], [2e-4, -1e-4, 1.0]])  # src -> frame, perspective
    img = render_warped(src, h, (240, 320), ss=8, fill=128.0)
    truth = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), h).reshape(-1, 2)
    got = cls().detect(img)
    top = got.xy[: len(truth)]  # best scores first: the 48 X-corners must outrank every other candidate
    d = np.hypot(*(top[:, None, :] - truth[None]).transpose(2, 0, 1))
    nearest = d.min(axis=1)
    # measured: max 0.047 px; the 48th score 67.9, the best non-X-corner -6.2 (board edge T-junctions)
    assert nearest.max() < 0.1, f"{cls.name}: a top-{len(truth)} candidate is {nearest.max():.3f} px off"
    assert len(set(d.argmin(axis=1).tolist())) == len(truth)  # each X-corner once
    assert np.abs((top - truth[d.argmin(axis=1)]).mean(axis=0)).max() < 0.05


def test_merge_close_keeps_the_best_of_a_cluster():
    xy = np.array([[10.0, 10.0], [10.4, 10.0], [30.0, 30.0], [10.0, 10.9]])
    score = np.array([1.0, 3.0, 2.0, 0.5])
    assert merge_close(xy, score, 1.0).tolist() == [1, 2]
    assert merge_close(xy, score, 0.0).tolist() == [1, 2, 0, 3]


def test_frame_subpix_score_choices():
    src, _ = chessboard()
    img = render_warped(src, np.array([[1.5, 0, 20.2], [0, 1.5, 15.7], [0, 0, 1.0]]), (200, 260))
    for score in ("symmetry", "min-eig", "response"):
        got = ShiTomasiSubpix(score=score).detect(img)
        assert len(got) >= 48 and np.all(np.isfinite(got.score)) and np.all(np.diff(got.score) <= 0)


def test_dictionary_file_loads_a_custom_dictionary(tmp_path):
    """An OpenCV YAML dictionary (opencv_contrib's tutorial_dict.yml format) decodes its markers."""
    from markerbench_opencv.aruco import load_dictionary_file

    ref = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    bits = [cv2.aruco.Dictionary.getBitsFromByteList(ref.bytesList[i : i + 1], 4) for i in range(3)]
    lines = ["%YAML:1.0", "nmarkers: 3", "markersize: 4"]
    lines += [f'marker_{i}: "{"".join(str(int(b)) for b in m.ravel())}"' for i, m in enumerate(bits)]
    path = tmp_path / "dict.yml"
    path.write_text("\n".join(lines) + "\n")
    d = load_dictionary_file(str(path))
    img = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(d, 2, 120), 40, 40, 40, 40, cv2.BORDER_CONSTANT,
                             value=255)
    det = markerbench.get_detector("aruco-contour", dictionary_file=str(path))
    out = det.detect(img)
    assert sorted(out.ids.tolist()) == [8, 9, 10, 11]  # marker 2, corners 0..3
    (tmp_path / "bad.yml").write_text("%YAML:1.0\nnmarkers: 1\nmarkersize: 4\nmarker_0: \"0101\"\n")
    with pytest.raises(markerbench.errors.UsageError, match="marker_0 must be 16"):
        load_dictionary_file(str(tmp_path / "bad.yml"))
