"""``synthetic-controlled``: 24x24 patches whose nuisances are set by options (for sweeps).

Every random draw is the same whatever the options: the same seed gives the same
positions, radii, grey levels, tilt axes, negatives and unit noise at every setting, so a
sweep's curves differ only by the nuisance moved (common random numbers). Per positive:

* centre uniform as in ``synthetic-easy``; a circular Secchi disk of radius
  U(8, 30) px x ``scale``, its quadrant lines at ``angle`` degrees from the pixel axes;
* ``perspective``: the marker plane tilted by that many degrees about a random in-plane
  axis, i.e. the homography's affine part at the marker centre (foreshortening by
  cos(tilt) across the axis), rendered exactly by the box-filter renderer;
* grey levels drawn as in ``synthetic-easy``, then ``contrast`` scales every level's
  distance from the mid grey (dark + bright) / 2.

Negatives are ``synthetic-easy``'s (photo crops and constant images, same layout: sample
i holds a marker iff i is even). Then every image, positive or negative (so neither is
a cue), is blurred by a Gaussian of sigma ``blur`` px (reflecting borders, float64) and
gets Gaussian noise of sigma ``noise`` grey levels; clipped to 0..255 and rounded.
"""

from __future__ import annotations

import json
from typing import Any, ClassVar, Mapping

import numpy as np

from markerbench.dataset import SPLITS, Chunk, block_rng
from markerbench.options import Option
from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.datasets import BLOCK_SIZE, CONSTANT_FRACTION, KIND_CONSTANT, KIND_PHOTO, _SyntheticPatches, checksums
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.negatives import crop_photos
from markerbench.datasets.synthetic.render import render_batch

RADIUS = (8.0, 30.0)  # px, before ``scale``

#: The nuisance options, each with its nominal (default) value; ``markerbench sweep --vary``.
NUISANCES: dict[str, Option] = {
    "blur": Option(0.0, "Gaussian blur sigma in px, every image", float, low=0.0, high=10.0),
    "noise": Option(0.0, "Gaussian noise sigma in grey levels, every image", float, low=0.0, high=128.0),
    "scale": Option(1.0, "marker radius factor (radius U(8, 30) px x scale)", float, low=0.05, high=4.0),
    "angle": Option(22.5, "quadrant lines' angle from the pixel axes, degrees", float, low=-360.0, high=360.0),
    "contrast": Option(1.0, "factor on the marker's grey-level distances from its mid grey", float, low=0.0,
                       high=2.0),
    "perspective": Option(0.0, "tilt of the marker plane in degrees (foreshortening across a random axis)",
                          float, low=0.0, high=85.0),
}


def gaussian_blur(images: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of (B, H, W) float images, reflecting borders, in float64.

    Taps out to 3 sigma (at least 1), weights normalised to sum 1; a fixed sum order so
    the same input gives the same bytes on every machine.
    """
    if sigma <= 0:
        return images
    r = max(1, int(np.ceil(3 * sigma)))
    taps = np.arange(-r, r + 1, dtype=np.float64)
    w = np.exp(-0.5 * (taps / sigma) ** 2)
    w /= w.sum()
    x = images.astype(np.float64)
    for axis in (1, 2):
        pad = [(0, 0)] * 3
        pad[axis] = (r, r)
        xp = np.pad(x, pad, mode="symmetric")
        n = x.shape[axis]
        out = np.zeros_like(x)
        for k, wk in enumerate(w):
            out += wk * np.take(xp, np.arange(k, k + n), axis=axis)
        x = out
    return x.astype(images.dtype)


class SyntheticControlled(_SyntheticPatches):
    """Patches with set blur, noise, scale, angle, contrast and perspective (the sweep dataset)."""

    name: ClassVar[str] = "synthetic-controlled"
    description: ClassVar[str] = ("24x24 Secchi-disk patches with nuisances set by options (blur, noise, scale, "
                                  "angle, contrast, perspective); half negatives")
    options: ClassVar[Mapping[str, Option]] = NUISANCES
    distribution: ClassVar[dict[str, Any]] = {
        "position": list(dist.EASY["position"]), "radius": list(RADIUS),
        "dark": list(dist.EASY["dark"]), "bright_minus_dark": list(dist.EASY["bright_minus_dark"]),
        "background_minus_dark": list(dist.EASY["background_minus_dark"]), "tilt_axis_deg": [0.0, 180.0],
        "nuisances": {k: o.default for k, o in NUISANCES.items()},
    }

    def _block(self, split: str, k: int, count: int) -> Chunk:
        c = self.config
        rng = block_rng(self.seed, split, k)
        h, w = self.shape
        half = BLOCK_SIZE // 2
        e = dist.EASY
        # Fixed draw order, independent of the options: kinds, markers, crops, constants, noise.
        constant = rng.random(half) < CONSTANT_FRACTION
        x = rng.uniform(*e["position"], half) + dist.EDGE_TO_CENTRE
        y = rng.uniform(*e["position"], half) + dist.EDGE_TO_CENTRE
        radius = rng.uniform(*RADIUS, half) * c["scale"]
        dark = rng.uniform(*e["dark"], half)
        bright = dark + rng.uniform(*e["bright_minus_dark"], half)
        background = dark + rng.uniform(*e["background_minus_dark"], half)
        axis = rng.uniform(0.0, 180.0, half)
        crops, photo = crop_photos(rng, half, self.shape)
        level = rng.uniform(0, 255, half)
        unit_noise = rng.standard_normal((count, h, w), dtype=np.float32)

        mid = (dark + bright) / 2
        dark, bright, background = (mid + c["contrast"] * (v - mid) for v in (dark, bright, background))
        phi, theta = np.deg2rad(axis), np.deg2rad(c["angle"])
        params = MarkerParams(x=x, y=y, sx=radius, sy=radius * np.cos(np.deg2rad(c["perspective"])),
                              r1=theta - phi, r2=phi, dark=dark, bright=bright, background=background)
        n_pos, n_neg = (count + 1) // 2, count // 2
        images = np.empty((count, h, w), dtype=np.float32)
        images[0::2] = render_batch(params[:n_pos], self.shape)
        neg = crops[:n_neg]
        neg[constant[:n_neg]] = level[:n_neg][constant[:n_neg], None, None]
        images[1::2] = neg
        images = gaussian_blur(images, c["blur"])
        if c["noise"] > 0:
            images += np.float32(c["noise"]) * unit_noise
        np.clip(images, 0, 255, out=images)
        np.rint(images, out=images)

        start = k * BLOCK_SIZE
        cols = {"x": x, "y": y, "radius": radius, "dark": dark, "bright": bright, "background": background,
                "contrast": bright - dark, "tilt_axis_deg": axis}
        meta: dict[str, np.ndarray] = {}
        for key, col in cols.items():
            full = np.full(count, np.nan)
            full[0::2] = col[:n_pos]
            meta[key] = full
        for key in ("blur", "noise"):
            meta[key] = np.full(count, float(c[key]))
        for key, name in (("scale", "scale"), ("angle", "angle_deg"), ("perspective", "perspective_deg")):
            full = np.full(count, np.nan)
            full[0::2] = c[key]
            meta[name] = full
        kind = np.zeros(count, dtype=np.int8)
        kind[1::2] = np.where(constant[:n_neg], KIND_CONSTANT, KIND_PHOTO)
        meta["negative_kind"] = kind
        photo_col = np.full(count, -1, dtype=np.int16)
        photo_col[1::2] = np.where(constant[:n_neg], -1, photo[:n_neg])
        meta["photo"] = photo_col
        empty = np.zeros((0, 2))
        points = [np.array([[meta["x"][i], meta["y"][i]]]) if i % 2 == 0 else empty for i in range(count)]
        return Chunk(index=np.arange(start, start + count, dtype=np.int64), images=images.astype(np.uint8),
                     points=points, ids=None, meta=meta)

    def crlb_per_sample(self, chunk: Chunk) -> np.ndarray:
        """(B, 2) Cramér–Rao bounds on (x, y) in px, NaN for negatives.

        Model: the marker as rendered here (its affine shape, grey levels: all unknown,
        as the general nine-parameter marker, not the narrower radius/tilt/angle family);
        with ``blur`` > 0 the Gaussian blur, its sigma a tenth unknown; Gaussian noise of
        sd ``noise``; clipping and rounding (see ``markerbench.scoring.crlb``). At blur 0
        no sigma is added: the image does not depend on it to first order there.
        """
        from markerbench.scoring import crlb  # here: loading a dataset needs no scorer

        pos = chunk.has_marker
        m = {k: np.asarray(v, dtype=np.float64)[pos] for k, v in chunk.meta.items()}
        phi = np.deg2rad(m["tilt_axis_deg"])
        params = MarkerParams(x=m["x"], y=m["y"], sx=m["radius"],
                              sy=m["radius"] * np.cos(np.deg2rad(m["perspective_deg"])),
                              r1=np.deg2rad(m["angle_deg"]) - phi, r2=phi, dark=m["dark"], bright=m["bright"],
                              background=m["background"])
        theta = crlb.marker_theta(params)
        sigma = float(self.config["blur"])
        radius = None
        if sigma > 0:
            radius = max(1, int(np.ceil(3 * sigma)))  # the taps of ``gaussian_blur``
            theta = np.column_stack([theta, np.full(len(theta), sigma)])
        bounds = crlb.marker_bound(theta, float(self.config["noise"]) ** 2, self.shape, blur_radius=radius)
        return crlb.scatter_positives(len(chunk), pos, bounds)

    def manifest(self) -> dict[str, Any]:
        out = super().manifest()
        out["noise"] = {"blur": "Gaussian, sigma = option blur px, reflecting borders, every sample",
                        "pixel": "N(0, noise^2) grey levels, every sample"}
        out["options"] = {k: o.describe() for k, o in NUISANCES.items()}
        out["rendering"] = ("exact box filter (markerbench.datasets.synthetic.render); perspective as the affine part of "
                            "the tilt homography at the marker centre")
        return out


def write_manifest() -> str:
    """Regenerate datasets/synthetic-controlled/v1.json (python -m markerbench.datasets.synthetic.controlled)."""
    from markerbench.datasets.synthetic.datasets import manifest_path

    path = manifest_path(SyntheticControlled)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(SyntheticControlled().manifest(), indent=2) + "\n")
    return str(path)


__all__ = ["NUISANCES", "SyntheticControlled", "checksums", "gaussian_blur", "SPLITS"]

if __name__ == "__main__":
    print(write_manifest())
