"""Built-in datasets, registered through the same hook as any plugin's."""

from __future__ import annotations

from markerbench.hookspecs import hookimpl
from markerbench.datasets.synthetic.datasets import SyntheticEasy, SyntheticMedium
from markerbench.datasets.synthetic.hard_datasets import SyntheticBayer, SyntheticHard
from markerbench.datasets.synthetic.controlled import SyntheticControlled
from markerbench.datasets.synthetic.store_separation import StoreSeparation
from markerbench.datasets.synthetic.charuco_frames import CharucoSynthetic
from markerbench.datasets.synthetic.secchi_frames import SecchiFrames
from markerbench.datasets.synthetic.vector_easy import SyntheticEasyVector


@hookimpl
def register_datasets() -> list[type]:
    return [SyntheticEasy, SyntheticMedium, SyntheticHard, SyntheticBayer, SyntheticControlled, SecchiFrames,
            CharucoSynthetic, StoreSeparation, SyntheticEasyVector]
