"""The extension points of markerbench, and nothing else.

Plugins implement these with ``@markerbench.hookimpl``; see README "Writing a plugin".
"""

from __future__ import annotations

from typing import Any

import pluggy

PROJECT = "markerbench"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def register_detectors() -> list[type]:
    """Return the Detector subclasses this plugin provides."""


@hookspec
def register_datasets() -> list[type]:
    """Return the Dataset subclasses this plugin provides."""


@hookspec
def machine_info(info: dict[str, Any]) -> None:
    """Add keys to the environment recorded in every results file (update ``info``)."""


@hookspec
def register_commands(subparsers: Any) -> None:
    """Add subcommands to ``markerbench`` (argparse ``subparsers``); set ``handler=fn(args) -> int``."""
