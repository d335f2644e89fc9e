"""Positions against markers rendered at exactly known sub-pixel centres.

Markers come from markerbench's public renderer (``markerbench.testing.marker_images``:
clean Secchi disks, 16x16 supersampled, markerbench's convention), the chessboard from
this plugin's exact renderer (_scene.py). A half-pixel convention error would show as a
mean offset of 0.5 px in x and y; every bias bound below is 0.03 px.
"""

from __future__ import annotations

import numpy as np
import pytest

import markerbench
from markerbench.testing import marker_images
from markerbench_chess_corners._scene import contract_chessboard

GEOMETRIC = ["chess-corners", "chess-corners-forstner", "chess-corners-saddle-point"]
#: Max error on 64 clean markers at random positions (seed 11), measured: centre of mass
#: 0.31 px, Förstner 0.28, saddle point 0.037; bounds are those plus about 30 %.
MAX_ERR = {"chess-corners": 0.4, "chess-corners-forstner": 0.4, "chess-corners-saddle-point": 0.05}
MAX_BIAS = 0.03


def top_points(name: str, images: np.ndarray, **options) -> np.ndarray:
    """(B, 2) top candidate per image; NaN where there is none."""
    det = markerbench.get_detector(name, **options)
    return np.array([d.top().xy[0] if len(d) else (np.nan, np.nan) for d in det.detect_batch(images)])


def random_centres(n: int, lo: float, hi: float, seed: int) -> np.ndarray:
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, 2))


@pytest.mark.parametrize("name", GEOMETRIC)
def test_random_subpixel_centres(name):
    truth = random_centres(64, 8.0, 16.0, seed=11)
    err = top_points(name, marker_images(truth)) - truth
    dist = np.hypot(*err.T)
    assert np.all(dist <= MAX_ERR[name]), f"{name}: max error {np.nanmax(dist):.3f} px"
    assert np.all(np.abs(err.mean(axis=0)) < MAX_BIAS), f"{name}: mean offset {err.mean(axis=0)}"


def test_declared_tolerances_cover_the_measured_errors():
    for name, bound in MAX_ERR.items():
        assert type(markerbench.get_detector(name)).position_tolerance_px == bound


def test_marker_between_the_four_middle_pixels_is_at_11_5():
    """The brief's convention example, on the most accurate refiner."""
    xy = top_points("chess-corners-saddle-point", marker_images(np.array([[11.5, 11.5]])))[0]
    np.testing.assert_allclose(xy, [11.5, 11.5], atol=0.01)


@pytest.mark.parametrize("name", GEOMETRIC)
def test_mirroring_maps_x_to_w_minus_1_minus_x(name):
    """Only the pixel-centre convention turns a left-right mirror into x -> (W - 1) - x."""
    truth = random_centres(8, 9.0, 15.0, seed=3)
    images = marker_images(truth)
    a = top_points(name, images)
    b = top_points(name, images[:, :, ::-1].copy())
    # the refiners are not exactly mirror-symmetric: allow each side its own small error
    assert np.all(np.abs(a[:, 0] + b[:, 0] - 23.0) < 2 * MAX_ERR[name]), (a[:, 0] + b[:, 0])
    assert abs(np.mean(a[:, 0] + b[:, 0]) - 23.0) < 2 * MAX_BIAS


@pytest.mark.parametrize("name", GEOMETRIC)
def test_padding_finds_markers_near_the_border(name):
    """Centres 2-7.5 px from an edge: all found with the default padding, none without."""
    rng = np.random.default_rng(12)
    margin, along = 2.0 + 5.5 * rng.random(48), 6.0 + 12.0 * rng.random(48)
    near = np.where(np.arange(48) % 2 == 0, margin, 23.0 - margin)  # near the first or the last pixel
    truth = np.where((np.arange(48) // 2 % 2 == 0)[:, None], np.c_[near, along], np.c_[along, near])
    images = marker_images(truth)
    dist = np.hypot(*(top_points(name, images) - truth).T)
    assert np.all(dist <= MAX_ERR[name] + 0.1), f"{name}: max error {np.nanmax(dist):.3f} px near the border"
    unpadded = top_points(name, images, pad=0)
    assert np.isnan(unpadded).all(), "without padding the library finds nothing within 9 px of the border"


def test_ml_refiner_on_its_chessboard():
    image, corners = contract_chessboard()
    det = markerbench.get_detector("chess-corners-ml")
    got = det.detect(image)
    d = np.hypot(*(got.xy[:, None, :] - corners[None]).transpose(2, 0, 1))
    err = got.xy[d.argmin(axis=0)] - corners
    assert np.hypot(*err.T).max() < type(det).position_tolerance_px  # measured 0.34 px
    assert np.all(np.abs(err.mean(axis=0)) < 0.1)  # measured (-0.044, +0.066) px


def test_ml_refiner_is_biased_on_secchi_disks():
    """Why chess-corners-ml is contract-checked on a chessboard: on Secchi disks it is off."""
    truth = random_centres(64, 8.0, 16.0, seed=11)
    err = top_points("chess-corners-ml", marker_images(truth)) - truth
    assert np.nanmax(np.hypot(*err.T)) > 1.0  # measured 1.9 px on the kit's markers
