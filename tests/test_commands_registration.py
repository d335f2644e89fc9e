"""Built-in subcommands come through the register_commands hook, exactly as a plugin's do."""

from __future__ import annotations

import argparse
import importlib

import pytest

from markerbench import hookimpl
from markerbench.commands import COMMAND_MODULES
from markerbench.commands.cli import build_parser, main
from markerbench.commands.common import add_command
from markerbench.hookspecs import PROJECT
from markerbench.plugins import build_registry, set_registry


class HelloPlugin:
    """A third-party plugin adding one subcommand."""

    @hookimpl
    def register_commands(self, subparsers):
        p = add_command(subparsers, "hello", help="say hello", examples=["markerbench hello --name you"])
        p.add_argument("--name", default="world")
        p.set_defaults(handler=lambda args: print(f"hello {args.name}") or 0)


class BrokenCommandPlugin:
    @hookimpl
    def register_commands(self, subparsers):
        subparsers.add_parser("half-added")
        raise RuntimeError("this plugin's command is broken on purpose")


def _choices(parser: argparse.ArgumentParser) -> list[str]:
    return list(next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices)


@pytest.fixture
def hello_registry():
    reg = build_registry(extra_plugins=[HelloPlugin(), BrokenCommandPlugin()], load_entrypoints=False)
    set_registry(reg)
    yield reg
    set_registry(None)


@pytest.mark.parametrize("modname", COMMAND_MODULES)
def test_each_builtin_module_is_a_registered_hookimpl(hello_registry, modname):
    module = importlib.import_module(modname)
    assert hasattr(module.register_commands, f"{PROJECT}_impl")  # marked @markerbench.hookimpl
    assert hello_registry.pm.is_registered(module)
    assert module in [i.plugin for i in hello_registry.pm.hook.register_commands.get_hookimpls()]


def test_a_plugin_command_appears_beside_the_builtins(hello_registry, capsys):
    names = _choices(build_parser(hello_registry))
    assert names[:len(COMMAND_MODULES)] == ["list", "run", "report", "compare", "reference", "tune", "sweep",
                                            "track", "check-plugin"]
    assert names[len(COMMAND_MODULES):] == ["hello"]  # the broken plugin's half-added command is gone
    err = capsys.readouterr().err
    assert "warning: plugin BrokenCommandPlugin" in err and "broken on purpose" in err
    assert main(["hello", "--name", "markers"]) == 0
    assert "hello markers" in capsys.readouterr().out
