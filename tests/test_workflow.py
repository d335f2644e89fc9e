"""The CI workflow file: well-formed, and the same steps as the README and .ci/run."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_workflow_is_valid_and_does_every_step():
    yaml = pytest.importorskip("yaml")
    doc = yaml.safe_load((ROOT / ".github/workflows/ci.yml").read_text())
    checker = runpy.run_path(str(ROOT / ".ci" / "workflow-local"))
    assert checker["check"](doc) == []
    steps = doc["jobs"]["test-and-benchmark"]["steps"]
    uses = [s.get("uses", "") for s in steps]
    runs = "\n".join(s.get("run", "") for s in steps)
    assert any(u.startswith("actions/checkout@") for u in uses)
    setup = next(s for s in steps if s.get("uses", "").startswith("actions/setup-python@"))
    assert str(setup["with"]["python-version"]) == "3.11"
    upload = next(s for s in steps if s.get("uses", "").startswith("actions/upload-artifact@"))
    assert upload["if"] == "always()" and upload["with"]["path"] == "reports/ci"
    assert "python -m pytest" in runs and "markerbench reference --out" in runs
    assert 'report.md" >> "$GITHUB_STEP_SUMMARY"' in runs
    assert "markerbench compare reports/reference" in runs
    # The install line is the README's test command's.
    readme = (ROOT / "README.md").read_text()
    m = re.search(r"pip install (-e \"\.\[test\]\"[^&\n]*?) && python -m pytest", readme)
    assert m and f"pip install {m.group(1).strip()}" in runs


def test_ci_run_gates_against_the_reference():
    text = (ROOT / ".ci" / "run").read_text()
    assert "markerbench reference" in text and "markerbench compare reports/reference" in text
    assert (ROOT / "reports" / "reference" / "results.json").exists()
