"""Where markerbench finds its data folder.

The data folder holds the dataset manifests (``<name>/v<version>.json``), the photos the
negatives are cropped from (``negatives/``) and the committed real datasets (``real/``).
It is package data, ``markerbench/data/``, found through :mod:`importlib.resources`, so a
wheel, an sdist build and an editable checkout all find it the same way; ``$MARKERBENCH_DATA``
replaces it with another folder of the same layout.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from markerbench.errors import DatasetError

ENV_VAR = "MARKERBENCH_DATA"
PACKAGE = "markerbench"
SUBDIR = "data"

_REINSTALL = ("reinstall markerbench (pip install --force-reinstall markerbench, or pip install -e . in a "
              "checkout of its repository)")


def packaged_data_dir() -> Path:
    """``markerbench/data/`` where the installed package lies (it may not exist in a broken install)."""
    root = resources.files(PACKAGE) / SUBDIR
    # Datasets read files by path (OpenCV, folder datasets), so the data must be a real folder:
    # wheels install unpacked; only a zipped markerbench (zipimport) gives something else.
    if not isinstance(root, Path):
        raise DatasetError(f"markerbench is imported from an archive ({root}); its data folder needs a normal "
                           f"install (pip install markerbench), or set {ENV_VAR} to a data folder")
    return root


def data_dir() -> Path:
    """The data folder: ``$MARKERBENCH_DATA`` if set, else the package's ``markerbench/data/``.

    DatasetError names the missing folder and how to get it.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        candidate = Path(env)
        if not candidate.is_dir():
            raise DatasetError(f"{ENV_VAR}={env} is not a folder: point it at a markerbench data folder (the "
                               f"layout of markerbench/data/: manifests, negatives/, real/) or unset it to use "
                               f"the installed one")
        return candidate
    candidate = packaged_data_dir()
    if not candidate.is_dir():
        raise DatasetError(f"markerbench's data folder {candidate} is missing (the dataset manifests, the "
                           f"negatives' photos and the real datasets are installed with the package): "
                           f"{_REINSTALL}, or set {ENV_VAR} to a data folder")
    return candidate

