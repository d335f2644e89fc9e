"""Every subcommand's --help: an example that parses, and the shared flags spelled alike."""

from __future__ import annotations

import argparse
import re
import shlex

import pytest

from markerbench.commands import COMMAND_MODULES
from markerbench.commands.argtypes import positive_int
from markerbench.commands.cli import build_parser
from markerbench.commands.common import BASELINE_RULE, EXAMPLES_HEADING, example_lines

BUILTIN = ["list", "run", "report", "compare", "reference", "tune", "sweep", "track", "check-plugin"]


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


PARSER = build_parser()
COMMANDS = _subcommands(PARSER)


def test_builtins_come_first_in_the_documented_order():
    assert len(COMMAND_MODULES) == len(BUILTIN)
    assert list(COMMANDS)[:len(BUILTIN)] == BUILTIN


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_subcommand_has_examples_that_parse(name):
    sub = COMMANDS[name]
    examples = example_lines(sub.epilog)
    if not examples and name not in BUILTIN:
        # A plugin's command: its examples are the plugin's to write (argparse epilog).
        pytest.xfail(f"plugin command {name!r} has no example in its --help yet")
    assert 1 <= len(examples) <= 3, sub.epilog
    assert sub.formatter_class is argparse.RawDescriptionHelpFormatter or name not in BUILTIN
    assert EXAMPLES_HEADING in sub.format_help()
    for example in examples:
        argv = shlex.split(example)
        assert argv[0] == "markerbench"
        build_parser().parse_args(argv[1:])  # exits 2 on an example that does not parse


@pytest.mark.parametrize("flag, same", [
    ("--quiet", lambda a: (tuple(a.option_strings), a.default, a.nargs)),
    ("--baseline", lambda a: (a.default, a.metavar, a.help.endswith(f"(default: {BASELINE_RULE})"))),
    ("--out", lambda a: (a.type.__name__, a.metavar)),
    ("--threads", lambda a: (a.type, a.metavar)),
    ("--seed", lambda a: (a.type, a.default, a.help)),
    ("--n", lambda a: (a.type, a.metavar)),
    ("--detectors", lambda a: (a.metavar,)),
])
def test_a_shared_flag_is_the_same_everywhere(flag, same):
    found = {name: next(a for a in COMMANDS[name]._actions if flag in a.option_strings)
             for name in BUILTIN if any(flag in a.option_strings for a in COMMANDS[name]._actions)}
    assert len(found) >= 2, found
    assert len({same(a) for a in found.values()}) == 1, {n: same(a) for n, a in found.items()}


def test_flags_of_the_same_thing_and_their_types():
    quiet = {n for n in BUILTIN if any("--quiet" in a.option_strings for a in COMMANDS[n]._actions)}
    assert {"run", "reference", "sweep", "tune", "track", "compare"} <= quiet
    baseline = {n for n in BUILTIN if any("--baseline" in a.option_strings for a in COMMANDS[n]._actions)}
    assert {"run", "reference", "compare"} <= baseline
    n = next(a for a in COMMANDS["run"]._actions if "--n" in a.option_strings)
    assert n.type is positive_int


@pytest.mark.parametrize("argv, dest, value, old", [
    (["compare", "a", "b", "--baseline-detector", "harris"], "baseline", "harris", "--baseline-detector"),
    (["track", "clip.mp4", "--detector", "charuco"], "detectors", "charuco", "--detector"),
    (["track", "clip.mp4", "--detectors", "charuco", "--no-progress"], "quiet", True, "--no-progress"),
])
def test_former_spellings_still_work_and_warn(capsys, argv, dest, value, old):
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    err = capsys.readouterr().err
    assert err.strip() == f"markerbench: warning: {old} is deprecated; use {'--' + dest}"
    assert not re.search(rf"{old}(?![-\w])", COMMANDS[argv[0]].format_help())  # hidden from --help


def test_track_still_requires_its_detectors(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["track", "clip.mp4"])
    assert exc.value.code == 2 and "--detectors" in capsys.readouterr().err
