"""Where markerbench finds its data folder (datasets/ at the repository root)."""

from __future__ import annotations

import os
from pathlib import Path

from markerbench.errors import DatasetError


def data_dir() -> Path:
    """The datasets/ folder: ``$MARKERBENCH_DATA`` if set, else the repository's."""
    env = os.environ.get("MARKERBENCH_DATA")
    candidate = Path(env) if env else Path(__file__).resolve().parents[1] / "datasets"
    if not candidate.is_dir():
        raise DatasetError(
            f"markerbench data folder not found at {candidate}; install markerbench from its "
            "repository (pip install -e .) or set MARKERBENCH_DATA to its datasets/ folder"
        )
    return candidate
