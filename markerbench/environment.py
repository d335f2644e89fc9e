"""What a results file records about the machine and software that produced it."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit() -> str | None:
    """The commit of the checkout markerbench runs from, with '-dirty' if modified."""
    root = Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("-dirty" if dirty else "")


def collect(threads: int | None, plugins: list[dict[str, str]], pm: Any = None) -> dict[str, Any]:
    """The ``environment`` block of results.json; plugins may add keys (``machine_info``)."""
    import cv2
    import numpy as np

    from markerbench import __version__

    info: dict[str, Any] = {
        "markerbench": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "onnxruntime": _version("onnxruntime"),
        "torch": _version("torch"),
        "cpu": cpu_name(),
        "cpu_count": os.cpu_count(),
        "threads": threads if threads is not None else cv2.getNumThreads(),
        "git_commit": git_commit(),
        "platform": platform.platform(),
        "executable": sys.executable,
        "plugins": plugins,
    }
    if pm is not None:
        from markerbench.plugins import call_machine_info

        # Each plugin separately: a raising or non-JSON hook is a warning, never a lost run.
        problems = call_machine_info(pm, info)
        if problems:
            info["plugin_warnings"] = [str(p) for p in problems]
    return info
