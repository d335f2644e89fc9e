"""Built-in datasets, registered through the same hook as any plugin's."""

from __future__ import annotations

from .hookspecs import hookimpl
from .synthetic.datasets import SyntheticEasy, SyntheticMedium


@hookimpl
def register_datasets() -> list[type]:
    return [SyntheticEasy, SyntheticMedium]
