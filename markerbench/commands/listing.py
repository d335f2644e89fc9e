"""``markerbench list``: every detector and dataset, with the plugin providing each.

Named ``listing`` so that the module does not shadow the builtin ``list``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from markerbench.commands.common import EXIT_OK, add_command
from markerbench.hookspecs import hookimpl


@hookimpl
def register_commands(subparsers: Any) -> None:
    """Add ``list``."""
    p = add_command(subparsers, "list", help="list detectors and datasets with the plugin providing each",
                    description="Every registered detector (modes, plugin, version) and dataset, then any plugin "
                                "that failed to load, with its traceback (on stderr).",
                    examples=["markerbench list",
                              "markerbench list --json"])
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(handler=cmd_list)


def cmd_list(args: argparse.Namespace) -> int:
    """Print the registry (text or ``--json``); load problems go to stderr."""
    from markerbench.plugins import get_registry

    reg = get_registry()
    detectors = [{"name": n, "plugin": e.plugin.name, "version": e.plugin.version, "modes": sorted(e.cls.modes),
                  "oracle": e.cls.oracle, "raw_input": e.cls.raw_input, "description": e.cls.description,
                  "options": {k: o.describe() for k, o in e.cls.options.items()}}
                 for n, e in sorted(reg.detectors.items())]
    datasets = [{"name": n, "plugin": e.plugin.name, "version": e.plugin.version, "dataset_version": e.cls.version,
                 "mode": e.cls.mode, "description": e.cls.description} for n, e in sorted(reg.datasets.items())]
    problems = [{"error": str(p), "traceback": getattr(p, "traceback_text", "")} for p in reg.problems]
    if args.json:
        print(json.dumps({"detectors": detectors, "datasets": datasets, "problems": problems}, indent=2))
        return EXIT_OK
    print("Detectors:")
    for d in detectors:
        flag = " [oracle]" if d["oracle"] else ""
        print(f"  {d['name']:<24} {','.join(d['modes']):<11} {d['plugin']} {d['version']}{flag}  {d['description']}")
    print("Datasets:")
    for d in datasets:
        print(f"  {d['name']:<24} {d['mode']:<11} {d['plugin']} {d['version']} (v{d['dataset_version']})  "
              f"{d['description']}")
    for p in problems:
        print(f"Problem: {p['error']}", file=sys.stderr)
        if p["traceback"]:
            print(p["traceback"], file=sys.stderr)
    return EXIT_OK
