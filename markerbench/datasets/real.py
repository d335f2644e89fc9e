"""The committed real datasets (``datasets/real/*/dataset.json``) and the folder/video kinds, registered.

Each real dataset becomes a named subclass of :class:`~markerbench.datasets.folder.FolderDataset`
or :class:`~markerbench.datasets.video.VideoDataset` with its dataset.json's defaults. Kept
apart from the shared parsing in ``user.py`` so that folder.py and video.py, which use that,
are never imported back by it.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from markerbench.datasets.folder import FolderDataset
from markerbench.datasets.user import _NAME_RE, METADATA_FILE, UserDataset, load_metadata
from markerbench.datasets.video import VideoDataset
from markerbench.errors import DatasetError, UsageError
from markerbench.hookspecs import hookimpl
from markerbench.options import Option

def real_dataset_classes(root: Path | None = None) -> list[type]:
    """A named dataset class per ``datasets/real/*/dataset.json`` with a ``name``.

    Problems with one directory (bad JSON, no name) are warned about and that directory
    is left out; they never stop the other datasets from registering.
    """
    if root is None:
        from markerbench.paths import data_dir

        # Without the data folder the real datasets cannot register: say so (`list` shows the
        # rest), rather than leave them out silently.
        try:
            root = data_dir() / "real"
        except DatasetError as exc:
            warnings.warn(f"{exc}; the real datasets are not registered", stacklevel=2)
            return []
        if not root.is_dir():
            warnings.warn(f"the markerbench data folder has no real/ ({root} is missing); the real datasets "
                          "are not registered", stacklevel=2)
            return []
    if not root.is_dir():
        return []
    out: list[type] = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        meta_path = sub / METADATA_FILE
        if not meta_path.is_file():
            continue
        try:
            meta = load_metadata(meta_path)
        except DatasetError as exc:
            warnings.warn(f"{exc}; dataset in {sub} not registered", stacklevel=2)
            continue
        name = meta.get("name")
        if not name or not _NAME_RE.match(name):
            warnings.warn(f"{meta_path}: 'name' must be lower-case words joined by hyphens (e.g. real-chessboard), "
                          f"got {name!r}; dataset not registered", stacklevel=2)
            continue
        base: type[UserDataset] = VideoDataset if meta.get("video") else FolderDataset
        fixed = sub / meta["video"] if meta.get("video") else sub
        try:
            options = _with_defaults({k: v for k, v in base.options.items() if k != "path"},
                                     meta.get("dataset_options") or {}, meta_path)
        except DatasetError as exc:  # one bad default must not refuse the folder/video kinds with it
            warnings.warn(f"{exc}; dataset in {sub} not registered", stacklevel=2)
            continue
        clsname = "Real_" + name.replace("-", "_")
        cls = type(clsname, (base,), {
            "name": name,
            "version": str(meta.get("version") or "1"),
            "description": meta.get("description") or f"real {base.kind} data in {sub.name}/",
            "fixed_path": str(fixed),
            "options": options,
            "__module__": __name__,
            "__doc__": f"The committed real dataset {name} ({sub}).",
        })
        globals()[clsname] = cls  # importable by name, so instances pickle
        out.append(cls)
    return out


def _with_defaults(options: dict[str, Option], defaults: dict[str, Any], where: Path) -> dict[str, Option]:
    """The options with dataset.json's ``dataset_options`` as their defaults (e.g. a tiny
    committed set defaulting to tune_on_test=true); DatasetError for a default its option
    refuses (checked here, as a plugin's declared defaults are checked when it loads)."""
    import dataclasses

    if not isinstance(defaults, dict):
        raise DatasetError(f"{where}: 'dataset_options' must be a table {{option: value}}")
    out = dict(options)
    for key, value in defaults.items():
        if key not in out:
            warnings.warn(f"{where}: dataset_options.{key} is not an option of this dataset kind; ignored",
                          stacklevel=3)
            continue
        try:
            value = out[key].coerce("dataset_options", key, value)  # "true" -> True, as on the command line
        except UsageError as exc:
            raise DatasetError(f"{where}: {exc}") from None
        out[key] = dataclasses.replace(out[key], default=value)
    return out


@hookimpl
def register_datasets() -> list[type]:
    return [FolderDataset, VideoDataset, *real_dataset_classes()]


def __getattr__(name: str) -> type:
    """``Real_<name>`` classes are made when the registry loads; a fresh process (an isolated
    detector's worker unpickling a dataset) builds them on first use, so they pickle by name."""
    if name.startswith("Real_"):
        for cls in real_dataset_classes():
            if cls.__name__ == name:
                return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
