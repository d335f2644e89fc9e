"""Every detector of this plugin passes markerbench's detector contract."""

import pytest

from markerbench.testing import CHECKS, run_checks
from markerbench.testing.checks import run_check

import markerbench_opencv

NAMES = sorted(cls.name for cls in markerbench_opencv.register_detectors())


def test_plugin_offers_the_classical_detectors():
    assert {"harris", "shi-tomasi", "sift", "corner-subpix", "corner-subpix-oracle"} <= set(NAMES)


@pytest.mark.parametrize("check", sorted(CHECKS))
@pytest.mark.parametrize("name", NAMES)
def test_contract(name, check):
    cls = {c.name: c for c in markerbench_opencv.register_detectors()}[name]
    res = run_check(check, cls)
    assert res.passed, f"{name}: {check}: {res.message}"
