"""Plugin discovery: entry points one by one, broken plugins reported, duplicates refused."""

import json
import subprocess
import sys

import pytest

import fake_plugins
from markerbench.errors import DuplicateNameError, PluginLoadError, UsageError
from markerbench.plugins import build_registry


def test_builtin_and_extra_plugins_register():
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin()], load_entrypoints=False)
    assert "brightest-pixel" in reg.detectors and "dots" in reg.datasets
    assert "synthetic-easy" in reg.datasets  # built-ins come through the same hooks
    assert reg.detectors["brightest-pixel"].plugin.name == "GoodPlugin"


def test_duplicate_names_are_refused_naming_both_plugins():
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin(), fake_plugins.DuplicatePlugin()],
                         load_entrypoints=False)
    dups = [p for p in reg.problems if isinstance(p, DuplicateNameError)]
    assert len(dups) == 1
    assert "GoodPlugin" in str(dups[0]) and "DuplicatePlugin" in str(dups[0]) and "brightest-pixel" in str(dups[0])
    assert reg.detectors["brightest-pixel"].cls is fake_plugins.BrightestPixel  # the first one stays


@pytest.mark.parametrize("plugin, text", [(fake_plugins.RaisingHookPlugin(), "hook exploded"),
                                          (fake_plugins.BadNamePlugin(), "lower-case")])
def test_a_failing_plugin_is_reported_and_the_rest_load(plugin, text):
    reg = build_registry(extra_plugins=[plugin, fake_plugins.GoodPlugin()], load_entrypoints=False)
    errs = [p for p in reg.problems if isinstance(p, PluginLoadError)]
    assert len(errs) == 1 and text in str(errs[0]) and errs[0].traceback_text
    assert "brightest-pixel" in reg.detectors


def test_unknown_names_list_known_and_suggest():
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin()], load_entrypoints=False)
    with pytest.raises(UsageError, match=r"Did you mean 'brightest-pixel'.*Known detectors"):
        reg.build_detector("brightest-pixle")
    with pytest.raises(UsageError, match="unknown option 'ofset'.*did you mean 'offset'"):
        reg.build_detector("brightest-pixel", ofset=1)
    with pytest.raises(UsageError, match="not a valid float"):
        reg.build_detector("brightest-pixel", offset="abc")


def test_third_party_plugin_via_entry_point_in_list_and_run(plugin_site, tmp_path):
    site, env = plugin_site
    out = subprocess.run([sys.executable, "-m", "markerbench", "list", "--json"], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    listing = json.loads(out.stdout)
    det = {d["name"]: d for d in listing["detectors"]}
    assert det["example-saddle"]["plugin"] == "markerbench-example" and det["example-saddle"]["version"] == "0.1.0"
    assert "harris" in det  # the built-in opencv plugin still loads beside it
    broken = [p for p in listing["problems"] if "markerbench-broken" in p["error"]]
    assert broken and "broken on purpose" in broken[0]["traceback"]

    run_dir = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "markerbench", "run", "--detectors", "example-saddle", "--n", "40",
                          "--tune-n", "40", "--timing-n", "16", "--repeats", "1", "--out", str(run_dir), "--quiet"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    doc = json.loads((run_dir / "results.json").read_text())
    row = doc["results"][0]
    assert row["detector"] == "example-saddle" and row["status"] == "ok" and row["plugin"] == "markerbench-example"
    assert {"name": "markerbench-example", "version": "0.1.0"} in doc["environment"]["plugins"]
