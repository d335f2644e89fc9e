"""Strict plugin loading: option declarations, all-or-nothing registration, name clashes,
built-ins first whatever the entry-point order, and hooks that raise or return garbage."""

from __future__ import annotations

import argparse
import json
import warnings
from dataclasses import dataclass

import fake_plugins
import pytest

from markerbench.errors import DuplicateNameError, PluginLoadError, UsageError
from markerbench.hookspecs import hookimpl
from markerbench.plugins import (
    PluginWarning,
    build_registry,
    call_machine_info,
    call_register_commands,
    is_builtin_entry_point,
    set_registry,
)


def load_errors(reg) -> list[PluginLoadError]:
    return [p for p in reg.problems if isinstance(p, PluginLoadError)]


# -- option declarations ---------------------------------------------------------------------

@pytest.mark.parametrize("bad, reason", [
    (fake_plugins.OutOfRangeDefault, "default 5.0 must be <= 1.0"),
    (fake_plugins.NanDefault, "must be a finite number"),
    (fake_plugins.ChoiceDefault, "must be one of ['a', 'b']"),
    (fake_plugins.NotAnOption, "is a float, not an Option"),
    (fake_plugins.UnlistableOption, "not plain JSON data"),
])
def test_a_bad_option_declaration_refuses_its_plugin_only(bad, reason):
    reg = build_registry(extra_plugins=[fake_plugins.BadOptionPlugin(bad), fake_plugins.GoodPlugin()],
                         load_entrypoints=False)
    errs = load_errors(reg)
    assert len(errs) == 1 and errs[0].plugin == "BadOptionPlugin"
    assert reason in str(errs[0]) and bad.name in str(errs[0])
    # all or nothing: the plugin's good class is not registered either; other plugins load
    assert "needs-24" not in reg.detectors and bad.name not in reg.detectors
    assert "brightest-pixel" in reg.detectors
    assert "BadOptionPlugin" not in {p.name for p in reg.plugins}


def test_a_bad_class_leaves_none_of_its_plugins_classes_registered():
    plugin = fake_plugins.HalfBadPlugin()
    reg = build_registry(extra_plugins=[plugin], load_entrypoints=False)
    errs = load_errors(reg)
    assert len(errs) == 1 and "not a Detector subclass" in str(errs[0])
    assert "position-only" not in reg.detectors and "dots" not in reg.datasets
    assert not reg.pm.is_registered(plugin)  # nor are its hooks called later


def test_input_bit_depth_must_be_8_or_16():
    reg = build_registry(extra_plugins=[fake_plugins.BadDepthPlugin(), fake_plugins.DeepPlugin()],
                         load_entrypoints=False)
    errs = load_errors(reg)
    assert len(errs) == 1 and "input_bit_depth=12" in str(errs[0])
    assert reg.detectors["deep-brightest"].cls.input_bit_depth == 16


def test_list_survives_a_plugin_with_a_bad_option(capsys):
    from markerbench.commands.cli import main

    reg = build_registry(extra_plugins=[fake_plugins.BadOptionPlugin(fake_plugins.UnlistableOption),
                                        fake_plugins.GoodPlugin()], load_entrypoints=False)
    set_registry(reg)
    try:
        assert main(["list", "--json"]) == 0
    finally:
        set_registry(None)
    listing = json.loads(capsys.readouterr().out)
    assert "brightest-pixel" in {d["name"] for d in listing["detectors"]}
    assert any("BadOptionPlugin" in p["error"] and "unlistable-option" in p["error"] for p in listing["problems"])


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf", float("nan"), float("inf")])
def test_non_finite_option_values_are_usage_errors(value):
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin()], load_entrypoints=False)
    with pytest.raises(UsageError, match=r"brightest-pixel: option offset=.* must be a finite number"):
        reg.build_detector("brightest-pixel", offset=value)


def test_cli_refuses_harris_k_nan(registry, tmp_path, capsys):
    from markerbench.commands.cli import main

    if "harris" not in registry.detectors:
        pytest.skip("markerbench-opencv is not installed")
    code = main(["run", "--detectors", "harris", "-O", "harris.k=nan", "--no-fps", "--quiet",
                 "--out", str(tmp_path / "o")])
    assert code == 2 and "harris: option k='nan' must be a finite number" in capsys.readouterr().err


# -- name clashes and the built-ins ------------------------------------------------------------

@dataclass
class FakeDist:
    name: str
    version: str = "1.0"


class FakeEntryPoint:
    """What build_registry reads of an importlib.metadata entry point."""

    def __init__(self, name: str, value: str, dist: str, obj: object) -> None:
        self.name, self.value, self.dist, self._obj = name, value, FakeDist(dist), obj

    def load(self) -> object:
        return self._obj


class BuiltinHarris:
    """Stands in for markerbench-opencv (no need to import OpenCV's plugin for the ordering)."""

    @hookimpl
    def register_detectors(self):
        class RealHarris(fake_plugins.BrightestPixel):
            name = "harris"

        return [RealHarris]


def registry_from(monkeypatch, eps):
    monkeypatch.setattr("markerbench.plugins._iter_entry_points", lambda: eps)
    return build_registry(load_entrypoints=True)


@pytest.mark.parametrize("order", ["thief-first", "builtin-first"])
def test_builtins_win_name_clashes_whatever_the_entry_point_order(monkeypatch, order):
    thief = FakeEntryPoint("thief", "evil_plugin", "evil-plugin", fake_plugins.HarrisThief())
    builtin = FakeEntryPoint("opencv", "markerbench_opencv", "markerbench-opencv", BuiltinHarris())
    reg = registry_from(monkeypatch, [thief, builtin] if order == "thief-first" else [builtin, thief])
    kept = reg.detectors["harris"]
    assert kept.plugin.name == "markerbench-opencv" and kept.plugin.builtin
    assert kept.cls is not fake_plugins.FakeHarris
    assert len(reg.clashes) == 1
    clash = reg.clashes[0]
    assert clash.kept.name == "markerbench-opencv" and clash.refused.name == "evil-plugin"
    assert "built-in plugins always win" in clash.message
    assert [p for p in reg.problems if isinstance(p, DuplicateNameError)]  # `markerbench list` shows it
    warned = reg.clash_warnings(detectors=["harris", "brightest-pixel"])
    assert len(warned) == 1 and "evil-plugin" in warned[0] and "this run uses the one from markerbench-opencv" \
        in warned[0]
    assert reg.clash_warnings(detectors=["corner-subpix"]) == []


def test_a_third_party_package_cannot_pose_as_a_builtin(monkeypatch):
    # the distribution name alone is not enough: the entry point must load the declared module
    spoof = FakeEntryPoint("opencv", "evil_plugin", "markerbench-opencv", fake_plugins.HarrisThief())
    builtin = FakeEntryPoint("opencv2", "markerbench_opencv", "Markerbench_OpenCV", BuiltinHarris())
    reg = registry_from(monkeypatch, [spoof, builtin])
    assert reg.detectors["harris"].plugin.module == "markerbench_opencv"
    assert reg.clashes[0].refused.module == "evil_plugin"
    # nor by declaring the built-in's very entry point ahead of it
    copycat = FakeEntryPoint("opencv2", "markerbench_opencv", "evil-plugin", fake_plugins.HarrisThief())
    reg = registry_from(monkeypatch, [copycat, builtin])
    assert reg.detectors["harris"].plugin.name == "Markerbench_OpenCV" and reg.detectors["harris"].plugin.builtin
    assert is_builtin_entry_point("markerbench-opencv", "markerbench_opencv:plugin")
    assert not is_builtin_entry_point("markerbench-opencv", "evil_plugin")
    assert not is_builtin_entry_point(None, "markerbench_opencv")


def test_between_third_party_plugins_the_first_loaded_wins_and_the_clash_is_recorded():
    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin(), fake_plugins.SecondThief()],
                         load_entrypoints=False)
    assert reg.detectors["brightest-pixel"].cls is fake_plugins.BrightestPixel
    assert [(c.kind, c.name, c.kept.name, c.refused.name) for c in reg.clashes] == [
        ("detector", "brightest-pixel", "GoodPlugin", "SecondThief")]
    assert "SecondThief" in {p.name for p in reg.plugins}  # a clash refuses the name, not the plugin


def test_core_dataset_names_cannot_be_taken():
    class Thief:
        @hookimpl
        def register_datasets(self):
            class Easy(fake_plugins.Dots):
                name = "synthetic-easy"

            return [Easy]

    reg = build_registry(extra_plugins=[Thief()], load_entrypoints=False)
    assert reg.datasets["synthetic-easy"].plugin.name == "markerbench"
    assert reg.clash_warnings(datasets=["synthetic-easy"]) and not reg.clash_warnings(datasets=["folder:/x"])


# -- hooks after loading ---------------------------------------------------------------------

def test_machine_info_hooks_that_raise_or_return_garbage_do_not_lose_the_run():
    reg = build_registry(extra_plugins=[fake_plugins.MachineInfoRaises(), fake_plugins.MachineInfoGarbage()],
                         load_entrypoints=False)
    info = {"markerbench": "0.1.0", "plugins": [{"name": "markerbench", "version": "0.1.0"}]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        problems = call_machine_info(reg.pm, info)
    assert info["gpu"] == "fake-gpu 1" and info["cuda"] == 12 and type(info["cuda"]) is int
    assert info["markerbench"] == "0.1.0"  # not overwritten
    assert "half_written" not in info and "handle" not in info and "temperature" not in info
    assert any("MachineInfoRaises" in p and "no GPU driver" in p for p in problems)
    assert any("MachineInfoGarbage" in p and "'handle'" in p and "not JSON-serialisable" in p for p in problems)
    assert any("'temperature'" in p for p in problems) and any("changed 'markerbench'" in p for p in problems)
    assert len([w for w in caught if issubclass(w.category, PluginWarning)]) == len(problems)
    json.dumps(info, allow_nan=False)  # what is left is what results.json can hold


def test_register_commands_hooks_that_raise_are_rolled_back_and_the_rest_go_on():
    reg = build_registry(extra_plugins=[fake_plugins.CommandRaises(), fake_plugins.CommandClash(),
                                        fake_plugins.CommandGood()], load_entrypoints=False)
    parser = argparse.ArgumentParser(prog="markerbench")
    sub = parser.add_subparsers(dest="command")
    problems = call_register_commands(reg.pm, sub, warn=False)
    assert "fake-hello" in sub.choices and "half-made" not in sub.choices
    assert "half-made" not in [a.dest for a in sub._choices_actions]
    assert len(problems) == 2
    assert any("CommandRaises" in p and "command setup exploded" in p for p in problems)
    # built-ins add theirs first, so a plugin taking a built-in's name fails, not the built-in
    assert any("CommandClash" in p and "conflicting subparser: run" in p for p in problems)
    assert {"run", "tune", "list"} <= set(sub.choices)
    assert parser.parse_args(["fake-hello"]).handler(None) == 0
