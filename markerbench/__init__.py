"""markerbench: compare detectors of fiducial-marker centres fairly, with plugins."""

from __future__ import annotations

__version__ = "0.1.0"

from markerbench.dataset import Chunk, Dataset, Sample
from markerbench.detector import Detections, Detector, OracleDetector
from markerbench.errors import MarkerbenchError, UsageError
from markerbench.hookspecs import hookimpl
from markerbench.options import Option

__all__ = [
    "Chunk", "Dataset", "Detections", "Detector", "MarkerbenchError", "Option", "OracleDetector",
    "Sample", "UsageError", "__version__", "get_dataset", "get_detector", "hookimpl", "run",
]


def get_detector(name: str, **options):  # noqa: ANN201 - re-exported API
    """Build the detector registered as ``name`` with keyword options."""
    from markerbench.plugins import get_registry

    return get_registry().build_detector(name, **options)


def get_dataset(name: str, seed: int | None = None, **options):  # noqa: ANN201
    """Build the dataset registered as ``name`` (``seed`` None = the standard seed)."""
    from markerbench.plugins import get_registry

    return get_registry().build_dataset(name, seed=seed, **options)


from markerbench.api import run  # noqa: E402 - after the names api itself imports from here
from markerbench import reporting as _reporting  # noqa: E402,F401 - registers the report presenter
