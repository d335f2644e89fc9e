"""markerbench.toolkit.saddle_refine: the saddle-point refiner plugin authors can put after any seed."""

import cv2
import numpy as np
import pytest

import markerbench
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch
from markerbench.testing.checks import FRAME_CENTRES, frame_scene
from markerbench.toolkit import SaddleResult, gaussian_smooth, saddle_refine, saddle_refine_points

#: The eight directions a seed is put 1 px off the true centre in.
DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])


def _markers(n: int, seed: int = 0, lo: float = 8.0, hi: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """(n, 24, 24) uint8 Secchi disks of synthetic-easy's shapes and grey levels, centres in [lo, hi]^2."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(lo, hi, n), rng.uniform(lo, hi, n)
    dark = rng.uniform(1, 90, n)
    p = MarkerParams(x=x, y=y, sx=rng.uniform(8, 30, n), sy=rng.uniform(8, 30, n), r1=rng.uniform(0, np.pi, n),
                     r2=rng.uniform(0, np.pi, n), dark=dark, bright=dark + rng.uniform(60, 165, n),
                     background=dark + rng.uniform(0, 60, n))
    return np.clip(np.rint(render_batch(p)), 0, 255).astype(np.uint8), np.c_[x, y]


def _quadratic(shape, x0, y0, a, b, c, g=100.0):
    """A float64 image that IS the quadratic a u^2 + b u v + c v^2 + g, u = x - x0, v = y - y0."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    u, v = xx - x0, yy - y0
    return a * u * u + b * u * v + c * v * v + g


def test_rendered_markers_converge_from_a_seed_1px_off():
    """Tolerance: uint8 rounding and bilinear sampling of the pixel-integrated disk leave the fixed point
    ~0.01 px from the centre (rms 0.008 px per axis here, 0.0107 px on the synthetic-easy tune split;
    worst of 400 here 0.024 px). So 0.05 px at worst and 0.015 px rms: a half-pixel convention slip
    (0.5 px), a refiner that stalls at the seed (1 px) or converges only part way fails by far."""
    images, truth = _markers(400)
    results = []
    for d in DIRECTIONS:
        r = saddle_refine(images, truth + d)
        assert r.ok.all()
        err = r.xy - truth
        assert np.abs(err).max() < 0.05
        assert np.sqrt((err ** 2).mean()) < 0.015
        results.append(r.xy)
    # one fixed point whatever side the seed starts from (the stopping tolerance is 1e-3 px)
    assert np.ptp(np.stack(results), axis=0).max() < 0.01


def test_the_dataset_api_markers_converge_too():
    """synthetic-easy's own samples (tune split; the truth is in the chunk, never given to the refiner),
    centres down to 3.5 px from the border, where the window overhangs: rmse_axis 0.0107 px on 1,000
    tune positives from seeds 1 px off, so 0.02 px bounds it with room for the sample."""
    chunk = next(markerbench.get_dataset("synthetic-easy").iter_chunks("tune", 400))
    keep = [i for i, p in enumerate(chunk.points) if len(p)]
    truth = np.array([chunk.points[i][0] for i in keep])
    seeds = truth + DIRECTIONS[np.arange(len(keep)) % 8]
    r = saddle_refine(chunk.images[keep], seeds)
    assert r.ok.mean() > 0.99
    assert np.sqrt(((r.xy - truth) ** 2).mean()) < 0.02


def test_the_pixel_centre_convention():
    """A marker centred between the four middle pixels of a 24x24 patch is at (11.5, 11.5)."""
    p = MarkerParams(x=[11.5], y=[11.5], sx=[9.0], sy=[9.0], r1=[0.3], r2=[0.0], dark=[40.0], bright=[210.0],
                     background=[125.0])
    image = np.clip(np.rint(render_batch(p)), 0, 255).astype(np.uint8)
    r = saddle_refine(image, [[12.3, 10.9]])
    assert r.ok[0] and np.abs(r.xy[0] - 11.5).max() < 0.01


@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_an_exact_quadratic_saddle_is_recovered_to_1e9(sigma):
    """Bilinear sampling shifts a quadratic by a constant only, a symmetric Gaussian blur likewise
    (inside the border): the stationary point of the fit is the saddle, exactly."""
    cases = [(19.37, 20.81, 3.0, 5.0, -2.0), (18.02, 21.55, -1.0, 0.5, 2.0), (20.5, 19.25, 0.0, 4.0, 0.0)]
    for x0, y0, a, b, c in cases:
        assert 4 * a * c - b * b < 0
        img = _quadratic((40, 40), x0, y0, a, b, c)
        seeds = np.array([[x0, y0]]) + np.r_[DIRECTIONS * 0.9, [[0.0, 0.0]]]
        r = saddle_refine_points(img, seeds, sigma=sigma, tol=1e-12, iterations=20)
        assert r.ok.all()
        assert np.abs(r.xy - [x0, y0]).max() < 1e-9
        assert r.residual.max() < 1e-6  # the window is the quadratic itself
        assert r.strength == pytest.approx(np.sqrt(b * b - 4 * a * c), rel=1e-9)  # sqrt(-det H)


def test_a_blob_and_a_flat_image_are_not_saddles():
    """det H > 0 (a bright blob, a dark dimple) and det H = 0 (flat): not ok, the seed not moved."""
    yy, xx = np.mgrid[0:32, 0:32].astype(np.float64)
    blob = 200.0 * np.exp(-((xx - 15.3) ** 2 + (yy - 16.1) ** 2) / (2 * 4.0 ** 2))
    bowl = _quadratic((32, 32), 15.3, 16.1, 1.0, 0.5, 2.0)
    flat = np.full((32, 32), 77, np.uint8)
    seeds = np.array([[15.9, 15.6], [14.8, 16.7]])
    for img in (blob, bowl, flat):
        r = saddle_refine_points(img, seeds)
        assert not r.ok.any()
        assert np.array_equal(r.xy, seeds)
        assert np.all(r.strength == 0.0)
    # the same bowl turned into a saddle (c < 0) is found
    assert saddle_refine_points(_quadratic((32, 32), 15.3, 16.1, 1.0, 0.5, -2.0), seeds).ok.all()


def test_batch_equals_single():
    images, truth = _markers(300, seed=1, lo=4.0, hi=19.0)
    seeds = truth + np.random.default_rng(2).uniform(-1, 1, truth.shape)
    images[::10] = np.random.default_rng(3).integers(0, 256, images[::10].shape, dtype=np.uint8)  # noise too
    together = saddle_refine(images, seeds)
    for i in range(0, 300, 7):
        alone = saddle_refine(images[i : i + 1], seeds[i : i + 1])
        assert alone.ok[0] == together.ok[i]
        assert np.allclose(alone.xy[0], together.xy[i], atol=1e-9, rtol=0)
        assert np.allclose(alone.strength[0], together.strength[i], atol=1e-9, rtol=1e-9)
    # a seed's image index: the same images in another order, several seeds each
    order = np.random.default_rng(4).permutation(300)
    index = np.r_[order, order]
    mixed = saddle_refine(images, np.r_[seeds[order], seeds[order]], image_index=index)
    assert np.allclose(mixed.xy, np.r_[together.xy[order], together.xy[order]], atol=1e-9, rtol=0)
    assert np.array_equal(mixed.ok, np.r_[together.ok[order], together.ok[order]])


def test_ten_thousand_seeds_in_one_call_equal_each_seed_refined_alone():
    """The vectorised path is checked by its result, not by timing: 10,000 seeds in one frame (six
    markers, seeds scattered up to 1.5 px around them and anywhere in the frame) give, seed for seed,
    what a call with that seed alone gives."""
    frame = frame_scene()
    rng = np.random.default_rng(5)
    near = FRAME_CENTRES[rng.integers(0, len(FRAME_CENTRES), 6000)] + rng.uniform(-1.5, 1.5, (6000, 2))
    anywhere = rng.uniform(-0.5, [frame.shape[1] - 0.5, frame.shape[0] - 0.5], (4000, 2))
    seeds = np.r_[near, anywhere]
    all_at_once = saddle_refine_points(frame, seeds)
    assert isinstance(all_at_once, SaddleResult) and all_at_once.xy.shape == (10000, 2)
    near_ok = all_at_once.ok[:6000]
    assert near_ok.mean() > 0.99  # the markers' basins
    found = np.abs(all_at_once.xy[:6000, None] - FRAME_CENTRES[None]).max(axis=2).min(axis=1)
    assert found[near_ok].max() < 0.05  # each converged seed is on a centre (worst seen: 0.015 px)
    subset = rng.choice(10000, 60, replace=False)
    for i in subset:
        one = saddle_refine_points(frame, seeds[i : i + 1])
        assert one.ok[0] == all_at_once.ok[i]
        assert np.allclose(one.xy[0], all_at_once.xy[i], atol=1e-9, rtol=0)
        assert np.allclose(one.residual[0], all_at_once.residual[i], atol=1e-9, rtol=1e-9)


def test_seeds_off_the_image_not_finite_or_going_too_far_stay_put():
    images, truth = _markers(3)
    seeds = np.array([[30.0, 11.0], [np.nan, 5.0], truth[2] + [1.0, 0.0]])
    r = saddle_refine(images, seeds, max_shift=0.5)
    assert not r.ok.any()
    assert np.array_equal(r.xy[:2], seeds[:2], equal_nan=True)
    assert np.hypot(*(r.xy[2] - seeds[2])) <= 0.5  # stopped before going farther than max_shift
    assert saddle_refine(images, seeds).ok[2]  # without the limit it reaches the centre
    empty = saddle_refine(np.zeros((0, 24, 24), np.uint8), np.zeros((0, 2)))
    assert empty.xy.shape == (0, 2) and empty.ok.shape == (0,)


def test_the_layout_is_checked():
    images, truth = _markers(2)
    with pytest.raises(ValueError, match="image_index"):
        saddle_refine(images, truth[:1])
    with pytest.raises(ValueError, match="outside"):
        saddle_refine(images, truth, image_index=[0, 2])
    with pytest.raises(ValueError, match="half_window"):
        saddle_refine(images, truth, half_window=0)
    with pytest.raises(ValueError, match="2-D"):
        saddle_refine_points(images, truth)


def test_the_input_is_not_modified():
    images, truth = _markers(4)
    seeds = truth + 0.5
    before, seeds_before = images.copy(), seeds.copy()
    saddle_refine(images, seeds)
    gaussian_smooth(images, 1.0)
    assert np.array_equal(images, before) and np.array_equal(seeds, seeds_before)


def test_gaussian_smooth_is_opencvs_replicate_blur_per_image():
    stack = np.random.default_rng(6).integers(0, 256, (300, 13, 17), dtype=np.uint8)  # > one 128-image group
    out = gaussian_smooth(stack, 1.2)
    assert out.shape == stack.shape and out.dtype == np.float32
    for i in (0, 127, 128, 299):
        want = cv2.GaussianBlur(stack[i].astype(np.float32), (9, 9), 1.2, borderType=cv2.BORDER_REPLICATE)
        assert np.abs(out[i] - want).max() < 1e-3
    assert np.array_equal(gaussian_smooth(stack, 0.0), stack.astype(np.float32))
    assert gaussian_smooth(stack[0].astype(np.float64), 1.0).dtype == np.float64
