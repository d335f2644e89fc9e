"""The ``flight-test`` curriculum: from the easy generator's clean patches towards flight-test video.

A named curriculum (``markerbench train MODEL --curriculum flight-test``). Its stages switch
on, one after another, families of augmentations that a patch cut from an on-board camera's
video sees and the synthetic generators do not; each stage's strength ramps linearly from
1/ramp at its first epoch to full strength ``ramp`` epochs later (``FLIGHT_TEST``):

    photometric     contrast down to 0.2x, grey gain / offset (a colour tint seen in grey),
                    a linear light gradient (white overlay)
    blur            Gaussian blur and linear motion blur, sigma up to 3 px each
    glare           a radial bloom around a random point
    noise           Gaussian noise up to sigma 30 grey levels (of 255), salt and pepper
    hard-negatives  a share of the negatives replaced by corner-like structures without an
                    X-corner: edges, L- and T-junctions, text strokes, and chessboard fragments
                    whose every X-corner lies at least ``HARD_NEGATIVE_MARGIN`` px outside
    sensor          a Bayer round trip (tint, RGGB mosaic, sensor noise in the mosaic,
                    bilinear demosaic) and JPEG compression down to quality 20
    geometry        a homography about the patch centre: tilt up to 60 deg (a plane seen by a
                    pinhole camera), in-plane rotation, scale 0.65x-1.8x; the target is mapped
                    through the same homography and kept inside the patch

Every sample is left as generated with probability ``clean_share``; the others get each
switched-on augmentation with its own probability. Order within a batch: hard negatives,
geometry, light (photometric, glare), optics (blur), sensor (mosaic, noise, demosaic), JPEG.

Coordinates: pixel-centre, origin at the centre of the top-left pixel (markerbench's
convention); normalised targets are (x_px + 0.5) / W. Randomness comes from torch's global
generator, which the trainer reseeds per step from (seed, epoch, step), so a resumed run
draws the same augmentations.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from . import data as D
from .curricula import FLIGHT_TEST, HARD_KINDS, NAMED, NamedCurriculum, Stage  # noqa: F401 (re-exported)

# The generators' positive centres lie in [3.5, 19.5] px of a 24x24 patch; a warped target
# is kept there, so a positive never has its X-corner at the border.
TARGET_MARGIN = 3.5
# Hard negatives have no X-corner within this distance of the patch (px, to the pixel squares).
HARD_NEGATIVE_MARGIN = 4.0
BLUR_RADIUS = 9  # kernel half-size: 3 sigma at the largest sigma, 3 px
SUPERSAMPLE = 4  # hard negatives: 4x4 point samples per pixel (the generators' box filter)


# -- geometry --------------------------------------------------------------------------
def translation(t: torch.Tensor) -> torch.Tensor:
    """(B, 2) -> (B, 3, 3) homographies x -> x + t."""
    m = torch.eye(3, dtype=t.dtype).repeat(len(t), 1, 1)
    m[:, :2, 2] = t
    return m


def tilt_homography(tilt: torch.Tensor, axis: torch.Tensor, focal: torch.Tensor, rotation: torch.Tensor,
                    scale: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) homographies of centred coordinates q (origin at the patch centre).

    q -> scale * R(rotation) q, laid on a plane through the optical axis at distance
    ``focal``, the plane tilted by ``tilt`` (rad) about the in-plane axis at angle ``axis``,
    and projected by a pinhole of focal length ``focal`` px: the image of a marker on a
    surface seen at an angle. The origin stays fixed; all arguments (B,), float64.
    """
    b = len(tilt)
    c, s = torch.cos(rotation) * scale, torch.sin(rotation) * scale
    sim = torch.zeros(b, 3, 3, dtype=tilt.dtype)
    sim[:, 0, 0], sim[:, 0, 1], sim[:, 1, 0], sim[:, 1, 1], sim[:, 2, 2] = c, -s, s, c, 1.0
    # Rodrigues rotation about the unit axis u = (cos a, sin a, 0).
    ux, uy = torch.cos(axis), torch.sin(axis)
    ct, st = torch.cos(tilt), torch.sin(tilt)
    r = torch.zeros(b, 3, 3, dtype=tilt.dtype)
    r[:, 0, 0] = ct + ux * ux * (1 - ct)
    r[:, 0, 1] = ux * uy * (1 - ct)
    r[:, 1, 0] = ux * uy * (1 - ct)
    r[:, 1, 1] = ct + uy * uy * (1 - ct)
    r[:, 2, 0] = -uy * st
    r[:, 2, 1] = ux * st
    # A plane point (u, v) goes to X = R (u, v, 0) + (0, 0, f); its image is f X_xy / X_z.
    proj = torch.zeros(b, 3, 3, dtype=tilt.dtype)
    proj[:, 0, :2] = r[:, 0, :2]
    proj[:, 1, :2] = r[:, 1, :2]
    proj[:, 2, :2] = r[:, 2, :2] / focal[:, None]
    proj[:, 2, 2] = 1.0
    return proj @ sim


def map_points(h: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Apply (B, 3, 3) homographies to (B, 2) points (any consistent pixel convention)."""
    p = torch.cat([xy.to(h.dtype), torch.ones(len(xy), 1, dtype=h.dtype)], 1)
    q = (h @ p[:, :, None])[:, :, 0]
    return q[:, :2] / q[:, 2:]


def warp(x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """Warp (B, C, H, W) images by (B, 3, 3) source->destination pixel-centre homographies.

    kornia's ``warp_perspective`` with ``align_corners=True`` takes integer pixel centres,
    markerbench's convention, so a point p of the source lands at ``map_points(h, p)``.
    Outside the source the border pixels are repeated (no new structure, unlike a mirror).
    """
    from kornia.geometry.transform import warp_perspective

    return warp_perspective(x, h.to(x.dtype), tuple(x.shape[-2:]), mode="bilinear", padding_mode="border",
                            align_corners=True)


def random_geometry(x: torch.Tensor, xy_px: torch.Tensor, s_persp: float, s_scale: float,
                    hit_persp: torch.Tensor, hit_scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Tilt / rotate / scale the hit images (B, 1, H, W) about the patch centre; map the targets.

    ``xy_px`` (B, 2) pixel-centre targets, NaN for negatives. A positive's mapped target is
    shifted back into [TARGET_MARGIN, W - 1 - TARGET_MARGIN] by a translation that is part of
    the same homography, so image and target move together exactly. Returns (x, xy_px).
    """
    b, _, h, w = x.shape
    tilt = torch.rand(b, dtype=torch.float64) * math.radians(60.0) * s_persp
    axis = torch.rand(b, dtype=torch.float64) * 2 * math.pi
    focal = 48.0 + 72.0 * torch.rand(b, dtype=torch.float64)
    rotation = (2 * torch.rand(b, dtype=torch.float64) - 1) * math.pi
    lo, hi = math.log(1 - 0.35 * s_scale), math.log(1 + 0.8 * s_scale)
    scale = torch.exp(lo + (hi - lo) * torch.rand(b, dtype=torch.float64))
    tilt = torch.where(hit_persp, tilt, torch.zeros_like(tilt))
    rotation = torch.where(hit_persp, rotation, torch.zeros_like(rotation))
    scale = torch.where(hit_scale, scale, torch.ones_like(scale))
    hit = hit_persp | hit_scale
    if not bool(hit.any()):
        return x, xy_px
    centre = torch.tensor([(w - 1) / 2.0, (h - 1) / 2.0], dtype=torch.float64).expand(b, 2)
    hom = translation(centre) @ tilt_homography(tilt, axis, focal, rotation, scale) @ translation(-centre)
    pos = torch.isfinite(xy_px[:, 0])
    t = torch.where(pos[:, None], xy_px.double(), centre)
    mapped = map_points(hom, t)
    limit_lo = torch.tensor([TARGET_MARGIN, TARGET_MARGIN], dtype=torch.float64)
    limit_hi = torch.tensor([w - 1 - TARGET_MARGIN, h - 1 - TARGET_MARGIN], dtype=torch.float64)
    hom = translation(torch.maximum(torch.minimum(mapped, limit_hi), limit_lo) - mapped) @ hom
    idx = torch.nonzero(hit).flatten()
    x = x.clone()
    x[idx] = warp(x[idx], hom[idx])
    out = xy_px.clone()
    moved = hit & pos
    out[moved] = map_points(hom[moved], xy_px[moved].double()).to(xy_px.dtype)
    return x, out


# -- light -----------------------------------------------------------------------------
def _grid(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    yy, xx = torch.meshgrid(torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij")
    return xx, yy


def contrast(x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) -> mean + factor (B,) * (x - mean), per image."""
    m = x.mean(dim=(1, 2, 3), keepdim=True)
    return m + factor[:, None, None, None] * (x - m)


def gain_offset(x: torch.Tensor, gain: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) -> gain (B,) * x + offset (B,): a colour tint and exposure seen in grey."""
    return gain[:, None, None, None] * x + offset[:, None, None, None]


def light_gradient(x: torch.Tensor, opacity: torch.Tensor, angle: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """A linear white overlay: x + o (1 - x), o = opacity * clip(0.5 + shift + u.(p - c) / W, 0, 1).

    (B, 1, H, W) images; opacity, angle (rad, direction u) and shift are (B,).
    """
    _, _, h, w = x.shape
    xx, yy = _grid(h, w, x.dtype)
    ux, uy = torch.cos(angle), torch.sin(angle)
    ramp = 0.5 + shift[:, None, None] + (ux[:, None, None] * (xx - (w - 1) / 2) + uy[:, None, None] * (yy - (h - 1) / 2)) / w
    o = opacity[:, None, None] * ramp.clamp(0.0, 1.0)
    return x + o[:, None] * (1.0 - x)


def glare(x: torch.Tensor, amplitude: torch.Tensor, cx: torch.Tensor, cy: torch.Tensor,
          width: torch.Tensor) -> torch.Tensor:
    """A radial bloom: (B, 1, H, W) + amplitude * exp(-r^2 / (2 width^2)) around (cx, cy); all (B,)."""
    _, _, h, w = x.shape
    xx, yy = _grid(h, w, x.dtype)
    r2 = (xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2
    return x + (amplitude[:, None, None] * torch.exp(-r2 / (2 * width[:, None, None] ** 2)))[:, None]


# -- optics ----------------------------------------------------------------------------
def gaussian_kernels(sigma: torch.Tensor, radius: int = BLUR_RADIUS) -> torch.Tensor:
    """(B,) sigmas in px -> (B, 2r+1) normalised sampled Gaussians (sigma -> 0: a delta)."""
    t = torch.arange(-radius, radius + 1, dtype=torch.float64)
    k = torch.exp(-(t[None] ** 2) / (2 * sigma.double().clamp(min=1e-3)[:, None] ** 2))
    return (k / k.sum(1, keepdim=True)).float()


def motion_kernels(length: torch.Tensor, angle: torch.Tensor, radius: int = BLUR_RADIUS,
                   samples: int = 41) -> torch.Tensor:
    """(B,) lengths (px) and angles (rad) -> (B, 2r+1, 2r+1) line-segment kernels, centred.

    The segment is point-sampled and each sample splatted bilinearly (which adds at most 1/4 px^2
    of variance, 0.04 px on a sigma of 3 px); the kernel is symmetric
    about its centre, so blurring moves no point-symmetric structure (an X-corner's centre).
    """
    b, size = len(length), 2 * radius + 1
    # the centres of ``samples`` equal pieces: their spread is the segment's, length / sqrt(12)
    t = ((torch.arange(samples, dtype=torch.float64) + 0.5) / samples - 0.5)[None] * length.double()[:, None]
    px = radius + t * torch.cos(angle.double())[:, None]
    py = radius + t * torch.sin(angle.double())[:, None]
    x0, y0 = px.floor(), py.floor()
    fx, fy = px - x0, py - y0
    k = torch.zeros(b, size * size, dtype=torch.float64)
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        ix = (x0 + dx).clamp(0, size - 1).long()
        iy = (y0 + dy).clamp(0, size - 1).long()
        k.scatter_add_(1, iy * size + ix, wgt)
    k = k / k.sum(1, keepdim=True)
    return k.view(b, size, size).float()


def blur(x: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) filtered by per-image (B, k) separable (Gaussian) or (B, k, k) kernels.

    Borders are replicated: a mirror would add a reflected copy of the marker's lines.
    """
    import kornia.filters as KF

    if kernels.dim() == 2:
        return KF.filter2d_separable(x, kernels, kernels, border_type="replicate")
    return KF.filter2d(x, kernels, border_type="replicate")


# -- sensor ----------------------------------------------------------------------------
def bayer_mosaic(x: torch.Tensor, red: torch.Tensor, blue: torch.Tensor) -> torch.Tensor:
    """Grey (B, 1, H, W) -> tinted RGB (gains red, 1, blue, each (B,)) -> RGGB mosaic (B, 1, H, W)."""
    import kornia.color as C

    gains = torch.stack([red, torch.ones_like(red), blue], 1).to(x.dtype)
    return C.rgb_to_raw(x.expand(-1, 3, -1, -1) * gains[:, :, None, None], C.CFA.RG)


def bayer_demosaic(raw: torch.Tensor, red: torch.Tensor, blue: torch.Tensor) -> torch.Tensor:
    """RGGB mosaic (B, 1, H, W) -> bilinear demosaic (kornia) -> grey, the tint divided out.

    Flat regions come back at their grey level; edges keep the demosaic's colour fringes
    (zipper), the artefact a Bayer camera's patches carry.
    """
    import kornia.color as C

    rgb = C.raw_to_rgb(raw, C.CFA.RG)
    grey = C.rgb_to_grayscale(rgb)
    norm = 0.299 * red + 0.587 + 0.114 * blue
    return grey / norm.to(raw.dtype)[:, None, None, None]


def jpeg(x: torch.Tensor, quality: torch.Tensor, phase: torch.Tensor) -> torch.Tensor:
    """JPEG round trip (libjpeg via OpenCV, 8-bit grey) of (B, 1, H, W) at per-image quality (B,) in [1, 100].

    ``phase`` (B, 2) ints in [0, 8): the patch starts that far into an 8x8 block (as a patch cut
    anywhere from a compressed frame does); the border is replicated to fill the blocks.
    kornia's RandomJPEG runs on CPU (3-channel input) but costs about 0.85 ms a patch, 40x
    OpenCV's, and its smooth rounding leaves 4.4 grey levels mean difference from libjpeg's
    output at quality 30, so the real codec is used.
    """
    import cv2
    import numpy as np

    b, _, h, w = x.shape
    imgs = (x[:, 0].clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).numpy()
    out = np.empty((b, h, w), np.float32)
    for i in range(b):
        px, py = int(phase[i, 0]), int(phase[i, 1])
        big = cv2.copyMakeBorder(imgs[i], py, 7 - py, px, 7 - px, cv2.BORDER_REPLICATE)
        ok, enc = cv2.imencode(".jpg", big, [cv2.IMWRITE_JPEG_QUALITY, round(float(quality[i]))])
        if not ok:
            raise RuntimeError("cv2.imencode failed on a JPEG round trip")
        out[i] = cv2.imdecode(enc, cv2.IMREAD_GRAYSCALE)[py : py + h, px : px + w]
    return torch.from_numpy(out).div_(255.0)[:, None].to(x.dtype)


# -- hard negatives --------------------------------------------------------------------
def _subpixel_grid(h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Point-sample positions (h*S, w*S) in pixel-centre coordinates, S x S per pixel."""
    k = (torch.arange(SUPERSAMPLE, dtype=torch.float32) + 0.5) / SUPERSAMPLE - 0.5
    xs = (torch.arange(w, dtype=torch.float32)[:, None] + k[None]).flatten()
    ys = (torch.arange(h, dtype=torch.float32)[:, None] + k[None]).flatten()
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    return xx, yy


def _levels(n: int, k: int) -> torch.Tensor:
    """(n, k) grey levels in [0.05, 0.95], each 0.15-0.45 away from the one before it."""
    lv = [0.05 + 0.9 * torch.rand(n, dtype=torch.float64)]
    for _ in range(k - 1):
        d = 0.15 + 0.3 * torch.rand(n, dtype=torch.float64)
        up = (torch.rand(n) < 0.5) & (lv[-1] + d <= 0.95) | (lv[-1] - d < 0.05)  # 0.9 of range: one side fits
        lv.append(torch.where(up, lv[-1] + d, lv[-1] - d))
    return torch.stack(lv, 1)


def _cross(ax: torch.Tensor, ay: torch.Tensor, bx: torch.Tensor, by: torch.Tensor) -> torch.Tensor:
    return ax * by - ay * bx


def _segment_distance(px, py, ax, ay, bx, by) -> torch.Tensor:
    dx, dy = bx - ax, by - ay
    t = (((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy).clamp(min=1e-9)).clamp(0, 1)
    return torch.hypot(px - ax - t * dx, py - ay - t * dy)


def chessboard_corners(origin: torch.Tensor, angle: torch.Tensor, skew: torch.Tensor, period: torch.Tensor,
                       reach: int = 3) -> torch.Tensor:
    """(B, (2 reach + 1)^2, 2) X-corners of the boards ``hard_negatives`` draws (lattice origin + i e1 + j e2)."""
    origin, angle, skew, period = (t.double() for t in (origin, angle, skew, period))
    i = torch.arange(-reach, reach + 1, dtype=torch.float64)
    ii, jj = torch.meshgrid(i, i, indexing="ij")
    e1 = torch.stack([torch.cos(angle), torch.sin(angle)], 1) * period[:, None]
    e2 = torch.stack([torch.cos(angle + skew), torch.sin(angle + skew)], 1) * period[:, None]
    return origin[:, None] + ii.flatten()[None, :, None] * e1[:, None] + jj.flatten()[None, :, None] * e2[:, None]


def distance_to_patch(points: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """(..., 2) points -> (...) distance to the patch's pixel squares [-0.5, W - 0.5] x [-0.5, H - 0.5]."""
    dx = torch.maximum(-0.5 - points[..., 0], points[..., 0] - (w - 0.5)).clamp(min=0)
    dy = torch.maximum(-0.5 - points[..., 1], points[..., 1] - (h - 0.5)).clamp(min=0)
    return torch.hypot(dx, dy)


def _render_kind(kind: int, n: int, px: torch.Tensor, py: torch.Tensor, h: int, w: int,
                 meta: dict[str, torch.Tensor]) -> torch.Tensor:
    """(n, h*S, w*S) point samples of ``n`` structures of ``HARD_KINDS[kind]`` (see ``hard_negatives``)."""
    dt = torch.float32  # coordinates below 200 px: float32 resolves them to 1e-5 px

    def u(lo: float, hi: float) -> torch.Tensor:
        return (lo + (hi - lo) * torch.rand(n, dtype=dt))[:, None, None]

    lv = _levels(n, 3).float()
    a, b, c = lv[:, 0, None, None], lv[:, 1, None, None], lv[:, 2, None, None]
    qx, qy = u(3.0, w - 4.0), u(3.0, h - 4.0)  # the structure's point (apex, junction) in the patch
    phi = u(0.0, 2 * math.pi)
    d1x, d1y = torch.cos(phi), torch.sin(phi)
    rx, ry = px - qx, py - qy
    if HARD_KINDS[kind] == "edge":  # a half-plane through q
        return torch.where(_cross(d1x, d1y, rx, ry) > 0, a, b)
    if HARD_KINDS[kind] == "l-junction":  # the wedge between directions phi and phi + alpha
        alpha = u(math.radians(50), math.radians(140))
        d2x, d2y = torch.cos(phi + alpha), torch.sin(phi + alpha)
        return torch.where((_cross(d1x, d1y, rx, ry) >= 0) & (_cross(rx, ry, d2x, d2y) >= 0), a, b)
    beta = u(math.radians(60), math.radians(120))
    sx, sy = torch.cos(phi + beta), torch.sin(phi + beta)
    if HARD_KINDS[kind] == "t-junction":  # a line through q; a stem from q at phi + beta splits its side
        side = _cross(d1x, d1y, rx, ry) > 0  # the stem's side (sin beta > 0)
        return torch.where(side, torch.where(_cross(sx, sy, rx, ry) > 0, b, c), a)
    if HARD_KINDS[kind] == "stroke":  # bar A-B; for L / T letters a second bar from B or the middle
        wd, length, l2 = u(1.5, 4.0), u(8.0, 20.0), u(6.0, 14.0)
        ax_, ay_ = qx - 0.5 * length * d1x, qy - 0.5 * length * d1y
        bx_, by_ = qx + 0.5 * length * d1x, qy + 0.5 * length * d1y
        letter = torch.randint(3, (n, 1, 1))  # 0: I, 1: L (from B), 2: T (from the middle)
        sx0, sy0 = torch.where(letter == 1, bx_, qx), torch.where(letter == 1, by_, qy)
        on = _segment_distance(px, py, ax_, ay_, bx_, by_) < wd / 2
        second = _segment_distance(px, py, sx0, sy0, sx0 + l2 * sx, sy0 + l2 * sy) < wd / 2
        return torch.where(on | ((letter > 0) & second), a, b)
    # chessboard: origin 4.5-12 px outside the patch, a lattice too coarse for a second corner near it
    cand = torch.rand(n, 32, 2, dtype=dt) * torch.tensor([w + 23.0, h + 23.0], dtype=dt) - 12.0
    dist = distance_to_patch(cand, h, w)
    ok = (dist >= HARD_NEGATIVE_MARGIN + 0.5) & (dist <= 12.0)
    origin = cand[torch.arange(n), torch.argmax(ok.int(), 1)]
    origin = torch.where(ok.any(1)[:, None], origin, torch.tensor([-6.0, h / 2.0], dtype=dt))
    toward = torch.atan2((h - 1) / 2 - origin[:, 1], (w - 1) / 2 - origin[:, 0])
    angle = toward + (2 * torch.rand(n, dtype=dt) - 1) * math.radians(20)  # a board line crosses the patch
    skew = math.radians(60) + torch.rand(n, dtype=dt) * math.radians(60)
    period = 90.0 + 70.0 * torch.rand(n, dtype=dt)
    meta.update(origin=origin, angle=angle, skew=skew, period=period)
    # cell coordinates: p - o = period (cu e1 + cv e2), e1 at angle, e2 at angle + skew
    ox, oy = origin[:, 0, None, None], origin[:, 1, None, None]
    e1x, e1y = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    e2x, e2y = torch.cos(angle + skew)[:, None, None], torch.sin(angle + skew)[:, None, None]
    det = _cross(e1x, e1y, e2x, e2y) * period[:, None, None]
    cu = _cross(px - ox, py - oy, e2x, e2y) / det
    cv = _cross(e1x, e1y, px - ox, py - oy) / det
    return torch.where((torch.floor(cu) + torch.floor(cv)) % 2 == 0, a, b)


def hard_negatives(n: int, h: int = 24, w: int = 24,
                   kinds: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``n`` corner-like patches without an X-corner: (n, 1, h, w) float32 in [0, 1] and their parameters.

    Kinds (``HARD_KINDS``, drawn uniformly unless ``kinds`` (n,) gives them): a straight edge;
    an L-junction (a wedge of 50-140 deg, apex in the patch); a T-junction (three grey levels:
    a line and a stem ending on it); a text stroke (one bar, or two bars of width 1.5-4 px
    meeting as an L or a T, never crossing); a chessboard fragment (period 90-160 px, cell angle
    60-120 deg) whose nearest X-corner lies 4.5-12 px outside the patch and every other one far
    beyond it, so the patch shows two board lines converging to an X-corner outside. Box-filtered
    (4x4 point samples per pixel), then the easy generator's noise U(-a, a), a <= 2.55 grey
    levels, and rounding to 8 bits, so they look like the generator's images. The parameters
    returned: ``kind`` (n,), and for the chessboards, in their order, ``origin`` (k, 2),
    ``angle``, ``skew``, ``period`` (k,), so a caller can check the geometry.
    """
    kinds = torch.randint(len(HARD_KINDS), (n,)) if kinds is None else kinds
    xx, yy = _subpixel_grid(h, w)
    px, py = xx[None], yy[None]
    fine = torch.empty(n, h * SUPERSAMPLE, w * SUPERSAMPLE)
    meta: dict[str, torch.Tensor] = {"kind": kinds}
    for k in range(len(HARD_KINDS)):
        idx = torch.nonzero(kinds == k).flatten()
        if len(idx):
            fine[idx] = _render_kind(k, len(idx), px, py, h, w, meta)
    img = F.avg_pool2d(fine[:, None], SUPERSAMPLE)
    amp = torch.rand(n, 1, 1, 1) * (2.55 / 255)
    img = img + (2 * torch.rand(img.shape) - 1) * amp
    return (img * 255).round().clamp(0, 255) / 255, meta


# -- the augmenter ---------------------------------------------------------------------
class FlightTestAugmenter:
    """Applies a ``NamedCurriculum``'s augmentations at given strengths to a training ``Batch``."""

    def __init__(self, curriculum: NamedCurriculum) -> None:
        self.curriculum = curriculum

    def __call__(self, b: D.Batch, strengths: dict[str, float]) -> D.Batch:
        """Augment ``b`` (x (B, 1, H, W) float32 in [0, 1], xy (B, 2), p (B,), xy_px (B, 2)).

        Returns a new Batch of the same shapes and dtypes, x clamped to [0, 1]; hard negatives
        have p = 0, xy (0.5, 0.5), xy_px NaN; warped positives have their targets mapped;
        ``augmented`` (B,) marks the samples outside the clean share.
        """
        x, xy, p, xy_px = b.x, b.xy, b.p, b.xy_px
        n, _, h, w = x.shape
        active = torch.rand(n) >= self.curriculum.clean_share

        def hit(op: str) -> torch.Tensor:
            s = strengths.get(op, 0.0)
            draw = torch.rand(n)  # drawn whether or not the op is on: later draws do not depend on it
            if s <= 0.0:
                return torch.zeros(n, dtype=torch.bool)
            return active & (draw < self.curriculum.ops[op][0])

        def s(op: str) -> float:
            return strengths.get(op, 0.0)

        x = x.clone()
        # hard negatives replace negatives (p == 0), so the positive share is unchanged
        h_neg = hit("hard_negatives") & (p == 0) & (torch.rand(n) < s("hard_negatives"))
        if bool(h_neg.any()):
            idx = torch.nonzero(h_neg).flatten()
            x[idx] = hard_negatives(len(idx), h, w)[0]
            xy, p, xy_px = xy.clone(), p.clone(), xy_px.clone()
            xy[idx], p[idx], xy_px[idx] = 0.5, 0.0, float("nan")
        # geometry
        hp, hs = hit("perspective"), hit("scale")
        x, new_px = random_geometry(x, xy_px, s("perspective"), s("scale"), hp, hs)
        moved = (hp | hs) & torch.isfinite(xy_px[:, 0])
        if bool(moved.any()):
            xy = xy.clone()
            xy[moved] = ((new_px[moved] + 0.5) / torch.tensor([w, h], dtype=new_px.dtype)).to(xy.dtype)
        xy_px = new_px
        # light
        f = 1.0 - 0.8 * s("contrast") * torch.rand(n)
        x = torch.where(hit("contrast")[:, None, None, None], contrast(x, f), x)
        g = 1.0 + 0.3 * s("gain_offset") * (2 * torch.rand(n) - 1)
        o = 0.15 * s("gain_offset") * (2 * torch.rand(n) - 1)
        x = torch.where(hit("gain_offset")[:, None, None, None], gain_offset(x, g, o), x)
        op_, ang, sh = 0.6 * s("light_gradient") * torch.rand(n), 2 * math.pi * torch.rand(n), torch.rand(n) - 0.5
        x = torch.where(hit("light_gradient")[:, None, None, None], light_gradient(x, op_, ang, sh), x)
        amp, cx, cy = 0.6 * s("glare") * torch.rand(n), w * torch.rand(n), h * torch.rand(n)
        wid = 2.0 + 8.0 * torch.rand(n)
        x = torch.where(hit("glare")[:, None, None, None], glare(x, amp, cx, cy, wid), x)
        # optics
        sig = 3.0 * s("gaussian_blur") * torch.rand(n)
        hb = hit("gaussian_blur")
        if bool(hb.any()):
            idx = torch.nonzero(hb).flatten()
            x[idx] = blur(x[idx], gaussian_kernels(sig[idx]))
        msig, mang = 3.0 * s("motion_blur") * torch.rand(n), math.pi * torch.rand(n)
        hm = hit("motion_blur")
        if bool(hm.any()):
            idx = torch.nonzero(hm).flatten()
            x[idx] = blur(x[idx], motion_kernels(msig[idx] * math.sqrt(12.0), mang[idx]))
        # sensor: the mosaic (if any) gets the noise, then is demosaiced
        red = 1.0 + 0.3 * s("bayer") * (2 * torch.rand(n) - 1)
        blue = 1.0 + 0.3 * s("bayer") * (2 * torch.rand(n) - 1)
        hbay = hit("bayer")
        bidx = torch.nonzero(hbay).flatten()
        if len(bidx):
            x[bidx] = bayer_mosaic(x[bidx], red[bidx], blue[bidx])
        nsig = (30.0 / 255.0) * s("gaussian_noise") * torch.rand(n)
        noise = torch.randn(x.shape) * nsig[:, None, None, None]
        x = torch.where(hit("gaussian_noise")[:, None, None, None], x + noise, x)
        amount = 0.02 * s("salt_pepper") * torch.rand(n)
        where = torch.rand(x.shape) < amount[:, None, None, None]
        salt = (torch.rand(x.shape) < 0.5).to(x.dtype)
        x = torch.where(hit("salt_pepper")[:, None, None, None] & where, salt, x)
        if len(bidx):
            x[bidx] = bayer_demosaic(x[bidx].clamp(0.0, 1.0), red[bidx], blue[bidx])
        # compression
        q = 100.0 - 80.0 * s("jpeg") * torch.rand(n)
        phase = torch.randint(8, (n, 2))
        hj = hit("jpeg")
        if bool(hj.any()):
            idx = torch.nonzero(hj).flatten()
            x[idx] = jpeg(x[idx].clamp(0.0, 1.0), q[idx], phase[idx])
        return D.Batch(x.clamp(0.0, 1.0).contiguous(), xy, p, xy_px, active)

    def fixed(self, b: D.Batch, seed: int, chunk: int = 2048) -> D.Batch:
        """``b`` augmented at full strength with its own generator state (``seed``): the same
        set every call, and torch's global generator left as it was (a resumed run stays exact)."""
        parts = []
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            full = self.curriculum.full()
            for s in range(0, len(b.x), chunk):
                parts.append(self(D.Batch(*(getattr(b, f)[s : s + chunk] for f in ("x", "xy", "p", "xy_px"))), full))
        return D.Batch(*(torch.cat([getattr(q, f) for q in parts]) for f in ("x", "xy", "p", "xy_px", "augmented")))
