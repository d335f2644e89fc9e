"""``secchi-frames``: 640x480 frames holding several Secchi disks over clutter (frame mode).

Also the machinery shared by the frame datasets (``FrameDataset``; ``charuco_frames``
uses it): per-frame seed streams, streaming in chunks, backgrounds, the camera.

Coordinates follow DESIGN.md: (x, y) px, origin at the CENTRE of the top-left pixel.

Layout (fixed by the version): frame i of a split is drawn from ``block_rng(seed, split,
i)`` alone (one frame per block), so frame i is the same bytes whatever ``n``,
``chunk_size`` or ``start``, splits never share a stream, and ``start`` costs nothing.
Every frame draws its values in a fixed order; options such as ``clean`` never change
the draws before the sensor noise (the last draw), so a clean frame has the same scene.

A secchi-frames frame, back to front:

* background: a real photo (``negatives.PHOTOS`` at 1x; an aspect-4:3 crop of 50-100 % of
  the largest that fits, maybe mirrored, resized to 640x480 with OpenCV's bit-exact
  bilinear ``INTER_LINEAR_EXACT``, then a random gain and offset), or (30 %) a smooth
  texture (two octaves of random grids, bilinear-exact upsampled);
* clutter drawn with OpenCV's integer anti-aliased rasteriser (``LINE_AA``, 1/16 px
  vertices): lines, L-corners, T-junctions, filled and outlined rectangles, step edges
  (big polygons), discs split in two halves, and text (``cv2.putText``). No
  chessboard-like patch and nothing that forms a true X-corner (two dark and two bright
  quadrants meeting at a point) is drawn;
* 3-12 Secchi disks (radius 6-30 px, ellipticity from a tilt of 0-40 deg about a random
  axis: the affine part of a perspective view), half of them on a flat elliptic plate
  (1.2-1.6 x the disc), rendered EXACTLY by ``render.render_batch`` (box filter) and
  composited by their exact coverage; markers and plates never overlap (2 px gap) and lie
  wholly inside the frame;
* camera (``FrameDataset.camera``): multiplicative light gradient, Gaussian blur
  (``hard.gaussian_blur``, sigma 0-1.5 px), Gaussian noise (sigma 0-8 grey levels),
  clipped, rounded to uint8.

Ground truth: the marker centres (the disk's X-corner), ids None, in drawing order
(largest first). ``scene(split, i)`` returns the drawn parameters of frame i.
"""

from __future__ import annotations

import json
import math
import string
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar, Iterator, Mapping

import numpy as np

from markerbench.dataset import SPLITS, Chunk, Dataset, Sample, block_rng
from markerbench.options import Option
from markerbench.datasets.synthetic import hard, negatives
from markerbench.datasets.synthetic.datasets import _whole, checksums, manifest_path
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch

FRAME_SHAPE = (480, 640)  # (H, W)
DEFAULT_CHUNK = 16
CHECKSUM_N = 3  # frames per split whose checksums a manifest pins
MARGIN_PX = 2.0  # ground truth within this distance of the image edge is dropped
_F32 = np.float32

#: The camera and background of every frame dataset (version "1" of each).
CAMERA: dict[str, Any] = {
    "photo_fraction": 0.7,  # else a smooth texture
    "photo_crop": (0.5, 1.0),  # crop width / the largest 4:3 crop that fits
    "photo_gain": (0.5, 1.1),
    "photo_offset": (-10.0, 40.0),
    "texture_grids": ((3, 4), (12, 16)),  # (rows, cols) of the two octaves
    "texture_weights": (0.7, 0.3),
    "gradient": (0.0, 0.5),  # light gain 1 +- gradient across the half diagonal
    "gradient_angle_deg": (0.0, 360.0),
    "blur_sigma": (0.0, 1.5),  # px; below BLUR_MIN it is the identity
    "noise_sigma": (0.0, 8.0),  # grey levels, Gaussian
}
BLUR_MIN = 0.1  # a Gaussian of sigma < 0.1 px has outer weights < 1e-21: the identity
BACKGROUND_PHOTO, BACKGROUND_TEXTURE = 0, 1

SECCHI: dict[str, Any] = {
    "markers": (3, 12),  # inclusive
    "radius": (6.0, 30.0),  # px, semi-major axis of the disc
    "tilt_deg": (0.0, 40.0),  # semi-minor = radius * cos(tilt)
    "tilt_axis_deg": (0.0, 180.0),
    "pattern_rotation_deg": (0.0, 180.0),
    "dark": (1.0, 90.0),
    "bright_minus_dark": (60.0, 165.0),
    "plate_probability": 0.5,
    "plate_scale": (1.2, 1.6),
    "plate_grey": (0.0, 255.0),
    "gap_px": 2.0,  # between the outlines (disc or plate) of two markers
    "edge_px": 1.0,  # between an outline and the image edge
    "placement_tries": 200,  # a marker not placed after these many tries is dropped
    "clutter": (4, 14),  # elements, inclusive
    "clutter_kinds": ("line", "rectangle", "outline", "l_corner", "t_junction", "edge", "split_disc", "text"),
}
TEXT_CHARS = string.ascii_uppercase.replace("X", "") + string.digits  # no X: its strokes cross
FONTS = (0, 1, 2, 3, 4, 5)  # cv2.FONT_HERSHEY_SIMPLEX .. COMPLEX_SMALL (no script fonts)


class FrameDataset(Dataset):
    """Shared machinery of the frame datasets: one seed stream per frame, chunks, camera."""

    mode: ClassVar[str] = "frame"
    version: ClassVar[str] = "1"
    default_seed: ClassVar[int] = 0
    shape: ClassVar[tuple[int, int]] = FRAME_SHAPE
    #: Whether samples carry ids (then ``Chunk.ids`` is a list of (M,) int64 arrays).
    has_ids: ClassVar[bool] = False

    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(self.shape)  # type: ignore[return-value]

    # -- to implement -------------------------------------------------------------
    def _render(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict[str, Any]]:
        """One frame from its own generator: (uint8 image, (M, 2) points, ids or None, scalar meta)."""
        raise NotImplementedError

    # -- streaming ----------------------------------------------------------------
    def frame(self, split: str, index: int) -> Sample:
        """Frame ``index`` of ``split`` (the same bytes as through ``iter_chunks``)."""
        self.check_split(split)
        image, points, ids, meta = self._render(block_rng(self.seed, split, index))
        return Sample(image=image, points=points, ids=ids, meta=meta)

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        """Stream frames start..start+n-1 of ``split`` in chunks of ``chunk_size`` (default 16).

        Memory holds one chunk; frame i is the same bytes whatever ``start``, ``n`` or
        ``chunk_size``.
        """
        self.check_split(split)
        count = _whole(n, 0, f"dataset {self.name}: n must be a non-negative integer, got {n!r}")
        size = _whole(DEFAULT_CHUNK if chunk_size is None else chunk_size, 1,
                      f"dataset {self.name}: chunk_size must be a positive integer, got {chunk_size!r}")
        first = _whole(start, 0, f"dataset {self.name}: start must be a non-negative integer, got {start!r}")
        return self._stream(split, count, size, first)  # arguments checked before the first chunk

    def _stream(self, split: str, n: int, size: int, first: int) -> Iterator[Chunk]:
        for lo in range(first, first + n, size):
            hi = min(lo + size, first + n)
            frames = [self.frame(split, i) for i in range(lo, hi)]
            keys = list(frames[0].meta)
            yield Chunk(index=np.arange(lo, hi, dtype=np.int64), images=np.stack([f.image for f in frames]),
                        points=[f.points for f in frames],
                        ids=[f.ids for f in frames] if self.has_ids else None,
                        meta={k: np.asarray([f.meta[k] for f in frames]) for k in keys})

    # -- background and camera (draw order documented per function) ----------------
    @staticmethod
    def background(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[np.ndarray, dict[str, Any]]:
        """A (H, W) uint8 background: a photo crop or a smooth texture; draws in a fixed order."""
        c = CAMERA
        h, w = shape
        is_photo = rng.random() < c["photo_fraction"]
        photos = _photos()
        k = int(rng.integers(0, len(photos)))
        src = photos[k]
        ph, pw = src.shape
        widest = min(pw, (ph * w) // h)
        cw = max(8, int(round(rng.uniform(*c["photo_crop"]) * widest)))
        ch = min(ph, int(round(cw * h / w)))
        x0 = int(rng.integers(0, pw - cw + 1))
        y0 = int(rng.integers(0, ph - ch + 1))
        mirror = bool(rng.random() < 0.5)
        gain = float(rng.uniform(*c["photo_gain"]))
        offset = float(rng.uniform(*c["photo_offset"]))
        grids = [rng.integers(0, 256, g).astype(np.uint8) for g in c["texture_grids"]]
        import cv2

        if is_photo:
            crop = src[y0:y0 + ch, x0:x0 + cw]
            if mirror:
                crop = crop[:, ::-1]
            img = cv2.resize(np.ascontiguousarray(crop), (w, h), interpolation=cv2.INTER_LINEAR_EXACT)
            img = img.astype(_F32) * _F32(gain) + _F32(offset)
        else:
            img = np.zeros(shape, _F32)
            for g, wt in zip(grids, c["texture_weights"]):
                img += _F32(wt) * cv2.resize(g, (w, h), interpolation=cv2.INTER_LINEAR_EXACT).astype(_F32)
        img = np.rint(np.clip(img, 0, 255)).astype(np.uint8)
        meta = {"background": BACKGROUND_PHOTO if is_photo else BACKGROUND_TEXTURE,
                "photo": k if is_photo else -1}
        return img, meta

    @staticmethod
    def camera_params(rng: np.random.Generator) -> dict[str, float]:
        """Light gradient, blur and noise (drawn in this order)."""
        c = CAMERA
        return {"gradient": float(rng.uniform(*c["gradient"])),
                "gradient_angle_deg": float(rng.uniform(*c["gradient_angle_deg"])),
                "blur": float(rng.uniform(*c["blur_sigma"])),
                "noise": float(rng.uniform(*c["noise_sigma"]))}

    @staticmethod
    def camera(img: np.ndarray, cam: dict[str, float], rng: np.random.Generator, clean: bool) -> np.ndarray:
        """(H, W) float32 scene -> uint8 frame: gradient, blur, noise (last draw), clip, round.

        ``clean`` skips all three (and the noise draw); the scene is unchanged.
        """
        img = np.asarray(img, dtype=_F32)
        if not clean:
            h, w = img.shape
            t = math.radians(cam["gradient_angle_deg"])  # scalar libm, not numpy's SIMD loops
            k = cam["gradient"] / (0.5 * math.hypot(w, h))
            gx = ((k * math.cos(t)) * (np.arange(w) - (w - 1) / 2)).astype(_F32)
            gy = ((k * math.sin(t)) * (np.arange(h) - (h - 1) / 2)).astype(_F32)
            img = img * (_F32(1) + gx[None, :] + gy[:, None])
            if cam["blur"] >= BLUR_MIN:
                img = hard.gaussian_blur(img[None, None], np.array([cam["blur"]]))[0, 0]
            noise = rng.standard_normal(img.shape, dtype=_F32)
            noise *= _F32(cam["noise"])
            img += noise
        return np.rint(np.clip(img, 0, 255)).astype(np.uint8)

    # -- manifest ---------------------------------------------------------------------
    def manifest_extra(self) -> dict[str, Any]:
        return {}

    def manifest(self) -> dict[str, Any]:
        """Everything that pins this dataset's bytes, with checksums of each split's first frames."""
        cls = type(self)
        out = {
            "name": cls.name,
            "version": cls.version,
            "mode": cls.mode,
            "description": cls.description,
            "default_seed": cls.default_seed,
            "coordinates": "(x, y) px, origin at the centre of the top-left pixel",
            "shape": list(cls.shape),
            "layout": "frame i uses block_rng(seed, split, i) alone (one frame per block)",
            "options": {k: o.describe() for k, o in cls.options.items()},
            "camera": _lists(CAMERA),
            "camera_steps": [
                "multiplicative light gain 1 + gradient * (projection on gradient_angle_deg) / half diagonal",
                f"Gaussian blur (markerbench.datasets.synthetic.hard.gaussian_blur), skipped for sigma < {BLUR_MIN}",
                "Gaussian noise N(0, noise^2) grey levels (the frame's last draw)",
                "clipped to 0..255, rounded (np.rint) to uint8",
            ],
            "ground_truth_margin_px": MARGIN_PX,
            "negatives": {"photos": negatives.photo_checksums(), "photo_order": list(negatives.PHOTOS),
                          "scale": "1x only"},
            "meta_codes": {"background": {"photo": BACKGROUND_PHOTO, "texture": BACKGROUND_TEXTURE},
                           "photo": "index in photo_order; -1 for a texture"},
        }
        out.update(self.manifest_extra())
        out["checksums"] = {split: checksums(self.iter_chunks(split, CHECKSUM_N), self.seed) for split in SPLITS}
        return out


def inside(points: np.ndarray, shape: tuple[int, int], margin: float = MARGIN_PX) -> np.ndarray:
    """Which points lie at least ``margin`` px inside the image (its edges at -0.5 and W - 0.5)."""
    h, w = shape
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    lo = -0.5 + margin
    return (p[:, 0] >= lo) & (p[:, 0] <= w - 0.5 - margin) & (p[:, 1] >= lo) & (p[:, 1] <= h - 0.5 - margin)


@lru_cache(maxsize=1)
def _photos() -> tuple[np.ndarray, ...]:
    """The photos at 1x as uint8 (exact: the decoded values are whole numbers)."""
    return tuple(np.ascontiguousarray(s.astype(np.uint8)) for s in negatives.photo_sources()[0::2])


def _lists(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: [list(v) if isinstance(v, tuple) else v for v in val] if isinstance(val, tuple)
            and val and isinstance(val[0], tuple) else (list(val) if isinstance(val, tuple) else val)
            for k, val in d.items()}


# ----------------------------------------------------------------------------------
# secchi-frames
# ----------------------------------------------------------------------------------
@dataclass
class SecchiScene:
    """The drawn parameters of one secchi-frames frame (see ``SecchiFrames.scene``)."""

    background: np.ndarray  # (H, W) uint8, before the clutter
    markers: MarkerParams  # background = plate grey (NaN without a plate)
    plate_scale: np.ndarray  # (n,) plate semi-axes / disc semi-axes; NaN without a plate
    clutter: list[tuple[str, dict[str, Any]]]
    camera: dict[str, float]
    meta: dict[str, Any]


class SecchiFrames(FrameDataset):
    """640x480 frames with 3-12 exact Secchi disks over photo and drawn clutter."""

    name: ClassVar[str] = "secchi-frames"
    description: ClassVar[str] = ("640x480 frames, 3-12 Secchi disks (r 6-30 px, mild ellipticity) over photos "
                                  "and clutter, gradient, blur, noise; ground truth = centres")
    options: ClassVar[Mapping[str, Option]] = {
        "clean": Option(False, "no light gradient, blur or noise (same scene; for checks)", bool),
    }

    def scene(self, split: str, index: int) -> SecchiScene:
        """The parameters frame ``index`` of ``split`` is drawn with."""
        self.check_split(split)
        return self._scene(block_rng(self.seed, split, index))

    def _scene(self, rng: np.random.Generator) -> SecchiScene:
        c = SECCHI
        h, w = self.shape
        # Fixed draw order: background, clutter, markers, placement, camera (then noise).
        bg, meta = self.background(rng, self.shape)
        clutter = [_draw_clutter_params(rng, self.shape) for _ in range(int(rng.integers(c["clutter"][0],
                                                                                          c["clutter"][1] + 1)))]
        n = int(rng.integers(c["markers"][0], c["markers"][1] + 1))
        radius = rng.uniform(*c["radius"], n)
        tilt = np.deg2rad(rng.uniform(*c["tilt_deg"], n))
        axis = np.deg2rad(rng.uniform(*c["tilt_axis_deg"], n))
        theta = np.deg2rad(rng.uniform(*c["pattern_rotation_deg"], n))
        dark = rng.uniform(*c["dark"], n)
        bright = dark + rng.uniform(*c["bright_minus_dark"], n)
        has_plate = rng.random(n) < c["plate_probability"]
        plate_scale = rng.uniform(*c["plate_scale"], n)
        plate_grey = rng.uniform(*c["plate_grey"], n)
        plate_scale = np.where(has_plate, plate_scale, np.nan)
        extent = radius * np.where(has_plate, plate_scale, 1.0)  # outline's largest semi-axis
        order = np.argsort(-extent, kind="stable")  # place the largest first
        placed: list[int] = []
        xs, ys = np.full(n, np.nan), np.full(n, np.nan)
        for j in order:
            e = extent[j] + c["edge_px"]
            lo_x, hi_x, lo_y, hi_y = -0.5 + e, w - 0.5 - e, -0.5 + e, h - 0.5 - e
            for _ in range(c["placement_tries"]):
                x, y = rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)
                if all(math.hypot(x - xs[k], y - ys[k]) >= extent[j] + extent[k] + c["gap_px"] for k in placed):
                    xs[j], ys[j] = x, y
                    placed.append(j)
                    break
        keep = np.array(placed, dtype=np.int64)
        cam = self.camera_params(rng)
        sx = radius
        sy = radius * np.cos(tilt)
        params = MarkerParams(x=xs[keep], y=ys[keep], sx=sx[keep], sy=sy[keep], r1=(theta - axis)[keep],
                              r2=axis[keep], dark=dark[keep], bright=bright[keep],
                              background=np.where(has_plate, plate_grey, np.nan)[keep])
        some = len(keep) > 0
        meta.update(n_markers=len(keep), n_dropped=n - len(keep), n_clutter=len(clutter),
                    radius_min=float(radius[keep].min()) if some else np.nan,
                    radius_max=float(radius[keep].max()) if some else np.nan,
                    tilt_max_deg=float(np.rad2deg(tilt[keep]).max()) if some else np.nan,
                    contrast_min=float((bright - dark)[keep].min()) if some else np.nan,
                    n_plates=int(has_plate[keep].sum()))
        return SecchiScene(background=bg, markers=params, plate_scale=plate_scale[keep], clutter=clutter,
                           camera=cam, meta=meta)

    def _render(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, None, dict[str, Any]]:
        sc = self._scene(rng)
        meta = dict(sc.meta)
        canvas = sc.background
        for kind, p in sc.clutter:
            _draw_clutter(canvas, kind, p)
        img = canvas.astype(_F32)
        composite_markers(img, sc.markers, sc.plate_scale)
        image = self.camera(img, sc.camera, rng, bool(self.config["clean"]))
        meta.update(sc.camera)
        points = np.stack([sc.markers.x, sc.markers.y], axis=1).astype(np.float64)
        return image, points, None, meta

    def manifest_extra(self) -> dict[str, Any]:
        return {"distribution": _lists(SECCHI),
                "rendering": "markers: exact box filter (markerbench.datasets.synthetic.render), composited by exact "
                             "coverage; clutter: OpenCV LINE_AA on uint8",
                "ground_truth": "marker centres (x, y), ids none, largest marker first"}


def composite_markers(img: np.ndarray, params: MarkerParams, plate_scale: np.ndarray) -> None:
    """Composite markers (and their plates) onto the float32 frame ``img`` in place, exactly.

    Each marker is rendered in a square patch around it by ``render_batch`` three ways:
    plate coverage, disc coverage and the disc's premultiplied colours; then
    ``img = img (1 - plate) + grey plate``, ``img = img (1 - disc) + colours``.
    """
    n = len(params)
    if n == 0:
        return
    h, w = img.shape
    ext = np.maximum(params.sx, params.sy) * np.where(np.isnan(plate_scale), 1.0, plate_scale)
    size = 2 * int(np.ceil(ext.max())) + 4
    ox = np.floor(params.x).astype(np.int64) - size // 2 + 1
    oy = np.floor(params.y).astype(np.int64) - size // 2 + 1
    lx, ly = params.x - ox, params.y - oy
    ones, zeros = np.ones(n), np.zeros(n)
    ps = np.where(np.isnan(plate_scale), 1.0, plate_scale)
    geo = dict(x=lx, y=ly, r1=params.r1, r2=params.r2)
    disc = MarkerParams(sx=params.sx, sy=params.sy, dark=ones, bright=ones, background=zeros, **geo)
    colour = MarkerParams(sx=params.sx, sy=params.sy, dark=params.dark, bright=params.bright, background=zeros, **geo)
    has_plate = ~np.isnan(plate_scale)
    plate = MarkerParams(sx=params.sx * ps, sy=params.sy * ps, dark=ones, bright=ones, background=zeros, **geo)
    batch = MarkerParams(**{f: np.concatenate([getattr(disc, f), getattr(colour, f), getattr(plate, f)[has_plate]])
                            for f in ("x", "y", "sx", "sy", "r1", "r2", "dark", "bright", "background")})
    patches = render_batch(batch, (size, size))
    cover, colours, plates = patches[:n], patches[n:2 * n], patches[2 * n:]
    plate_of = np.cumsum(has_plate) - 1
    grey = params.background.astype(_F32)
    for i in range(n):
        y0, x0 = int(oy[i]), int(ox[i])
        a0, b0 = max(y0, 0), max(x0, 0)
        a1, b1 = min(y0 + size, h), min(x0 + size, w)
        sl = (slice(a0 - y0, a1 - y0), slice(b0 - x0, b1 - x0))
        region = img[a0:a1, b0:b1]
        if has_plate[i]:
            p = plates[plate_of[i]][sl]
            region *= _F32(1) - p
            region += grey[i] * p
        region *= _F32(1) - cover[i][sl]
        region += colours[i][sl]


# -- clutter -------------------------------------------------------------------------
def _draw_clutter_params(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[str, dict[str, Any]]:
    """One clutter element: its kind and parameters, drawn in a fixed order (8 + kind's draws)."""
    h, w = shape
    kinds = SECCHI["clutter_kinds"]
    kind = kinds[int(rng.integers(0, len(kinds)))]
    grey = int(rng.integers(0, 256))
    grey2 = int(rng.integers(0, 256))
    cx, cy = rng.uniform(-0.1 * w, 1.1 * w), rng.uniform(-0.1 * h, 1.1 * h)
    ang = rng.uniform(0, 2 * np.pi)
    size = rng.uniform(10, 150)
    size2 = rng.uniform(10, 150)
    thick = int(rng.integers(1, 7))
    p: dict[str, Any] = dict(grey=grey, grey2=grey2, cx=cx, cy=cy, angle=ang, size=size, size2=size2, thick=thick)
    if kind == "l_corner":
        p["opening"] = rng.uniform(math.radians(60), math.radians(120))
    elif kind == "t_junction":
        p["slant"] = rng.uniform(math.radians(-30), math.radians(30))
    elif kind == "text":
        p["text"] = "".join(TEXT_CHARS[int(i)] for i in rng.integers(0, len(TEXT_CHARS), int(rng.integers(2, 9))))
        p["font"] = FONTS[int(rng.integers(0, len(FONTS)))]
        p["scale"] = rng.uniform(0.5, 2.5)
    return kind, p


def _pts(xy: np.ndarray) -> np.ndarray:
    """Float vertices -> int32 1/16-px fixed point (shift=4), as cv2's drawing functions take them."""
    return np.rint(np.asarray(xy, dtype=np.float64) * 16).astype(np.int32).reshape(-1, 1, 2)


def _draw_clutter(canvas: np.ndarray, kind: str, p: dict[str, Any]) -> None:
    """Draw one clutter element into the uint8 ``canvas`` (anti-aliased, integer rasteriser)."""
    import cv2

    aa, shift = cv2.LINE_AA, 4
    c, s = math.cos(p["angle"]), math.sin(p["angle"])
    u, v = np.array([c, s]), np.array([-s, c])  # the element's axes
    o = np.array([p["cx"], p["cy"]])
    a, b, t = p["size"], p["size2"], p["thick"]
    g = int(p["grey"])
    if kind == "line":
        q = _pts([o - a * 2 * u, o + a * 2 * u]).reshape(-1, 2)
        cv2.line(canvas, tuple(q[0]), tuple(q[1]), g, t, aa, shift)
    elif kind in ("rectangle", "outline"):
        quad = _pts([o - a / 2 * u - b / 2 * v, o + a / 2 * u - b / 2 * v, o + a / 2 * u + b / 2 * v,
                     o - a / 2 * u + b / 2 * v])
        if kind == "rectangle":
            cv2.fillPoly(canvas, [quad], g, aa, shift)
        else:
            cv2.polylines(canvas, [quad], True, g, t + 1, aa, shift)
    elif kind == "l_corner":
        # A filled L: two bars of width ww meeting at a corner with the given opening.
        ww = 2.0 + 2 * t
        d2 = np.array([math.cos(p["angle"] + p["opening"]), math.sin(p["angle"] + p["opening"])])
        bar1 = [o, o + a * u, o + a * u + ww * _perp(u, d2), o + ww * _perp(u, d2)]
        bar2 = [o, o + b * d2, o + b * d2 + ww * _perp(d2, u), o + ww * _perp(d2, u)]
        cv2.fillPoly(canvas, [_pts(bar1)], g, aa, shift)
        cv2.fillPoly(canvas, [_pts(bar2)], g, aa, shift)
    elif kind == "t_junction":
        # A bar and a stem ending on its middle; different greys make a T-junction.
        ww = 2.0 + 2 * t
        cs, sn = math.cos(p["slant"]), math.sin(p["slant"])
        stem_dir = cs * v + sn * u
        bar = [o - a * u, o + a * u, o + a * u + ww * v, o - a * u + ww * v]
        stem = [o + ww * v - ww / 2 * u, o + ww * v + ww / 2 * u, o + ww * v + ww / 2 * u + b * stem_dir,
                o + ww * v - ww / 2 * u + b * stem_dir]
        cv2.fillPoly(canvas, [_pts(bar)], g, aa, shift)
        cv2.fillPoly(canvas, [_pts(stem)], int(p["grey2"]), aa, shift)
    elif kind == "edge":
        # A big polygon: straight step edges (and its obtuse corners) across the frame.
        big = 4 * max(canvas.shape)
        poly = [o - big * u, o + big * u, o + big * u + big * v, o + a * u + b * v / 4, o - big * u + big * v]
        cv2.fillPoly(canvas, [_pts(poly)], g, aa, shift)
    elif kind == "split_disc":
        # A disc in two halves of different grey: one diameter (T-junctions at the rim), no X.
        r = max(6.0, a / 4)
        ctr = tuple(int(x) for x in _pts([o]).reshape(2))
        ax = (int(round(r * 16)), int(round(r * 16)))
        deg = math.degrees(p["angle"])
        cv2.ellipse(canvas, ctr, ax, deg, 0, 180, g, -1, aa, shift)
        cv2.ellipse(canvas, ctr, ax, deg, 180, 360, int(p["grey2"]), -1, aa, shift)
    elif kind == "text":
        org = (int(np.floor(p["cx"])), int(np.floor(p["cy"])))
        cv2.putText(canvas, p["text"], org, p["font"], float(p["scale"]), g, max(1, t // 2), aa)
    else:  # pragma: no cover - kinds are fixed by the version
        raise ValueError(kind)


def _perp(d: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """The unit normal of direction d on the side of ``toward``."""
    n = np.array([-d[1], d[0]])
    return n if n[0] * toward[0] + n[1] * toward[1] >= 0 else -n


def write_manifest() -> str:
    """Regenerate datasets/secchi-frames/v1.json (python -m markerbench.datasets.synthetic.secchi_frames)."""
    path = manifest_path(SecchiFrames)  # type: ignore[arg-type]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(SecchiFrames().manifest(), indent=2) + "\n")
    return str(path)


if __name__ == "__main__":
    print(write_manifest())
