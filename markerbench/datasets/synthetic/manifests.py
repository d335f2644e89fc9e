"""Regenerate the committed manifests of the synthetic patch datasets (``datasets/<name>/v<version>.json``).

Run ``python -m markerbench.datasets.synthetic.manifests`` after a change that alters a
dataset's bytes (and bump its version); the tests pin the checksums these files hold.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from markerbench.datasets.synthetic.datasets import SyntheticEasy, SyntheticMedium, _SyntheticPatches, manifest_path
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard
from markerbench.datasets.synthetic.vector_easy import SyntheticEasyVector

#: The datasets whose manifests this module writes.
DATASETS: tuple[type[_SyntheticPatches], ...] = (SyntheticEasy, SyntheticMedium, SyntheticHard, SyntheticBayer,
                                                 SyntheticEasyVector)


def write_manifests(classes: Sequence[type[_SyntheticPatches]] = DATASETS) -> list[Path]:
    """Regenerate datasets/<name>/v<version>.json of each of ``classes`` (default: every one of ``DATASETS``).

    Run: ``python -m markerbench.datasets.synthetic.manifests``. Returns the paths written.
    """
    written = []
    for cls in classes:
        path = manifest_path(cls)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(cls().manifest(), indent=2) + "\n")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_manifests():
        print(p)
