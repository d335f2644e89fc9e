"""Shared fixtures: registries built explicitly, and a temporary third-party plugin install."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from markerbench.plugins import build_registry, set_registry

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))


@pytest.fixture
def registry():
    """A registry with the installed plugins plus the test plugins, made process-wide."""
    import fake_plugins

    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin()])
    set_registry(reg)
    yield reg
    set_registry(None)


def write_dist_info(site: Path, dist: str, version: str, entry_points: dict[str, str]) -> None:
    """Make ``site`` look like an installed distribution declaring markerbench entry points."""
    info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = ["[markerbench]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")


@pytest.fixture
def plugin_site(tmp_path):
    """A site folder with the example third-party plugin and a broken one 'installed'."""
    site = tmp_path / "site"
    site.mkdir()
    write_dist_info(site, "markerbench-example", "0.1.0", {"example": "markerbench_example"})
    write_dist_info(site, "markerbench-broken", "9.9", {"broken": "markerbench_broken_module"})
    (site / "markerbench_broken_module.py").write_text("raise ImportError('this plugin is broken on purpose')\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(TESTS / "example_plugin"), env.get("PYTHONPATH", "")])
    return site, env
