"""``DetectorContract``: subclass it in a plugin's tests to run every contract check.

    from markerbench.testing import DetectorContract

    class TestMyDetector(DetectorContract):
        detector_name = "my-detector"      # looked up through the plugin registry
        # or: def make_detector(self): return MyDetector(window=5)
"""

from __future__ import annotations

from typing import Any, ClassVar

from markerbench.detector import Detector
from markerbench.testing.checks import run_check


class DetectorContract:
    detector_name: ClassVar[str] = ""
    detector_options: ClassVar[dict[str, Any]] = {}

    def make_detector(self) -> Detector:
        from markerbench import get_detector

        return get_detector(self.detector_name, **self.detector_options)

    def _assert(self, check: str) -> None:
        res = run_check(check, self.make_detector)
        assert res.passed, f"{self.detector_name or type(self).__name__}: {check}: {res.message}"

    def test_marker_found(self) -> None:
        self._assert("marker_found")

    def test_blank_and_constant(self) -> None:
        self._assert("blank_and_constant")

    def test_tiny_images(self) -> None:
        self._assert("tiny_images")

    def test_finite_on_noise(self) -> None:
        self._assert("finite_on_noise")

    def test_coordinate_convention(self) -> None:
        self._assert("coordinate_convention")

    def test_determinism(self) -> None:
        self._assert("determinism")

    def test_batch_equals_single(self) -> None:
        self._assert("batch_equals_single")

    def test_input_untouched(self) -> None:
        self._assert("input_untouched")
