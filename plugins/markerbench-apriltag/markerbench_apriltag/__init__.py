"""markerbench-apriltag: AprilTag 3 tag corners (through apriltag-python) for markerbench.

Registered through the ``markerbench`` entry point ``apriltag = "markerbench_apriltag"``.
"""

from __future__ import annotations

from markerbench import hookimpl

__version__ = "0.1.0"


@hookimpl
def register_detectors() -> list[type]:
    """Return the detector classes of this plugin: the frame detector ``apriltag``."""
    from .detector import AprilTag

    return [AprilTag]
