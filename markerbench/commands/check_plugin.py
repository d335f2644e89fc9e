"""``markerbench check-plugin NAME``: the detector contract checks, for one detector or a whole plugin."""

from __future__ import annotations

import argparse
import difflib
from typing import Any

from markerbench.commands.common import EXIT_FAILED, EXIT_OK, add_command
from markerbench.errors import PluginLoadError, UsageError
from markerbench.hookspecs import hookimpl
from markerbench.running.isolation import add_isolation_arguments, isolation_from_args


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``check-plugin``."""
    p = add_command(
        subparsers, "check-plugin", help="run the detector contract checks on a detector or a plugin's detectors",
        description="Run the contract checks (coordinate convention, determinism, batch = single, ...) on a "
                    "detector, or on every detector of a plugin given by its distribution name (as pip names it). "
                    "Each check runs in a worker process: one that hangs, panics, exits or crashes fails with its "
                    "reason and the others still run. Exit 0: every check passed; 1: a check failed; 2: unknown name.",
        examples=["markerbench check-plugin corner-subpix",
                  "markerbench check-plugin markerbench-opencv --time-limit 20"])
    p.add_argument("name", metavar="NAME",
                   help="a detector name, or a plugin distribution name such as markerbench-opencv (all its detectors)")
    add_isolation_arguments(p)
    p.set_defaults(handler=cmd_check_plugin)


def cmd_check_plugin(args: argparse.Namespace) -> int:
    """One PASS/FAIL line per detector and check; exit 1 if any failed."""
    from markerbench.plugins import get_registry
    from markerbench.testing.checks import run_checks

    reg = get_registry()
    isolation = isolation_from_args(args)
    failed = 0
    for name in detectors_to_check(reg, args.name):
        # The class travels to the worker by name and is built there with its defaults, as build_detector would.
        for res in run_checks(reg.detector_entry(name).cls, isolation):
            print(f"{'PASS' if res.passed else 'FAIL'}  {name:<24} {res.name:<22} {res.message}", flush=True)
            failed += not res.passed
    print(f"{failed} failed" if failed else "all checks passed")
    return EXIT_FAILED if failed else EXIT_OK


def detectors_to_check(reg: Any, name: str) -> list[str]:
    """``[name]`` for a detector; every detector of a distribution for its name; else a UsageError with hints."""
    if name in reg.detectors:
        return [name]
    provided = sorted(n for n, e in reg.detectors.items() if e.plugin.name == name)
    if provided:
        return provided
    raise UsageError(_not_found(reg, name))


def entry_points() -> dict[str, str]:
    """Entry-point name -> distribution name, for every installed ``markerbench`` plugin."""
    from importlib import metadata

    from markerbench.plugins import ENTRY_POINT_GROUP

    return {ep.name: ep.dist.name if getattr(ep, "dist", None) else ep.name
            for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _not_found(reg: Any, name: str) -> str:
    """Why ``name`` names nothing to check, with the names that would."""
    eps = entry_points()
    failed = {p.plugin: p for p in reg.problems if isinstance(p, PluginLoadError)}
    dists = sorted({p.name for p in reg.plugins} | set(eps.values()))
    hints = (f"Plugins (distribution names): {', '.join(dists)}; entry-point names: "
             f"{', '.join(f'{ep} ({dist})' for ep, dist in sorted(eps.items())) or 'none'}; "
             "detectors: see `markerbench list`.")
    if name in failed:
        return f"{failed[name]}. {hints}"
    if name in dists:
        return f"plugin {name!r} provides no detectors. {hints}"
    if name in eps:
        return (f"{name!r} is the entry-point name of plugin {eps[name]}; check-plugin takes a detector or a "
                f"distribution name: markerbench check-plugin {eps[name]}. {hints}")
    close = difflib.get_close_matches(name, [*reg.detectors, *dists], n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return f"unknown detector or plugin {name!r}.{hint} {hints}"
