"""Imported by the forkserver that starts markerbench's worker processes, and only there.

The forkserver outlives the process that started it for as long as any worker lives (each
worker holds the server's "alive" pipe), so a worker whose supervisor was killed outright
(SIGKILL, an out-of-memory kill) would run on, hung detector and all. Importing this module
asks Linux to kill the server when the supervisor dies; every worker in turn asks to be
killed when the server dies (``isolation._set_parent_death_signal``), so none is left behind.
Importing it anywhere else would tie that process to its parent: isolation.py only names it
in the server's preload list.
"""

from __future__ import annotations

import signal
import sys

if sys.platform.startswith("linux"):
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # best effort: without it, a worker still exits when its pipe closes between calls
        pass
