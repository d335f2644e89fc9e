"""``synthetic-easy-anybg`` and ``synthetic-bayer-anybg``: the background anywhere in 0..255.

synthetic-easy (the authors' easy generator) draws the background as dark + U(0, 60), so
it is always close to the dark quadrants. A net trained on it alone may lean on that: the
shipped Mixed Centroid's single pass misses the plugin contract kit's clean markers (dark
40, bright 210, background 125: 85 above dark) by a mean offset of (-0.05, -0.26) px,
while at background 90 the same markers give (-0.01, -0.09). This stream keeps every other
draw of synthetic-easy (position, semi-axes, rotations, dark, bright, negatives, noise) and
redraws the background uniformly over 0..255, so a training run can ``--mix`` it in. It is
a registered patch dataset like any other (versioned, seeded), so a detector can be
measured on it too. ``synthetic-bayer-anybg`` does the same to synthetic-bayer (the raw RGGB
mosaics Mixed Centroid Bayer trains on), whose markers share easy's grey-level draws and so
its bias.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from markerbench.datasets.synthetic import distributions as dist
from markerbench.datasets.synthetic.datasets import SyntheticEasy
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer
from markerbench.datasets.synthetic.geometry import MarkerParams

#: The background's range, grey levels (the rest of the distribution is synthetic-easy's).
BACKGROUND_RANGE = (0.0, 255.0)
#: The committed manifest (distribution and the checksums of each split's first block), as
#: the core's datasets/<name>/v<version>.json; a test pins the bytes against it.
MANIFEST_DIR = Path(__file__).resolve().parent / "dataset_manifests"


class SyntheticEasyAnyBackground(SyntheticEasy):
    """synthetic-easy with the background drawn over the whole grey range."""

    name: ClassVar[str] = "synthetic-easy-anybg"
    description: ClassVar[str] = ("24x24 grey Secchi-disk patches: synthetic-easy's markers with the background "
                                  "anywhere in 0..255 (easy: dark + 0..60); half negatives")
    distribution: ClassVar[dict[str, Any]] = {
        **SyntheticEasy.distribution, "background_minus_dark": None, "background": list(BACKGROUND_RANGE)}

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        return sample_any_background(rng, n)


class SyntheticBayerAnyBackground(SyntheticBayer):
    """synthetic-bayer (raw RGGB mosaics of tinted easy markers) with the grey background over 0..255."""

    name: ClassVar[str] = "synthetic-bayer-anybg"
    description: ClassVar[str] = ("24x24 raw RGGB Bayer mosaics of tinted easy Secchi disks with the background "
                                  "anywhere in 0..255 before tinting; half negatives")
    distribution: ClassVar[dict[str, Any]] = {
        **SyntheticBayer.distribution, "background_minus_dark": None, "background": list(BACKGROUND_RANGE)}

    @staticmethod
    def sample_markers(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
        return sample_any_background(rng, n)


def sample_any_background(rng: np.random.Generator, n: int) -> tuple[MarkerParams, dict[str, np.ndarray]]:
    """synthetic-easy's marker draws, then the background redrawn uniformly over BACKGROUND_RANGE."""
    params, meta = dist.sample_easy(rng, n)  # easy's draws first, so they stay in order
    background = rng.uniform(*BACKGROUND_RANGE, n)
    return replace(params, background=background), {**meta, "background": background}


def plugin_datasets() -> list[type]:
    return [SyntheticEasyAnyBackground, SyntheticBayerAnyBackground]


def manifest_path(cls: type) -> Path:
    return MANIFEST_DIR / f"{cls.name}-v{cls.version}.json"


def write_manifests() -> list[Path]:
    """Regenerate the committed manifests (run: python -m markerbench_hsmt4ft.datasets)."""
    written = []
    for cls in plugin_datasets():
        path = manifest_path(cls)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(cls().manifest(), indent=1) + "\n")
        tmp.replace(path)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_manifests():
        print(p)
