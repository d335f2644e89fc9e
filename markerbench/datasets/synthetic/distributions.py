"""Parameter distributions of the synthetic patch generators (24x24, one marker).

Both follow the authors' generator code (repository Gabrui/papers, folder
IEEE_Fast_CNN_Tracking: ``svg_gen`` for easy, ``generate_svg_medium`` for medium; see
shared/paper-notes.md). Their SVG puts integer coordinates on pixel EDGES; markerbench
puts them on pixel CENTRES (DESIGN.md), so every position here is the authors' minus 0.5.

Each sampler draws its fields in a fixed order from ``rng`` and returns the
``MarkerParams`` to render plus ``meta``: (n,) float64 columns, angles in degrees.
"""

from __future__ import annotations

import numpy as np

from markerbench.datasets.synthetic.geometry import MarkerParams

PATCH = (24, 24)
EDGE_TO_CENTRE = -0.5  # x_ours = x_authors - 0.5

# Easy (``svg_gen``). Their ``np.random.uniform(90)`` and ``uniform(180)`` pass the
# value as `low` with the default high=1, so they draw from (1, 90] and (1, 180]:
# those effective ranges are used here.
EASY = {
    "position": (4.0, 20.0),  # authors' edge convention, both axes
    "scale": (8.0, 30.0),  # semi-axes of the unit disc, px, independent
    "rotation_deg": (1.0, 180.0),  # r1 and r2
    "dark": (1.0, 90.0),
    "bright_minus_dark": (60.0, 165.0),
    "background_minus_dark": (0.0, 60.0),
}

# Medium (``generate_svg_medium``): a radius-20 disc, tinted colours, a light gradient.
MEDIUM = {
    "position": (5.0, 19.0),  # authors' edge convention (pad 5)
    "radius": 20.0,
    "scale_normal": (0.95, 0.25),  # per axis, clipped to scale_clip as the authors do
    "scale_clip": (0.2, 2.0),  # so semi-axes lie in [4, 40] px
    "rotation_deg": (-90.0, 90.0),
    "overall_brightness": (10.0, 200.0),
    "dark_multiplier_normal": (2.0, 1.0),  # dark = brightness * (tanh(N(2, 1)) + 1) / 2
    "bright_offset": 30.0,
    "background_multiplier_normal": (1.02, 0.05),  # background = dark brightness * N(1.02, 0.05)
    "red_rate_normal": (0.92, 0.15),  # gen_color: green = brightness, red and blue tinted
    "blue_rate_normal": (0.8, 0.15),
    "gradient_opacity": (0.0, 0.6),  # white overlay opacity at its strongest
    "gradient_angle_deg": (-90.0, 90.0),
}

GREY_WEIGHTS = (0.299, 0.587, 0.114)  # R, G, B


def sample_easy(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
    """Draw ``n`` easy markers: grey Secchi disks, uniform ranges of ``EASY``."""
    c = EASY
    x = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    y = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    sx = rng.uniform(*c["scale"], n)
    sy = rng.uniform(*c["scale"], n)
    r1 = rng.uniform(*c["rotation_deg"], n)
    r2 = rng.uniform(*c["rotation_deg"], n)
    dark = rng.uniform(*c["dark"], n)
    bright = dark + rng.uniform(*c["bright_minus_dark"], n)
    background = dark + rng.uniform(*c["background_minus_dark"], n)
    return _params_and_meta(x, y, sx, sy, r1, r2, dark, bright, background)


def sample_medium(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
    """Draw ``n`` medium markers: tinted colours to grey, wider scales, a light gradient.

    Not reproduced from the authors' medium code: their second bright quadrant differs
    from the first by N(0, 5) per channel (one bright grey here), and their gradient
    rectangle leaves a hard-edged uncovered corner for some angles (the overlay here is
    the unclipped linear ramp, see ``gradient_overlay``).
    """
    c = MEDIUM
    x = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    y = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    scale = np.clip(rng.normal(*c["scale_normal"], (2, n)), *c["scale_clip"]) * c["radius"]
    brightness = rng.uniform(*c["overall_brightness"], n)
    dark_mult = (np.tanh(rng.normal(*c["dark_multiplier_normal"], n)) + 1) / 2
    dark = tinted_grey(rng, brightness * dark_mult)
    bright = tinted_grey(rng, brightness + c["bright_offset"])
    background = tinted_grey(rng, brightness * dark_mult * rng.normal(*c["background_multiplier_normal"], n))
    r1 = rng.uniform(*c["rotation_deg"], n)
    r2 = rng.uniform(*c["rotation_deg"], n)
    opacity = rng.uniform(*c["gradient_opacity"], n)
    angle = rng.uniform(*c["gradient_angle_deg"], n)
    params, meta = _params_and_meta(x, y, scale[0], scale[1], r1, r2, dark, bright, background)
    meta["gradient"] = opacity
    meta["gradient_angle_deg"] = angle
    return params, meta


def tinted_grey(rng: np.random.Generator, brightness: np.ndarray) -> np.ndarray:
    """The authors' ``gen_color`` (green = brightness, red and blue scaled by random
    rates, each rounded and clipped to 0..255) converted to grey with 0.299R+0.587G+0.114B."""
    c = MEDIUM
    g = brightness
    r = brightness * rng.normal(*c["red_rate_normal"], brightness.shape)
    b = brightness * rng.normal(*c["blue_rate_normal"], brightness.shape)
    wr, wg, wb = GREY_WEIGHTS
    return wr * _channel(r) + wg * _channel(g) + wb * _channel(b)


def gradient_overlay(opacity: np.ndarray, angle_deg: np.ndarray, shape: tuple[int, int] = PATCH) -> np.ndarray:
    """(n, 4) overlay for ``render.apply_gradient`` from the authors' gradient parameters.

    The authors draw a white ``linearGradient`` (opacity ``opacity`` at the top, 0 at the
    bottom) on a 2W x 2H rectangle centred on the patch's bottom-right corner (W, H),
    rotated by ``angle_deg`` about that corner. In the rectangle's frame the opacity is
    ``opacity * clip(1/2 - y_local / (2H), 0, 1)``; here it is written as a linear
    function of markerbench pixel-centre coordinates.
    """
    h, w = shape
    a = np.asarray(opacity, dtype=np.float64)
    th = np.deg2rad(np.asarray(angle_deg, dtype=np.float64))
    s, c = np.sin(th), np.cos(th)
    k = a / (2 * h)
    # y_local = -sin * (x + 0.5 - W) + cos * (y + 0.5 - H)   (edge convention -> centres)
    ox = k * s
    oy = -k * c
    o0 = a / 2 - k * (-s * (0.5 - w) + c * (0.5 - h))
    return np.stack([o0, ox, oy, a], axis=1)


def _channel(v: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(v), 0, 255)


def _params_and_meta(x, y, sx, sy, r1_deg, r2_deg, dark, bright, background):
    params = MarkerParams(x=x, y=y, sx=sx, sy=sy, r1=np.deg2rad(r1_deg), r2=np.deg2rad(r2_deg),
                          dark=dark, bright=bright, background=background)
    meta = {"x": x, "y": y, "sx": sx, "sy": sy, "r1_deg": r1_deg, "r2_deg": r2_deg, "dark": dark,
            "bright": bright, "background": background, "contrast": bright - dark}
    return params, {k: np.asarray(v, dtype=np.float64) for k, v in meta.items()}
