"""The patch datasets ``synthetic-hard`` (64x64, grey) and ``synthetic-bayer`` (24x24, raw RGGB).

Same conventions as ``datasets.py`` (synthetic-easy): version "1", seeded, blocks of
``BLOCK_SIZE`` drawn from ``block_rng(seed, split, k)`` alone, sample i holds a marker
iff i is even, negatives are photo crops (``negatives.py``) and, a fraction
``CONSTANT_FRACTION``, constant images; ground truth in DESIGN.md's convention (origin
at the CENTRE of the top-left pixel). Only the block generator and the manifest differ.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from markerbench.dataset import Chunk, block_rng
from markerbench.datasets.synthetic import bayer, hard
from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, CONSTANT_FRACTION, KIND_CONSTANT, KIND_PHOTO, NOISE_MAX, _SyntheticPatches, _take
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.negatives import crop_photos

_F32 = np.float32


def _lists(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _spread(cols: dict[str, np.ndarray], count: int, where: slice) -> dict[str, np.ndarray]:
    """Columns known for the samples ``where`` (0::2 or 1::2) -> length ``count``, NaN elsewhere."""
    out = {}
    for key, col in cols.items():
        full = np.full(count, np.nan)
        full[where] = col
        out[key] = full
    return out


def _negative_columns(meta: dict[str, np.ndarray], count: int, constant: np.ndarray, photo: np.ndarray) -> None:
    n_neg = count // 2
    kind = np.zeros(count, dtype=np.int8)
    kind[1::2] = np.where(constant[:n_neg], KIND_CONSTANT, KIND_PHOTO)
    meta["negative_kind"] = kind
    photo_col = np.full(count, -1, dtype=np.int16)
    photo_col[1::2] = np.where(constant[:n_neg], -1, photo[:n_neg])
    meta["photo"] = photo_col


def _chunk(k: int, count: int, images: np.ndarray, meta: dict[str, np.ndarray]) -> Chunk:
    empty = np.zeros((0, 2))
    points = [np.array([[meta["x"][i], meta["y"][i]]]) if i % 2 == 0 else empty for i in range(count)]
    start = k * BLOCK_SIZE
    return Chunk(index=np.arange(start, start + count, dtype=np.int64), images=images, points=points, ids=None,
                 meta=meta)


class SyntheticHard(_SyntheticPatches):
    """The authors' hard generator (64x64): a Secchi disk on a curved store body, glare, a
    label, a light gradient, blur, sensor noise and the Bayer round trip (``hard.py``).

    The sample is the GREY image after an RGGB mosaic, noise on the raw, and a bilinear
    demosaic, so every grey detector runs on it with the Bayer artefacts present.
    ``meta["confidence"]`` is the soft target (1 inside, linear to 0 within 4 px of the
    image edge; 0 for negatives); markers of confidence 0 still count as positives with
    their ground truth. Negatives (photo crops tinted per channel, constants) go through
    the same camera (gradient, blur, mosaic, noise, demosaic), so no degradation is a
    class cue.
    """

    name: ClassVar[str] = "synthetic-hard"
    description: ClassVar[str] = ("64x64 Secchi disks on a curved payload with glare, label, gradient, blur, "
                                  "noise, Bayer round trip; grey; half negatives")
    shape: ClassVar[tuple[int, int]] = hard.SHAPE
    distribution: ClassVar[dict[str, Any]] = _lists(hard.HARD)

    def _block(self, split: str, k: int, count: int) -> Chunk:
        """The first ``count`` samples of block ``k``; the draws do not depend on ``count``."""
        c = hard.HARD
        rng = block_rng(self.seed, split, k)
        h, w = self.shape
        half = BLOCK_SIZE // 2
        # Fixed draw order: kinds, scenes, crops, constants, negative tints, then per
        # sample gradient opacity, gradient angle, blur radius, noise sigma; then noise.
        constant = rng.random(half) < CONSTANT_FRACTION
        params, smeta = hard.sample_hard(rng, half)
        crops, photo = crop_photos(rng, half, self.shape)
        level = rng.uniform(0, 255, half)
        tint = bayer.tint_rates(rng, half)
        opacity = rng.uniform(*c["gradient_opacity"], BLOCK_SIZE)[:count]
        angle = rng.uniform(*c["gradient_angle_deg"], BLOCK_SIZE)[:count]
        blur = np.minimum(rng.lognormal(*c["blur_radius_lognormal"], BLOCK_SIZE), c["blur_radius_max"])[:count]
        sigma = np.clip(rng.normal(*c["noise_sigma_normal"], BLOCK_SIZE), *c["noise_sigma_clip"])[:count]
        noise = rng.standard_normal((count, h, w), dtype=_F32)

        n_pos, n_neg = (count + 1) // 2, count // 2
        rgb = np.empty((count, 3, h, w), dtype=_F32)
        rgb[0::2] = hard.render_scene(params[:n_pos], _take(smeta, n_pos), self.shape)
        neg = crops[:n_neg]
        neg[constant[:n_neg]] = level[:n_neg][constant[:n_neg], None, None]
        rgb[1::2] = np.clip(neg[:, None] * tint[:n_neg].astype(_F32)[:, :, None, None], 0, 255)
        images = hard.camera(rgb, dist.gradient_overlay(opacity, angle, self.shape), blur, sigma, noise)

        meta = _spread(_take(smeta, n_pos), count, slice(0, None, 2))
        meta["confidence"][1::2] = 0.0
        meta.update(_spread({"tint_red": tint[:n_neg, 0], "tint_blue": tint[:n_neg, 2]}, count, slice(1, None, 2)))
        meta.update(gradient=opacity, gradient_angle_deg=angle, blur=blur, noise=sigma)
        _negative_columns(meta, count, constant, photo)
        return _chunk(k, count, images, meta)

    def crlb_per_sample(self, chunk: Chunk) -> None:
        """None: the sample is the grey image after a noisy mosaic, rounding of the raw and a
        demosaic, so its pixel errors are correlated and signal-dependent, and the scene
        (label, glare, payload) has discrete parts; no exact Fisher model is kept."""

    def manifest(self) -> dict[str, Any]:
        out = super().manifest()
        out["rendering"] = ("marker: exact box filter (markerbench.datasets.synthetic.render) on a scene composited in "
                            "float32 RGB (markerbench.datasets.synthetic.hard)")
        out["camera"] = ["white linear light gradient (gradient, gradient_angle_deg)",
                         "Gaussian blur, sigma = radius (meta blur), taps ceil(3 sigma), borders replicated",
                         f"RGGB Bayer mosaic ({bayer.PHASE}: R at even row/even column, B at odd/odd)",
                         "Gaussian noise on the raw mosaic, sigma = meta noise (grey levels)",
                         "raw clipped to 0..255 and rounded", "bilinear demosaic (borders mirrored)",
                         "grey 0.299R + 0.587G + 0.114B, rounded to uint8 (the sample)"]
        out["noise"] = {"sigma_grey": list(hard.HARD["noise_sigma_clip"]), "pixel": "N(0, sigma^2) on the raw mosaic",
                        "applied_to": "every sample"}
        out["negatives"]["tint"] = {"red_rate_normal": list(bayer.RED_RATE_NORMAL),
                                    "blue_rate_normal": list(bayer.BLUE_RATE_NORMAL)}
        out["confidence"] = "clip(distance of the centre to the nearest image edge / 4 px, 0, 1); 0 for negatives"
        return out


class SyntheticBayer(_SyntheticPatches):
    """The easy geometry (``sample_easy``) in colour, as raw RGGB Bayer mosaics (24x24 uint8).

    Phase RGGB: ``image[i, j]`` is red where i and j are both even, blue where both are
    odd, green at (even, odd) and (odd, even) — OpenCV's ``COLOR_BayerRGGB2BGR``. Each
    region's grey level is tinted with the authors' gen_color (green = the level, red x
    N(0.92, 0.15), blue x N(0.8, 0.15), rounded and clipped) and the box-filtered colour
    image is sampled through the filter array. Negatives: photo crops and constants
    tinted per channel (red and blue gains as above) and mosaicked alike. Noise as
    synthetic-easy (U(-a, a), a ~ U(0, 2.55)) on the raw. ``raw_input`` is True, so only
    detectors that take raw Bayer input run on it.
    """

    name: ClassVar[str] = "synthetic-bayer"
    description: ClassVar[str] = "24x24 raw RGGB Bayer mosaics of tinted easy Secchi disks; half negatives"
    raw_input: ClassVar[bool] = True
    distribution: ClassVar[dict[str, Any]] = {
        **_lists(dist.EASY), "red_rate_normal": list(bayer.RED_RATE_NORMAL),
        "blue_rate_normal": list(bayer.BLUE_RATE_NORMAL)}

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        """The markers' geometry and grey levels (a hook, so a variant can redraw e.g. the background)."""
        return dist.sample_easy(rng, n)

    def _block(self, split: str, k: int, count: int) -> Chunk:
        """The first ``count`` samples of block ``k``; the draws do not depend on ``count``."""
        rng = block_rng(self.seed, split, k)
        h, w = self.shape
        half = BLOCK_SIZE // 2
        # Fixed draw order: kinds, markers, region colours (dark, bright, background),
        # crops, constants, negative tints, noise amplitudes, noise.
        constant = rng.random(half) < CONSTANT_FRACTION
        params, mmeta = self.sample_markers(rng, half)
        colours = {key: bayer.gen_color(rng, mmeta[key]) for key in ("dark", "bright", "background")}
        crops, photo = crop_photos(rng, half, self.shape)
        level = rng.uniform(0, 255, half)
        tint = bayer.tint_rates(rng, half)
        amp = rng.uniform(0, NOISE_MAX, BLOCK_SIZE)[:count]
        noise = rng.random((count, h, w), dtype=_F32)

        n_pos, n_neg = (count + 1) // 2, count // 2
        raw = np.empty((count, h, w), dtype=_F32)
        raw[0::2] = bayer.render_mosaic(params[:n_pos], colours["dark"][:n_pos], colours["bright"][:n_pos],
                                        colours["background"][:n_pos], self.shape)
        neg = crops[:n_neg]
        neg[constant[:n_neg]] = level[:n_neg][constant[:n_neg], None, None]
        gains = tint[:n_neg].astype(_F32)[:, bayer.channel_map(self.shape)]  # (n, H, W) gain of each site
        raw[1::2] = np.clip(neg * gains, 0, 255)
        noise *= 2
        noise -= 1
        noise *= amp.astype(_F32)[:, None, None]
        raw += noise
        np.clip(raw, 0, 255, out=raw)
        np.rint(raw, out=raw)

        cols = dict(_take(mmeta, n_pos))
        for key, rgb in colours.items():
            for j, ch in enumerate(hard.CHANNELS):
                cols[f"{key}_{ch}"] = rgb[:n_pos, j]
        meta = _spread(cols, count, slice(0, None, 2))
        meta.update(_spread({"tint_red": tint[:n_neg, 0], "tint_blue": tint[:n_neg, 2]}, count, slice(1, None, 2)))
        meta["noise"] = amp
        _negative_columns(meta, count, constant, photo)
        return _chunk(k, count, raw.astype(np.uint8), meta)

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray:
        """(B, 2) Cramér–Rao bounds on (x, y) in px from the raw mosaic, NaN for negatives.

        Model: the six geometry parameters and the nine recorded region colours (RGB of
        dark, bright, background), all unknown, sampled through the filter array; noise
        U(-a, a) on the raw with the recorded amplitude a, clipping and rounding.
        """
        from markerbench.scoring import crlb  # here: loading a dataset needs no scorer

        pos = chunk.has_marker
        m = chunk.meta
        colours = np.column_stack([m[name][pos] for name in crlb.MOSAIC_COLOURS])
        theta = np.column_stack([crlb.marker_theta(crlb.marker_params_from_meta(m, pos))[:, :6], colours])
        render, steps = crlb.mosaic_model(self.shape)
        bounds = crlb.model_bound(render, steps, theta, m["noise"][pos] ** 2 / 3)
        return crlb.scatter_positives(len(chunk), pos, bounds)

    def manifest(self) -> dict[str, Any]:
        out = super().manifest()
        out["rendering"] = ("exact box filter (markerbench.datasets.synthetic.render) of the dark and bright area "
                            "fractions; each raw pixel takes its own channel of the tinted colours")
        out["raw_input"] = True
        out["bayer"] = {"phase": bayer.PHASE, "red": "even row, even column", "green": "(even, odd) and (odd, even)",
                        "blue": "odd row, odd column", "opencv": "cv2.COLOR_BayerRGGB2BGR (= COLOR_BayerBG2BGR)"}
        out["noise"]["applied_to"] = "every sample, on the raw mosaic"
        out["negatives"]["tint"] = {"red_rate_normal": list(bayer.RED_RATE_NORMAL),
                                    "blue_rate_normal": list(bayer.BLUE_RATE_NORMAL)}
        return out

