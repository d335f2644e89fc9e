"""Regenerate the committed manifests of the synthetic patch datasets (``datasets/<name>/v<version>.json``).

Run ``python -m markerbench.datasets.synthetic.manifests`` after a change that alters a
dataset's bytes (and bump its version); the tests pin the checksums these files hold.
"""

from __future__ import annotations

import json
from pathlib import Path

from markerbench.datasets.synthetic.datasets import SyntheticEasy, SyntheticMedium, manifest_path
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard


def write_manifests() -> list[Path]:
    """Regenerate datasets/<name>/v<version>.json of every synthetic dataset (run: python -m markerbench.datasets.synthetic.manifests)."""
    written = []
    for cls in (SyntheticEasy, SyntheticMedium, SyntheticHard, SyntheticBayer):
        path = manifest_path(cls)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(cls().manifest(), indent=2) + "\n")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_manifests():
        print(p)
