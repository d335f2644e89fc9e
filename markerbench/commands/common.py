"""What the subcommands share: the subparser with its examples, and each common flag.

A flag that means the same thing in several subcommands is added here, once, so that
``--quiet``, ``--baseline``, ``--out``, ``--threads``, ``--seed``, ``--n``, ``-O`` and
``-D`` are spelled, defaulted and explained alike in every ``--help``. A renamed flag
keeps its former spelling as a hidden alias that prints a one-line warning.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from markerbench.commands.argtypes import positive_int
from markerbench.errors import UsageError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
#: The default of every ``--baseline`` (markerbench.running.throughput.choose_baseline).
BASELINE_RULE = "corner-subpix when it runs, else the first detector"
EXAMPLES_HEADING = "examples:"
PROG = "markerbench"


def add_command(subparsers: Any, name: str, *, help: str, examples: Sequence[str],
                description: str | None = None) -> argparse.ArgumentParser:
    """Add subcommand ``name``; its ``--help`` ends with ``examples`` (whole command lines)."""
    if not examples:
        raise ValueError(f"subcommand {name!r}: give at least one example command line")
    return subparsers.add_parser(name, help=help, description=_fill(description), epilog=examples_epilog(examples),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)


def examples_epilog(examples: Sequence[str]) -> str:
    """The epilog listing example command lines, one per line, as ``--help`` shows them."""
    return "\n".join([EXAMPLES_HEADING, *(f"  {line}" for line in examples)])


def example_lines(epilog: str | None) -> list[str]:
    """The command lines in an epilog: its lines that start with ``markerbench ``."""
    return [ln.strip() for ln in (epilog or "").splitlines() if ln.strip().startswith(PROG + " ")]


def _fill(text: str | None) -> str | None:
    """Wrap each paragraph: the raw formatter (kept for the examples) would not."""
    if not text:
        return None
    width = max(shutil.get_terminal_size().columns - 2, 40)
    return "\n\n".join(textwrap.fill(" ".join(p.split()), width) for p in text.split("\n\n"))


class DeprecatedAlias(argparse.Action):
    """A flag's former spelling: still accepted, hidden from ``--help``, warns once per use."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str, nargs: Any = None, const: Any = None,
                 **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=nargs, const=const, help=argparse.SUPPRESS, **kwargs)
        self.new = new

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{PROG}: warning: {option_string} is deprecated; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)


def add_deprecated(container: Any, old: str, new: str, dest: str, takes_value: bool = True,
                   const: Any = True) -> None:
    """Accept ``old`` as the hidden, warning spelling of ``new`` (same ``dest``)."""
    if takes_value:
        container.add_argument(old, dest=dest, action=DeprecatedAlias, new=new)
    else:
        container.add_argument(old, dest=dest, action=DeprecatedAlias, new=new, nargs=0, const=const)


def add_quiet(p: argparse.ArgumentParser, what: str = "no progress bars") -> None:
    """``-q`` / ``--quiet``: what it silences is said per subcommand."""
    p.add_argument("-q", "--quiet", action="store_true", help=what)


def add_baseline(p: argparse.ArgumentParser, what: str = "the detector throughput ratios are taken against") -> None:
    """``--baseline DETECTOR``, defaulting to the same rule everywhere (None here = the rule)."""
    p.add_argument("--baseline", default=None, metavar="DETECTOR", help=f"{what} (default: {BASELINE_RULE})")


def add_out(p: argparse.ArgumentParser, default: Path | None, what: str = "output folder",
            shown_default: str | None = None) -> None:
    """``--out PATH`` (a folder unless ``what`` says otherwise)."""
    p.add_argument("--out", type=Path, default=default, metavar="PATH",
                   help=f"{what} (default: {shown_default or default})")


def add_threads(p: argparse.ArgumentParser, default: int | None = None, what: str | None = None) -> None:
    """``--threads N``: the thread budget of OpenCV and the detectors."""
    p.add_argument("--threads", type=positive_int, default=default, metavar="N",
                   help=what or "thread budget for OpenCV and the detectors (default: the libraries' own)")


def add_seed(p: argparse.ArgumentParser) -> None:
    """``--seed N``: the dataset seed."""
    p.add_argument("--seed", type=int, default=None, metavar="N", help="dataset seed (default: the standard seed)")


def add_n(p: argparse.ArgumentParser, default: int | None, what: str) -> None:
    """``--n N``: how many samples (or frames) of the evaluated split."""
    p.add_argument("--n", type=positive_int, default=default, metavar="N", help=what)


def add_tune_n(p: argparse.ArgumentParser, default: int | None, what: str) -> None:
    """``--tune-n N``: how many tune-split samples (or frames) choose the thresholds."""
    p.add_argument("--tune-n", type=positive_int, default=default, metavar="N", help=what)


def add_detectors(p: Any, what: str, required: bool = False) -> None:
    """``--detectors NAME[,NAME...]``."""
    p.add_argument("--detectors", default=None, required=required, metavar="NAME[,NAME...]", help=what)


def add_detector_options(p: argparse.ArgumentParser, example: str = "corner-subpix.win_size=4") -> None:
    """``-O DET.KEY=VALUE`` (repeatable); read with :func:`parse_options`."""
    p.add_argument("-O", "--option", action="append", default=[], metavar="DET.KEY=VALUE",
                   help=f"a detector option, e.g. -O {example} (repeatable)")


def add_dataset_options(p: argparse.ArgumentParser) -> None:
    """``-D KEY=VALUE`` (repeatable) and ``--strict``; read with :func:`parse_dataset_options`."""
    p.add_argument("-D", "--dataset-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a dataset option, e.g. -D tune_on_test=true or -D origin=corner (repeatable)")
    p.add_argument("--strict", action="store_true",
                   help="user data (folder:, video:, real-*): stop at the first problem in the data instead of "
                        "skipping bad samples")


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """``--executor local|dask`` and ``--address HOST:PORT``."""
    p.add_argument("--executor", choices=["local", "dask"], default=None,
                   help="where accuracy passes run: local (in-process, default) or dask; timing always in-process")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="Dask scheduler to use (with --executor dask; without it a LocalCluster is started)")


def parse_options(items: Sequence[str]) -> dict[str, dict[str, str]]:
    """``-O harris.k=0.05`` -> {"harris": {"k": "0.05"}} (values coerced by each detector)."""
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        det, dot, opt = key.partition(".")
        if not (sep and dot and det and opt):
            raise UsageError(f"bad option {item!r}: expected DETECTOR.OPTION=VALUE, e.g. harris.k=0.05")
        out.setdefault(det, {})[opt] = value
    return out


def parse_dataset_options(items: Sequence[str], strict: bool = False) -> dict[str, str | bool]:
    """``-D tune_on_test=true`` -> {"tune_on_test": "true"} (values coerced by the dataset); ``--strict``."""
    out: dict[str, str | bool] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not (sep and key.strip()):
            raise UsageError(f"bad dataset option {item!r}: expected KEY=VALUE, e.g. -D tune_on_test=true")
        out[key.strip()] = value
    if strict:
        out["strict"] = True
    return out


def split_names(text: str | None) -> list[str] | None:
    """``"a, b"`` -> ["a", "b"]; None stays None (the command's default set)."""
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def command_line(args: argparse.Namespace) -> str:
    """The command as typed, recorded in results files (``main`` keeps its argv on ``args``)."""
    argv = getattr(args, "cli_argv", None) or [args.command]
    return f"{PROG} {shlex.join(argv)}"
