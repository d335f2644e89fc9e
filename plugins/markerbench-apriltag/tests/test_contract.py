"""The ``apriltag`` detector passes markerbench's detector contract, at its defaults and other options.

contract_scene follows the options: six tags of the configured family at known sub-pixel poses.
"""

from typing import Any, ClassVar

import markerbench_apriltag
from markerbench_apriltag.detector import AprilTag

from markerbench.testing import CHECKS, DetectorContract, run_checks


def test_plugin_offers_apriltag():
    assert [c.name for c in markerbench_apriltag.register_detectors()] == ["apriltag"]


def test_every_contract_check_passes_at_the_defaults():
    """run_checks, as `markerbench check-plugin` uses it: every check in CHECKS, none failing."""
    results = list(run_checks(AprilTag))
    assert {r.name for r in results} == set(CHECKS)
    failed = [f"{r.name}: {r.message}" for r in results if not r.passed]
    assert not failed, failed


class TestAprilTagContract(DetectorContract):
    detector_name = "apriltag"


class TestStandard41h12Contract(DetectorContract):
    """A family OpenCV lacks, with data bits outside the border square (reversed border)."""

    detector_name = "apriltag"
    detector_options: ClassVar[dict[str, Any]] = {"family": "tagStandard41h12", "max_hamming": 1}


class TestOpenCVSpelling16h5Contract(DetectorContract):
    """The family named as the aruco detectors' dictionary, full resolution, two threads."""

    detector_name = "apriltag"
    detector_options: ClassVar[dict[str, Any]] = {"family": "DICT_APRILTAG_16h5", "quad_decimate": 1.0, "nthreads": 2}


class TestBlurFullResolutionContract(DetectorContract):
    """quad_sigma at quad_decimate 1: libapriltag blurs its input in place; the input must stay untouched."""

    detector_name = "apriltag"
    detector_options: ClassVar[dict[str, Any]] = {"quad_decimate": 1.0, "quad_sigma": 0.8}
