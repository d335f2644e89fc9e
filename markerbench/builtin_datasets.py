"""Built-in datasets, registered through the same hook as any plugin's."""

from __future__ import annotations

from .hookspecs import hookimpl
from .synthetic.datasets import SyntheticEasy, SyntheticMedium
from .synthetic.hard_datasets import SyntheticBayer, SyntheticHard
from .synthetic.controlled import SyntheticControlled
from .synthetic.store_separation import StoreSeparation
from .synthetic.charuco_frames import CharucoSynthetic
from .synthetic.secchi_frames import SecchiFrames


@hookimpl
def register_datasets() -> list[type]:
    return [SyntheticEasy, SyntheticMedium, SyntheticHard, SyntheticBayer, SyntheticControlled, SecchiFrames,
            CharucoSynthetic, StoreSeparation]
