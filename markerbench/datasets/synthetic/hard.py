"""The hard 64x64 scene: a Secchi disk on a curved store body, with clutter and a camera.

Modelled on the authors' ``generate_svg`` (repository Gabrui/papers, folder
IEEE_Fast_CNN_Tracking, ``image_processing.py``; see shared/paper-notes.md, "Harder
generators"), written anew and vectorised over a batch. Coordinates are markerbench's
(origin at the CENTRE of the top-left pixel); the authors' SVG ones are shifted by -0.5.

Scene, back to front (every colour tinted with the authors' ``gen_color``):

* background ("sky"): one tinted colour;
* payload: a large ellipse (semi-axes ``a`` along its tilted axis, ``b`` across) — the
  silhouette of a store, modelled as a body of revolution about its long axis. The
  marker centre lies on it at normalised radius <= 0.8, so the marker is never clipped
  at its centre;
* label: a 20x15 px plate ("C1".."C16", black Hershey text drawn with cv2.putText at 4x
  and box-downsampled, sheared by a skew), placed near the marker at whole pixels; it
  is clutter and lies under the marker;
* marker: rendered with the exact box-filter renderer. It lies flat on the payload's
  surface, so it is foreshortened consistently with where it sits: the disc (radius
  20 px x size) is compressed by ``foreshortening`` = n_z (the z component of the
  surface normal, orthographic view) along the image direction of the normal — the
  tangent-plane (affine) approximation of the curved surface, exact at the centre;
* glare: a radial bloom at the marker centre in the marker's own (affine) frame: the
  bright colour with opacity ``1 - |q| / glare_radius`` (q disc coordinates), so it is
  point-symmetric about the centre and the ground truth stays exact;
* payload, label, marker and glare are clipped to the payload (its anti-aliased coverage).

Camera (``camera``), the same for positives and negatives so degradations are no class
cue: a linear white light gradient; Gaussian blur of standard deviation ``sigma =
radius`` (the authors call Pillow's ``GaussianBlur(radius)``, whose radius IS the
standard deviation), radius ~ lognormal(-0.62, 0.7) capped at 3, truncated at
ceil(3 sigma) taps, borders replicated; sampling through the RGGB Bayer mosaic
(``bayer.py``); Gaussian sensor noise on the raw mosaic with sigma ~ N(17, 9) clipped to
[0, 30] grey levels; rounding of the raw to 8 bits; bilinear demosaic; grey
0.299R + 0.587G + 0.114B rounded to uint8. The sample is that grey image.

Soft confidence: ``clip(d / 4, 0, 1)`` with d the distance from the marker centre to the
nearest image edge (the edges are at -0.5 and W - 0.5), as the authors' ``dist_lim``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from markerbench.datasets.synthetic import bayer
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch

SHAPE = (64, 64)
EDGE_TO_CENTRE = -0.5
_F32 = np.float32
CHANNELS = ("red", "green", "blue")  # suffixes of the colour columns

HARD: dict[str, Any] = {
    "position": (0.0, 64.0),  # marker centre, authors' edge convention, both axes
    "radius": 20.0,  # disc radius in px before size and foreshortening
    "size_normal": (0.95, 0.15),  # one size factor per marker (authors: per axis)
    "size_clip": (0.5, 1.5),
    "pattern_rotation_deg": (-90.0, 90.0),
    "overall_brightness": (10.0, 230.0),
    "dark_multiplier_normal": (2.0, 1.0),  # dark = brightness * (tanh(N(2, 1)) + 1) / 2
    "bright_offset": 30.0,
    "payload_multiplier_normal": (1.02, 0.05),  # payload = dark brightness * N(1.02, 0.05)
    "label_colour_spread": 15.0,  # label plate = bright colour + N(0, 15) per channel
    "background_brightness": (120.0, 255.0),  # authors: white
    "payload_a_over_w": (1.5, 2.5),  # authors: a = 2 W
    "payload_b_over_h": (0.5, 1.0),  # authors: b = 0.75 H
    "payload_tilt_deg": (-20.0, 20.0),  # authors: 0
    "payload_radius_max": 0.8,  # marker centre at normalised payload radius 0.8 sqrt(U)
    "glare_lognormal": (0.0, 1.0),  # glare radius = lognormal * brightness / 80 (disc units of 20 px)
    "glare_per_brightness": 1.0 / 80.0,
    "glare_radius_max": 10.0,  # cap (half the disc radius); authors: none
    "label_numbers": (1, 16),
    "label_size_px": (20, 15),
    "label_skew_deg_normal": (0.0, 10.0),  # rounded to whole degrees, clipped to +-30
    "label_distance": (0.9, 1.5),  # label centre from marker centre, x the larger semi-axis
    "gradient_opacity": (0.0, 0.4),  # white overlay opacity at its strongest (authors: 0.3)
    "gradient_angle_deg": (-90.0, 90.0),
    "blur_radius_lognormal": (-0.62, 0.7),
    "blur_radius_max": 3.0,
    "blur_sigma": "sigma = radius (Pillow's GaussianBlur radius is the standard deviation)",
    "noise_sigma_normal": (17.0, 9.0),  # Gaussian, grey levels, on the raw mosaic
    "noise_sigma_clip": (0.0, 30.0),
    "confidence_ramp_px": 4.0,
}

LABEL_SS = 4  # supersampling of the label sprites
LABEL_SKEW_MAX = 30


def sample_hard(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
    """Draw ``n`` hard scenes in a fixed order; returns the marker and the scene columns.

    The scene columns (all (n,) float64) are the per-sample metadata: the marker's
    ``x, y, sx, sy, r1_deg, r2_deg``, grey levels ``dark, bright, background`` (payload)
    and ``contrast``, and ``foreshortening, payload_x, payload_y, payload_a, payload_b,
    payload_tilt_deg, glare_radius, label, label_x, label_y, label_skew_deg,
    confidence``, plus the RGB colours ``{dark,bright,payload,label_plate,sky}_{red,green,blue}``.
    """
    c = HARD
    w = h = SHAPE[0]
    x = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    y = rng.uniform(*c["position"], n) + EDGE_TO_CENTRE
    size = np.clip(rng.normal(*c["size_normal"], n), *c["size_clip"]) * c["radius"]
    theta = np.deg2rad(rng.uniform(*c["pattern_rotation_deg"], n))
    brightness = rng.uniform(*c["overall_brightness"], n)
    dark_mult = (np.tanh(rng.normal(*c["dark_multiplier_normal"], n)) + 1) / 2
    dark = bayer.gen_color(rng, brightness * dark_mult)
    bright = bayer.gen_color(rng, brightness + c["bright_offset"])
    payload = bayer.gen_color(rng, brightness * dark_mult * rng.normal(*c["payload_multiplier_normal"], n))
    plate = np.clip(bright + rng.normal(0, c["label_colour_spread"], (n, 3)), 0, 255)
    sky = bayer.gen_color(rng, rng.uniform(*c["background_brightness"], n))
    pa = rng.uniform(*c["payload_a_over_w"], n) * w
    pb = rng.uniform(*c["payload_b_over_h"], n) * h
    tilt = np.deg2rad(rng.uniform(*c["payload_tilt_deg"], n))
    rho = c["payload_radius_max"] * np.sqrt(rng.random(n))
    phi0 = rng.uniform(0, 2 * np.pi, n)
    glare = np.minimum(rng.lognormal(*c["glare_lognormal"], n) * brightness * c["glare_per_brightness"],
                       c["glare_radius_max"])
    label = rng.integers(c["label_numbers"][0], c["label_numbers"][1] + 1, n)
    skew = np.clip(np.rint(rng.normal(*c["label_skew_deg_normal"], n)), -LABEL_SKEW_MAX, LABEL_SKEW_MAX)
    label_dist = rng.uniform(*c["label_distance"], n)
    label_dir = rng.uniform(0, 2 * np.pi, n)

    # Where the marker sits on the payload (u, v normalised, in the payload's frame).
    u, v = rho * np.cos(phi0), rho * np.sin(phi0)
    ct, st = np.cos(tilt), np.sin(tilt)
    lx, ly = u * pa, v * pb  # marker offset from the payload centre, payload frame
    px = x - (ct * lx - st * ly)
    py = y - (st * lx + ct * ly)
    # Surface normal of the body of revolution (semi-axes a, b, b) ~ (u/a, v/b, w/b).
    nx, ny, nz = u / pa, v / pb, np.sqrt(1 - rho * rho) / pb
    fore = nz / np.sqrt(nx * nx + ny * ny + nz * nz)
    phi = np.arctan2(ny, nx) + tilt  # image direction of the normal
    sx = size * fore  # compressed along phi
    sy = size
    r1, r2 = theta - phi, phi

    grey = lambda rgb: rgb @ np.array(bayer.GREY_WEIGHTS)  # noqa: E731
    params = MarkerParams(x=x, y=y, sx=sx, sy=sy, r1=r1, r2=r2, dark=grey(dark), bright=grey(bright),
                          background=grey(payload))
    big = np.maximum(sx, sy)
    sw, sh = c["label_size_px"]
    meta = {
        "x": x, "y": y, "sx": sx, "sy": sy, "r1_deg": np.rad2deg(r1), "r2_deg": np.rad2deg(r2),
        "dark": params.dark, "bright": params.bright, "background": params.background,
        "contrast": params.bright - params.dark, "foreshortening": fore,
        "payload_x": px, "payload_y": py, "payload_a": pa, "payload_b": pb, "payload_tilt_deg": np.rad2deg(tilt),
        "glare_radius": glare, "label": label.astype(np.float64),
        # Label plate's top-left pixel (whole pixels), its centre near the marker.
        "label_x": np.floor(x + label_dist * big * np.cos(label_dir) - sw / 2 + 0.5),
        "label_y": np.floor(y + label_dist * big * np.sin(label_dir) - sh / 2 + 0.5),
        "label_skew_deg": skew, "confidence": border_confidence(x, y, SHAPE),
    }
    for name, rgb in (("dark", dark), ("bright", bright), ("payload", payload), ("label_plate", plate),
                      ("sky", sky)):
        for k, ch in enumerate(CHANNELS):
            meta[f"{name}_{ch}"] = rgb[:, k]
    return params, {k: np.asarray(val, dtype=np.float64) for k, val in meta.items()}


def border_confidence(x: np.ndarray, y: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """1 inside, falling linearly to 0 at the image edge over ``confidence_ramp_px``."""
    h, w = shape
    d = np.minimum.reduce([x + 0.5, w - 0.5 - x, y + 0.5, h - 0.5 - y])
    return np.clip(d / HARD["confidence_ramp_px"], 0.0, 1.0)


def _rgb(meta: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.stack([meta[f"{name}_{ch}"] for ch in CHANNELS], axis=1).astype(_F32)[:, :, None, None]


def payload_coverage(meta: dict[str, np.ndarray], shape: tuple[int, int] = SHAPE) -> np.ndarray:
    """(n, H, W) float32 anti-aliased coverage of the payload ellipse (signed-distance ramp)."""
    h, w = shape
    ct = np.cos(np.deg2rad(meta["payload_tilt_deg"]))
    st = np.sin(np.deg2rad(meta["payload_tilt_deg"]))
    a, b = meta["payload_a"], meta["payload_b"]
    dx = np.arange(w, dtype=np.float64)[None, :] - meta["payload_x"][:, None]  # (n, W)
    dy = np.arange(h, dtype=np.float64)[None, :] - meta["payload_y"][:, None]  # (n, H)
    # u, v (normalised payload frame) as float32 sums of a column and a row term.
    u = _outer_sum((ct / a)[:, None] * dx, (st / a)[:, None] * dy)
    v = _outer_sum((-st / b)[:, None] * dx, (ct / b)[:, None] * dy)
    rho = np.sqrt(u * u + v * v)
    ia, ib = (1 / a).astype(_F32)[:, None, None], (1 / b).astype(_F32)[:, None, None]
    grad = np.sqrt((u * ia) ** 2 + (v * ib) ** 2)  # |grad rho| * rho, per px
    dist = (rho - 1) * rho / np.maximum(grad, _F32(1e-12))  # approximate signed distance, px
    return np.clip(_F32(0.5) - dist, 0, 1)


def _outer_sum(cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(n, H, W) float32 ``cols[:, None, :] + rows[:, :, None]`` from float64 (n, W), (n, H)."""
    return cols.astype(_F32)[:, None, :] + rows.astype(_F32)[:, :, None]


def render_scene(params: MarkerParams, meta: dict[str, np.ndarray], shape: tuple[int, int] = SHAPE,
                 label: bool = True, glare: bool = True) -> np.ndarray:
    """The scene before the camera: (n, 3, H, W) float32 linear RGB 0-255."""
    n = len(params)
    h, w = shape
    alpha = payload_coverage(meta, shape)[:, None]  # (n, 1, H, W)
    img = _rgb(meta, "sky") * (1 - alpha) + _rgb(meta, "payload") * alpha
    if label:
        plate = _rgb(meta, "label_plate")[:, :, 0, 0]
        for i in range(n):
            _paste_label(img[i], alpha[i, 0], plate[i], int(meta["label"][i]), int(meta["label_skew_deg"][i]),
                         int(meta["label_x"][i]), int(meta["label_y"][i]))
    ones, zeros = np.ones(n), np.zeros(n)
    unit = dict(x=params.x, y=params.y, sx=params.sx, sy=params.sy, r1=params.r1, r2=params.r2)
    fd = render_batch(MarkerParams(**unit, dark=ones, bright=zeros, background=zeros), shape)[:, None]
    fb = render_batch(MarkerParams(**unit, dark=zeros, bright=ones, background=zeros), shape)[:, None]
    bright = _rgb(meta, "bright")
    cover = (fd + fb) * alpha
    img *= 1 - cover
    img += alpha * (fd * _rgb(meta, "dark") + fb * bright)
    if glare:
        m = params.inverse_affine() * (HARD["radius"] / meta["glare_radius"])[:, None, None]
        dx = np.arange(w, dtype=np.float64)[None, :] - params.x[:, None]
        dy = np.arange(h, dtype=np.float64)[None, :] - params.y[:, None]
        qx = _outer_sum(m[:, 0, 0, None] * dx, m[:, 0, 1, None] * dy)  # disc coordinates
        qy = _outer_sum(m[:, 1, 0, None] * dx, m[:, 1, 1, None] * dy)  # over the glare radius
        o = np.clip(1 - np.sqrt(qx * qx + qy * qy), 0, 1)[:, None] * alpha
        img *= 1 - o
        img += o * bright
    return img


def camera(rgb: np.ndarray, gradient: np.ndarray, sigma: np.ndarray, noise_sigma: np.ndarray,
           noise: np.ndarray | None) -> np.ndarray:
    """Light gradient, blur, RGGB mosaic, sensor noise, 8-bit raw, demosaic, grey.

    Args:
        rgb: (n, 3, H, W) float32 scene, modified in place.
        gradient: (n, 4) white overlay as for ``render.apply_gradient``, on every channel.
        sigma: (n,) blur standard deviations in px.
        noise_sigma: (n,) sensor-noise standard deviations in grey levels.
        noise: (n, H, W) float32 standard normal draws, or None for no noise.

    Returns:
        (n, H, W) uint8 grey images.
    """
    n, _, h, w = rgb.shape
    # The white overlay of render.apply_gradient, computed once per image for its 3 channels.
    g = np.asarray(gradient, dtype=np.float64).reshape(-1, 4)
    o = (g[:, 0, None, None] + g[:, 1, None, None] * np.arange(w, dtype=np.float64)[None, None, :]
         + g[:, 2, None, None] * np.arange(h, dtype=np.float64)[None, :, None])
    o = np.minimum(np.maximum(o, 0.0), g[:, 3, None, None]).astype(_F32)[:, None]
    rgb += o * (_F32(255) - rgb)
    raw = blur_mosaic(rgb, sigma)  # = bayer.mosaic(gaussian_blur(rgb, sigma)), computed at the sites only
    if noise is not None:
        raw += noise * np.asarray(noise_sigma, dtype=_F32)[:, None, None]
    _clip255(raw)
    np.rint(raw, out=raw)
    grey = bayer.demosaic_grey(raw)
    np.rint(grey, out=grey)
    return _clip255(grey).astype(np.uint8)


def _clip255(a: np.ndarray) -> np.ndarray:
    np.maximum(a, 0, out=a)
    np.minimum(a, 255, out=a)
    return a

def _blur_weights(sigma: np.ndarray) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]]]:
    """Group images by tap count k = max(ceil(3 sigma), 1); per group (k, indices, (m, 2k+1) weights).

    Weights exp(-t^2 / (2 sigma^2)) are normalised in float64 and rounded to float32, so a
    last-ulp difference of ``exp`` between machines cannot change them.
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    taps = np.maximum(np.ceil(3 * sigma).astype(np.int64), 1)
    groups = []
    for k in np.unique(taps):
        sel = np.flatnonzero(taps == k)
        t = np.arange(-k, k + 1, dtype=np.float64)
        wts = np.exp(-(t[None, :] ** 2) / (2 * sigma[sel, None] ** 2))
        groups.append((int(k), sel, (wts / wts.sum(axis=1, keepdims=True)).astype(_F32)))
    return taps, groups


def gaussian_blur(images: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Separable Gaussian blur of (n, C, H, W) float32 with a per-image sigma.

    Taps -k..k with k = max(ceil(3 sigma), 1) (see ``_blur_weights``), borders replicated,
    rows first, then columns; images with the same k are blurred together.
    """
    n, c, h, w = images.shape
    out = np.empty_like(images)
    for k, sel, wts in _blur_weights(sigma)[1]:
        sub = images[sel]
        pad = np.pad(sub, ((0, 0), (0, 0), (0, 0), (k, k)), mode="edge")
        rows = np.zeros_like(sub)
        for j in range(2 * k + 1):
            rows += wts[:, j, None, None, None] * pad[..., j:j + w]
        pad = np.pad(rows, ((0, 0), (0, 0), (k, k), (0, 0)), mode="edge")
        cols = np.zeros_like(sub)
        for j in range(2 * k + 1):
            cols += wts[:, j, None, None, None] * pad[..., j:j + h, :]
        out[sel] = cols
    return out


def blur_mosaic(images: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``bayer.mosaic(gaussian_blur(images, sigma))`` bit for bit, computing only the values the
    filter array keeps (half the work): (n, 3, H, W) float32 -> (n, H, W) float32."""
    n, c, h, w = images.shape
    out = np.empty((n, h, w), dtype=_F32)
    for k, sel, wts in _blur_weights(sigma)[1]:
        pad = np.pad(images[sel], ((0, 0), (0, 0), (0, 0), (k, k)), mode="edge")
        for (i, j), ch in np.ndenumerate(bayer.CHANNEL_AT):
            rows = np.zeros((len(sel), h, (w - j + 1) // 2), dtype=_F32)  # columns j::2, every row
            for t in range(2 * k + 1):
                rows += wts[:, t, None, None] * pad[:, ch, :, t + j:t + j + w:2]
            rpad = np.pad(rows, ((0, 0), (k, k), (0, 0)), mode="edge")
            cols = np.zeros((len(sel), (h - i + 1) // 2, rows.shape[2]), dtype=_F32)  # rows i::2
            for t in range(2 * k + 1):
                cols += wts[:, t, None, None] * rpad[:, t + i:t + i + h:2, :]
            out[sel, i::2, j::2] = cols
    return out


@lru_cache(maxsize=None)
def label_sprite(number: int, skew_deg: int) -> tuple[np.ndarray, np.ndarray]:
    """(plate coverage, text coverage) of a label, float32 (H, W) in multiples of 1/16.

    Drawn at 4x with cv2.putText (Hershey simplex, 8-connected lines: integer
    rasterisation, no anti-aliasing, so the same on every machine), sheared by
    ``skew_deg`` (rows shifted by whole supersampled pixels), then 4x4 box-averaged.
    """
    import cv2

    s = LABEL_SS
    pw, ph = HARD["label_size_px"]
    shear = np.tan(np.deg2rad(skew_deg))
    margin = int(np.ceil(abs(shear) * ph))  # whole px each side for the shear
    hh, ww = ph * s, (pw + 2 * margin) * s
    plate = np.zeros((hh, ww), np.uint8)
    text = np.zeros((hh, ww), np.uint8)
    x0 = margin * s
    plate[:, x0:x0 + pw * s] = 1
    # Authors: text at (1, 12) px in the 20x15 plate, 11 px sans-serif, black.
    cv2.putText(text, f"C{number}", (x0 + 1 * s, 12 * s), cv2.FONT_HERSHEY_SIMPLEX, 0.36 * s, 1,
                thickness=s, lineType=cv2.LINE_8)
    text &= plate
    # skewX: x' = x + tan(skew) * y about the plate's vertical middle (rows rolled whole px).
    shift = np.rint(shear * (np.arange(hh) + 0.5 - hh / 2)).astype(np.int64)
    src = (np.arange(ww)[None, :] - shift[:, None]) % ww
    plate = np.take_along_axis(plate, src, axis=1)
    text = np.take_along_axis(text, src, axis=1)
    down = lambda a: a.reshape(ph, s, ww // s, s).astype(_F32).mean(axis=(1, 3))  # noqa: E731
    return down(plate), down(text)


def _paste_label(img: np.ndarray, alpha: np.ndarray, plate_rgb: np.ndarray, number: int, skew: int,
                 left: int, top: int) -> None:
    """Composite one label plate (its top-left plate pixel at (left, top)) onto img (3, H, W)."""
    pcov, tcov = label_sprite(number, skew)
    sh, sw = pcov.shape
    margin = (sw - HARD["label_size_px"][0]) // 2
    x0, y0 = left - margin, top
    _, h, w = img.shape
    ax0, ay0, ax1, ay1 = max(x0, 0), max(y0, 0), min(x0 + sw, w), min(y0 + sh, h)
    if ax0 >= ax1 or ay0 >= ay1:
        return
    p = pcov[ay0 - y0:ay1 - y0, ax0 - x0:ax1 - x0] * alpha[ay0:ay1, ax0:ax1]
    t = tcov[ay0 - y0:ay1 - y0, ax0 - x0:ax1 - x0]
    region = img[:, ay0:ay1, ax0:ax1]
    region *= 1 - p
    region += p * (plate_rgb[:, None, None] * (1 - t))
