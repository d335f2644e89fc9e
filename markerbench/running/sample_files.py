"""A split generated once per run and read by every detector's worker.

With isolation on, each detector's worker would otherwise generate the split itself: for
35 detectors on a blurred synthetic-controlled point that is 35 renders and blurs of the
same samples, most of the point's time. Here the supervisor streams the split once into a
scratch file (one pickled Chunk after another, so memory stays one chunk), and the workers
read the chunks back in the same order: the detectors see exactly the bytes they would
have generated.

Only patch datasets with ``dataset.iter_chunks`` as their source are cached; a detector that
takes 16-bit input (``chunks_for`` asks the dataset for other pixels) reads the dataset
itself. If generating the file fails for any reason but a Ctrl-C, the workers generate the
split themselves, as without the file, so the run behaves as it did.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any, Iterator

from markerbench.dataset import Chunk


def write_samples(dataset: Any, split: str, n: int, chunk_size: int | None, path: Path) -> Path:
    """Stream ``dataset.iter_chunks(split, n, chunk_size)`` into ``path`` (written whole or not at all)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            for chunk in dataset.iter_chunks(split, n, chunk_size):
                pickle.dump(chunk, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_samples(path: Path) -> Iterator[Chunk]:
    """The chunks of a file written by :func:`write_samples`, in order, one at a time."""
    with open(path, "rb") as f:
        while True:
            try:
                chunk = pickle.load(f)
            except EOFError:
                return
            yield chunk


class SampleFiles:
    """The run's generated splits: one file per (dataset, split, n, chunk size), made on first request."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._files: dict[tuple, Path | None] = {}

    def get(self, dataset: Any, split: str, n: int, chunk_size: int | None) -> Path | None:
        """The file holding that split, or None where it cannot be made (the worker then generates it)."""
        if getattr(dataset, "mode", "patch") != "patch":
            return None
        key = (id(dataset), split, int(n), chunk_size)
        if key not in self._files:
            path = self.folder / f"samples-{len(self._files)}-{split}.pkl"
            try:
                self._files[key] = write_samples(dataset, split, n, chunk_size, path)
            except KeyboardInterrupt:
                raise
            except BaseException:
                self._files[key] = None  # the workers read the dataset themselves, as without this file
        return self._files[key]
