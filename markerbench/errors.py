"""The exceptions markerbench raises; the CLI turns them into one line and an exit code."""

from __future__ import annotations


class MarkerbenchError(Exception):
    """Base of every error markerbench raises on purpose."""


class UsageError(MarkerbenchError):
    """Bad usage or bad input: unknown names, bad option values, unwritable paths (exit 2)."""


class PluginLoadError(MarkerbenchError):
    """A plugin's entry point failed to import or register."""

    def __init__(self, plugin: str, message: str, traceback_text: str = "") -> None:
        super().__init__(f"plugin {plugin!r} failed to load: {message}")
        self.plugin = plugin
        self.traceback_text = traceback_text


class DuplicateNameError(MarkerbenchError):
    """Two plugins register the same detector or dataset name."""


class DatasetError(MarkerbenchError):
    """A dataset could not be built or read (names the file and the problem)."""


class DetectorError(MarkerbenchError):
    """A detector raised or returned garbage on a sample."""
