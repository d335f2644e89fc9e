"""Loading training checkpoints without running code from them.

``torch.load(weights_only=False)`` unpickles arbitrary objects, so a checkpoint path a
user passes (``train --resume``, ``--init-from``, ``export --work``) could run code. Our
checkpoints hold only tensors, plain containers and numbers, plus the torch version
string the trainer records (a ``TorchVersion``); that one class is allowed, nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch.torch_version import TorchVersion


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint at ``path`` (on the CPU), loaded with ``weights_only=True``.

    Raises a ValueError naming the file when it holds anything but weights and plain data.
    """
    try:
        with torch.serialization.safe_globals([TorchVersion]):
            return torch.load(Path(path), map_location="cpu", weights_only=True)
    except __import__("pickle").UnpicklingError as exc:
        raise ValueError(f"{path}: not a markerbench training checkpoint of weights and plain data "
                         f"(refused to unpickle it: {str(exc).splitlines()[0]})") from None
