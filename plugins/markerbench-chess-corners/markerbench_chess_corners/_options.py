"""The declared options: the ones every detector shares and each refiner's own.

Defaults are chess-corners 1.6's own (``DetectorConfig.chess()`` and the refiner configs'
defaults) unless the help says otherwise; the padding options are this plugin's.
"""

from __future__ import annotations

from markerbench import Option

#: Ring radius in px of each ChESS sampling ring (the library's CANONICAL / BROAD rings).
RING_RADIUS = {"canonical": 5, "broad": 10}
PAD_MODES = ("edge", "reflect", "symmetric")


def common_options() -> dict[str, Option]:
    """Options of the ChESS response, peak selection, scale handling and border padding."""
    return {
        "threshold": Option(
            30.0, "absolute floor on the raw ChESS response: weaker peaks are not candidates (library "
            "default 30; the runner picks its own score threshold above it)",
            type=float, low=0.0, high=1e6, search=[0.0, 10.0, 30.0, 60.0]),
        "ring": Option(
            "canonical", "ChESS sampling ring: canonical (radius 5, the paper's) or broad (radius 10, for "
            "large or blurred corners)",
            type=str, choices=tuple(RING_RADIUS), search=list(RING_RADIUS)),
        "nms_radius": Option(
            2, "half-size of the non-maximum-suppression window on the response, px (library default 2)",
            type=int, low=0, high=16, search=[1, 2, 3, 4]),
        "min_cluster_size": Option(
            2, "a peak needs at least this many positive responses in its NMS window (library default 2)",
            type=int, low=0, high=1000, search=[1, 2, 3, 4]),
        "merge_radius": Option(
            3.0, "refined corners closer than this, px, are merged into one (library default 3)",
            type=float, low=0.0, high=100.0, search=[1.5, 3.0, 5.0]),
        "pyramid_levels": Option(
            1, "pyramid levels of the coarse-to-fine search; 1 = single scale (library default; "
            "DetectorConfig.chess_multiscale() uses 3); levels below pyramid_min_size are not built, so "
            "24x24 patches are always single scale",
            type=int, low=1, high=8, search=[1, 2, 3]),
        "pyramid_min_size": Option(
            128, "smallest image side a pyramid level may have, px (library default 128)",
            type=int, low=8, high=4096, search=[64, 128]),
        "pyramid_refinement_radius": Option(
            3, "search radius at each finer pyramid level, px of that level (library default 3)",
            type=int, low=1, high=32, search=[2, 3, 4]),
        "upscale": Option(
            1, "integer upscaling of the input before detection (1 = off, the library default; 2, 3, 4)",
            type=int, choices=(1, 2, 3, 4), search=[1, 2]),
        "pad": Option(
            -1, "border padding added around the image before detection, px; -1 = just enough for a peak "
            "on any pixel (ring radius + NMS radius + refiner margin, e.g. 9 for the canonical ring with "
            "the centre-of-mass refiner); 0 = none: the library then finds nothing within that margin of "
            "the border",
            type=int, low=-1, high=256, search=[-1, 0, 4, 12]),
        "pad_mode": Option(
            "edge", "how the padding is filled (numpy.pad mode): edge = repeat the border pixel, reflect = "
            "mirror without repeating it, symmetric = mirror repeating it",
            type=str, choices=PAD_MODES, search=list(PAD_MODES)),
    }


def center_of_mass_options() -> dict[str, Option]:
    """CenterOfMassConfig: a weighted centroid of the ChESS response around the peak."""
    return {
        "refiner_radius": Option(
            2, "half-size of the response window the centroid is taken over, px (library default 2: 5x5)",
            type=int, low=1, high=8, search=[1, 2, 3]),
    }


def forstner_options() -> dict[str, Option]:
    """ForstnerConfig: the gradient structure-tensor point on the image patch."""
    return {
        "refiner_radius": Option(
            2, "half-size of the image patch, px (library default 2; the patch needs 1 px more for gradients)",
            type=int, low=1, high=8, search=[1, 2, 3, 4]),
        "min_trace": Option(
            25.0, "corners whose structure-tensor trace is below this are rejected (library default 25)",
            type=float, low=0.0, high=1e9, search=[0.0, 10.0, 25.0]),
        "min_det": Option(
            0.001, "corners whose structure-tensor determinant is below this are rejected (library default 1e-3)",
            type=float, low=0.0, high=1e9, search=[0.0, 0.001]),
        "max_condition_number": Option(
            50.0, "corners whose structure tensor is worse conditioned than this are rejected (library default 50)",
            type=float, low=1.0, high=1e9, search=[20.0, 50.0, 200.0]),
        "max_offset": Option(
            1.5, "refinements that moved farther than this from the peak, px, are rejected (library default 1.5)",
            type=float, low=0.0, high=100.0, search=[1.0, 1.5, 2.5]),
    }


def saddle_point_options() -> dict[str, Option]:
    """SaddlePointConfig: a quadratic surface fitted to the image patch, refitted where it lands."""
    return {
        "refiner_radius": Option(
            2, "half-size of the image patch the quadratic is fitted to, px (library default 2: 5x5)",
            type=int, low=1, high=8, search=[1, 2, 3, 4]),
        "det_margin": Option(
            0.001, "the fitted Hessian's determinant must be below -det_margin (a saddle), else the corner is "
            "rejected (library default 1e-3)",
            type=float, low=0.0, high=1e6, search=[0.0, 0.001, 0.01]),
        "max_offset": Option(
            1.5, "refinements that moved farther than this from the peak, px, are rejected (library default 1.5)",
            type=float, low=0.0, high=100.0, search=[1.0, 1.5, 2.5]),
        "min_abs_det": Option(
            1e-4, "corners whose fitted Hessian has |det| below this are rejected (library default 1e-4)",
            type=float, low=0.0, high=1e6, search=[0.0, 1e-4, 1e-3]),
    }
