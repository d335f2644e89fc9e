"""The ``markerbench`` command line: the root parser and ``main``.

Every subcommand, built-in or not, adds itself through the ``register_commands`` hook:
the built-in ones are the modules listed in :data:`markerbench.commands.COMMAND_MODULES`
(one file each), registered with the plugin manager like any plugin and before any.
``--help`` lists the built-ins in that tuple's order, then the plugins' commands in the
order the plugins load.

Exit codes: 0 success; 1 the run finished but a detector or check failed; 2 bad usage
or bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from markerbench import __version__
from markerbench.commands.common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, PROG
from markerbench.errors import MarkerbenchError

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main", "register_all_commands"]


class _Parser(argparse.ArgumentParser):
    """argparse exits 2 on bad usage already; this keeps the message to one line."""

    def error(self, message: str) -> None:
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{PROG}: error: {message}\n")


def build_parser(registry: Any = None) -> argparse.ArgumentParser:
    """The root parser with every subcommand of ``registry`` (default: the process-wide one)."""
    p = _Parser(prog=PROG, description="Compare detectors of fiducial-marker centres.",
                epilog=f"Run `{PROG} COMMAND --help` for a command's options and examples.")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    register_all_commands(sub, registry)
    return p


def register_all_commands(subparsers: Any, registry: Any = None) -> None:
    """Let every built-in and plugin command add itself (the ``register_commands`` hook).

    The registry calls each implementation on its own, in registration order: the
    built-ins of COMMAND_MODULES first, in that order, then the plugins. A plugin whose
    hook raises loses only its own commands; each such problem is one warning line.
    """
    from markerbench.plugins import call_register_commands, get_registry

    for problem in call_register_commands((registry or get_registry()).pm, subparsers, warn=False):
        print(f"{PROG}: warning: {problem}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand's handler, return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.cli_argv = argv  # so that results files record the command as typed
    handler = getattr(args, "handler", None)
    if handler is None:  # a plugin added a subparser without set_defaults(handler=...)
        print(f"{PROG}: error: command {args.command!r} has no handler", file=sys.stderr)
        return EXIT_USAGE
    try:
        return int(handler(args))
    except MarkerbenchError as exc:  # UsageError included: bad usage or bad input
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
