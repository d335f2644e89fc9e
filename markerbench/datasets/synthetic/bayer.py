"""Colour tints and the RGGB Bayer colour-filter array (mosaic, bilinear demosaic).

Phase (fixed, "RGGB"): in a raw mosaic ``raw[i, j]`` the pixel at row i, column j
carries red where i and j are both even, blue where both are odd, and green elsewhere
((0, 1) and (1, 0) of every 2x2 cell)::

    row 0:  R G R G ...
    row 1:  G B G B ...

In OpenCV this phase is ``cv2.COLOR_BayerRGGB2BGR`` (an alias of the older, confusingly
named ``cv2.COLOR_BayerBG2BGR``); a test checks that the two agree.

Everything here is plain elementwise numpy (no BLAS, no transcendental functions), so
it gives the same bytes on every machine.
"""

from __future__ import annotations

import numpy as np

PHASE = "RGGB"
# CHANNEL_AT[i % 2, j % 2]: 0 = red, 1 = green, 2 = blue.
CHANNEL_AT = np.array([[0, 1], [1, 2]], dtype=np.intp)
GREY_WEIGHTS = (0.299, 0.587, 0.114)  # R, G, B (as distributions.GREY_WEIGHTS)
# The authors' gen_color: green = brightness, red and blue scaled by N(rate, 0.15).
RED_RATE_NORMAL = (0.92, 0.15)
BLUE_RATE_NORMAL = (0.8, 0.15)

_F32 = np.float32
# Bilinear demosaic kernels applied to each channel's sparse samples (zeros elsewhere).
_K_RB = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], dtype=_F32) / 4
_K_G = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], dtype=_F32) / 4


def channel_map(shape: tuple[int, int]) -> np.ndarray:
    """(H, W) channel index (0 R, 1 G, 2 B) of every raw pixel."""
    h, w = shape
    return CHANNEL_AT[np.arange(h)[:, None] % 2, np.arange(w)[None, :] % 2]


def gen_color(rng: np.random.Generator, brightness: np.ndarray) -> np.ndarray:
    """The authors' ``gen_color`` vectorised: (..., 3) RGB, each rounded and clipped to 0..255.

    Green is the brightness; red and blue are the brightness times N(0.92, 0.15) and
    N(0.8, 0.15). Draws the red rates, then the blue rates, each of ``brightness.shape``.
    """
    b = np.asarray(brightness, dtype=np.float64)
    red = b * rng.normal(*RED_RATE_NORMAL, b.shape)
    blue = b * rng.normal(*BLUE_RATE_NORMAL, b.shape)
    return np.clip(np.rint(np.stack([red, b, blue], axis=-1)), 0, 255)


def tint_rates(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) per-channel gains (red rate, 1, blue rate) for tinting grey photos."""
    red = rng.normal(*RED_RATE_NORMAL, n)
    blue = rng.normal(*BLUE_RATE_NORMAL, n)
    return np.stack([red, np.ones(n), blue], axis=-1)


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """(..., 3, H, W) -> (..., H, W) float64 grey 0.299R + 0.587G + 0.114B."""
    wr, wg, wb = GREY_WEIGHTS
    c = np.asarray(rgb, dtype=np.float64)
    return wr * c[..., 0, :, :] + wg * c[..., 1, :, :] + wb * c[..., 2, :, :]


def mosaic(rgb: np.ndarray) -> np.ndarray:
    """Sample (B, 3, H, W) colour images through the RGGB filter array: (B, H, W)."""
    b, c, h, w = rgb.shape
    if c != 3:
        raise ValueError(f"mosaic: expected (B, 3, H, W), got {rgb.shape}")
    out = np.empty((b, h, w), dtype=rgb.dtype)
    for (i, j), ch in np.ndenumerate(CHANNEL_AT):
        out[:, i::2, j::2] = rgb[:, ch, i::2, j::2]
    return out


def demosaic(raw: np.ndarray) -> np.ndarray:
    """Bilinear demosaic of (B, H, W) RGGB mosaics -> (B, 3, H, W) float32.

    Each missing value is the mean of the nearest samples of its channel (2 or 4
    neighbours), the classic bilinear CFA interpolation (OpenCV's default Bayer
    conversion does the same in the interior). Borders are mirrored without repeating
    the edge pixel, which keeps the phase, so every pixel is defined. H and W must be even.
    """
    raw = np.asarray(raw)
    b, h, w = raw.shape
    if h % 2 or w % 2:
        raise ValueError(f"demosaic: height and width must be even, got {raw.shape}")
    pad = np.pad(raw.astype(_F32), ((0, 0), (1, 1), (1, 1)), mode="reflect")
    cmap = np.pad(channel_map((h, w)), 1, mode="reflect")
    out = np.zeros((b, 3, h, w), dtype=_F32)
    for ch, kern in ((0, _K_RB), (1, _K_G), (2, _K_RB)):
        sparse = pad * (cmap == ch).astype(_F32)
        acc = out[:, ch]
        for (di, dj), k in np.ndenumerate(kern):
            if k:
                acc += k * sparse[:, di:di + h, dj:dj + w]
    return out


def render_mosaic(params, dark: np.ndarray, bright: np.ndarray, background: np.ndarray,
                  shape: tuple[int, int]) -> np.ndarray:
    """Render markers in colour straight into RGGB mosaics: (B, H, W) float32, not rounded.

    ``dark``, ``bright``, ``background`` are (B, 3) RGB colours of the regions. The exact
    box-filter renderer gives the dark and bright area fractions of every pixel; each
    raw pixel is the area-weighted colour of its own channel (the filter array samples
    the box-filtered colour image).
    """
    from markerbench.datasets.synthetic.geometry import MarkerParams
    from markerbench.datasets.synthetic.render import render_batch

    n = len(params)
    ones, zeros = np.ones(n), np.zeros(n)
    unit = dict(x=params.x, y=params.y, sx=params.sx, sy=params.sy, r1=params.r1, r2=params.r2)
    fd = render_batch(MarkerParams(**unit, dark=ones, bright=zeros, background=zeros), shape)
    fb = render_batch(MarkerParams(**unit, dark=zeros, bright=ones, background=zeros), shape)
    cmap = channel_map(shape)
    site = lambda rgb: np.asarray(rgb, dtype=_F32)[:, cmap]  # noqa: E731  (B, H, W) colour of each site
    bg = site(background)
    out = fd * (site(dark) - bg)
    out += fb * (site(bright) - bg)
    out += bg
    return out


def demosaic_grey(raw: np.ndarray) -> np.ndarray:
    """``to_grey(demosaic(raw))`` in one pass: (B, H, W) float32.

    The grey weights are folded into the bilinear taps (one weight map per tap offset),
    so it is 9 shifted multiply-adds instead of 23 plus a colour conversion. Equal to
    ``to_grey(demosaic(raw))`` up to float32 rounding (a test checks it).
    """
    raw = np.asarray(raw)
    b, h, w = raw.shape
    if h % 2 or w % 2:
        raise ValueError(f"demosaic_grey: height and width must be even, got {raw.shape}")
    pad = np.pad(raw.astype(_F32), ((0, 0), (1, 1), (1, 1)), mode="reflect")
    maps = _grey_tap_maps(h + 2, w + 2)
    out = np.zeros((b, h, w), dtype=_F32)
    for (di, dj), m in maps:
        out += (pad * m)[:, di:di + h, dj:dj + w]
    return out


def _grey_tap_maps(h: int, w: int) -> list[tuple[tuple[int, int], np.ndarray]]:
    """For each 3x3 tap offset, the (h, w) float32 map of weight (grey weight x bilinear tap)
    of the source pixel, by its channel, for the output pixel that tap reads it for."""
    cmap = np.pad(channel_map((h - 2, w - 2)), 1, mode="reflect")
    out = []
    for di in range(3):
        for dj in range(3):
            # Source pixel p feeds output o = p - (di, dj) + (1, 1) with the kernel of its channel.
            m = np.zeros((h, w), dtype=np.float64)
            for ch, kern in ((0, _K_RB), (1, _K_G), (2, _K_RB)):
                m += (cmap == ch) * (GREY_WEIGHTS[ch] * float(kern[di, dj]))
            if m.any():
                out.append(((di, dj), m.astype(_F32)))
    return out
