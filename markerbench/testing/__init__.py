"""Test kit for plugin authors: the detector contract as a test class and as checks."""

from markerbench.testing.checks import CHECKS, CheckResult, frame_scene, marker_images, run_checks
from markerbench.testing.contract import DetectorContract

__all__ = ["CHECKS", "CheckResult", "DetectorContract", "frame_scene", "marker_images", "run_checks"]
