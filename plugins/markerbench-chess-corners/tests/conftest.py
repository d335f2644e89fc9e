"""Make the plugin importable when its tests run from a source checkout without installing it."""

from __future__ import annotations

import importlib.util
import os
import sys

if importlib.util.find_spec("markerbench_chess_corners") is None:
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
