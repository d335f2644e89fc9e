"""Every shipped ONNX detector of this plugin passes markerbench's detector contract."""

import pytest

from markerbench.testing import CHECKS
from markerbench.testing.checks import run_check

import markerbench_hsmt4ft

CLASSES = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
NAMES = sorted(CLASSES)


def test_at_least_one_model_is_shipped():
    assert "hsmt4ft" in NAMES, "models/hsmt4ft.onnx is missing: run `markerbench train hsmt4ft` and `export`"


@pytest.mark.parametrize("check", sorted(CHECKS))
@pytest.mark.parametrize("name", NAMES)
def test_contract(name, check):
    res = run_check(check, CLASSES[name])
    assert res.passed, f"{name}: {check}: {res.message}"
