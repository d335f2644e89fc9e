"""Plugin discovery: the pluggy manager, entry-point loading, and the name registries.

Built-in parts register through the same hooks as third-party packages. Entry points
in the ``markerbench`` group are loaded one at a time, so a broken plugin is reported
by name with its traceback while the others load. Two plugins offering the same name
are both named and the second is refused.
"""

from __future__ import annotations

import difflib
import importlib
import os
import re
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Iterable

import pluggy

from markerbench import __version__, hookspecs
from markerbench.dataset import Dataset
from markerbench.detector import MODES, Detector
from markerbench.errors import DuplicateNameError, PluginLoadError, UsageError

ENTRY_POINT_GROUP = "markerbench"
BUILTIN_PLUGINS = ("markerbench.datasets.builtin", "markerbench.commands.compare", "markerbench.commands.sweep",
                   "markerbench.commands.reference", "markerbench.commands.tune", "markerbench.datasets.user",
                   "markerbench.commands.track")
DISABLE_AUTOLOAD_ENV = "MARKERBENCH_DISABLE_PLUGIN_AUTOLOAD"
NAME_RE = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")


@dataclass(frozen=True)
class PluginInfo:
    """Which distribution provides a plugin."""

    name: str
    version: str
    module: str


@dataclass
class Entry:
    cls: type
    plugin: PluginInfo


@dataclass
class Registry:
    """Everything the loaded plugins offer, by name, with the problems met loading them."""

    pm: pluggy.PluginManager
    detectors: dict[str, Entry] = field(default_factory=dict)
    datasets: dict[str, Entry] = field(default_factory=dict)
    plugins: list[PluginInfo] = field(default_factory=list)
    problems: list[PluginLoadError | DuplicateNameError] = field(default_factory=list)

    def detector_entry(self, name: str) -> Entry:
        return self._lookup("detector", self.detectors, name)

    def dataset_entry(self, name: str) -> Entry:
        """The entry of a dataset name; ``folder:PATH`` / ``video:PATH`` give the ``folder`` / ``video`` entry."""
        from markerbench.datasets.user import split_selector

        kind, _ = split_selector(name)
        return self._lookup("dataset", self.datasets, kind or name)

    def build_detector(self, name: str, **options: Any) -> Detector:
        return self.detector_entry(name).cls(**options)

    def build_dataset(self, name: str, seed: int | None = None, **options: Any) -> Dataset:
        """Build a dataset by name; ``folder:PATH`` / ``video:PATH`` build the user-data kinds with ``path=PATH``."""
        from markerbench.datasets.user import split_selector

        kind, path = split_selector(name)
        if kind is not None:
            if not path:
                raise UsageError(f"dataset {name!r}: give a path after '{kind}:', e.g. --dataset {kind}:PATH")
            if options.get("path") not in (None, path):
                raise UsageError(f"dataset {name!r}: path given twice ({path!r} and option path={options['path']!r})")
            options = {**options, "path": path}
        return self.dataset_entry(name).cls(seed=seed, **options)

    def _lookup(self, kind: str, table: dict[str, Entry], name: str) -> Entry:
        if name in table:
            return table[name]
        known = sorted(table)
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        broken = [p.plugin for p in self.problems if isinstance(p, PluginLoadError)]
        extra = f" (plugins that failed to load: {', '.join(broken)})" if broken else ""
        raise UsageError(f"unknown {kind} {name!r}.{hint} Known {kind}s: {', '.join(known) or 'none'}{extra}")


def _plugin_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    return pm


def _iter_entry_points() -> Iterable[metadata.EntryPoint]:
    return metadata.entry_points(group=ENTRY_POINT_GROUP)


def build_registry(extra_plugins: Iterable[Any] = (), load_entrypoints: bool | None = None) -> Registry:
    """Load the built-ins, then each entry point, then ``extra_plugins`` (objects or modules)."""
    if load_entrypoints is None:
        load_entrypoints = not os.environ.get(DISABLE_AUTOLOAD_ENV)
    reg = Registry(pm=_plugin_manager())
    core = PluginInfo("markerbench", __version__, "markerbench")
    for modname in BUILTIN_PLUGINS:
        _register(reg, importlib.import_module(modname), PluginInfo("markerbench", __version__, modname))
    if load_entrypoints:
        seen: set[str] = set()
        for ep in _iter_entry_points():
            dist = getattr(ep, "dist", None)
            info = PluginInfo(dist.name if dist else ep.name, dist.version if dist else "unknown", ep.value)
            if (ep.name, ep.value) in seen:  # the same distribution visible twice on sys.path
                continue
            seen.add((ep.name, ep.value))
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must not take the others down
                reg.problems.append(PluginLoadError(info.name, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
                continue
            _register(reg, obj, info)
    for obj in extra_plugins:
        name = getattr(obj, "__name__", type(obj).__name__)
        _register(reg, obj, PluginInfo(name, str(getattr(obj, "__version__", "0")), name))
    if core not in reg.plugins:
        reg.plugins.insert(0, core)
    return reg


def _register(reg: Registry, obj: Any, info: PluginInfo) -> None:
    try:
        reg.pm.register(obj, name=f"{info.name}:{info.module}")
        detectors = _call_one(reg.pm, obj, "register_detectors")
        datasets = _call_one(reg.pm, obj, "register_datasets")
        _add(reg, "detector", reg.detectors, detectors, Detector, info)
        _add(reg, "dataset", reg.datasets, datasets, Dataset, info)
    except Exception as exc:  # an exception in the plugin's own hook is its load failure
        if reg.pm.is_registered(obj):
            reg.pm.unregister(obj)
        reg.problems.append(PluginLoadError(info.name, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        return
    if info not in reg.plugins:
        reg.plugins.append(info)


def _call_one(pm: pluggy.PluginManager, obj: Any, hook_name: str) -> list[type]:
    """Call one plugin's implementation of a hook (pluggy's call would ask every plugin)."""
    impl = getattr(pm.hook, hook_name)
    out: list[type] = []
    for hookimpl in impl.get_hookimpls():
        if hookimpl.plugin is obj:
            out.extend(hookimpl.function() or [])
    return out


def _add(reg: Registry, kind: str, table: dict[str, Entry], classes: list[type], base: type, info: PluginInfo) -> None:
    for cls in classes:
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise TypeError(f"register_{kind}s returned {cls!r}, which is not a {base.__name__} subclass")
        name = getattr(cls, "name", "")
        if not NAME_RE.match(name or ""):
            raise TypeError(f"{cls.__name__}.name={name!r} must be lower-case words joined by hyphens")
        if kind == "detector" and not (cls.modes and set(cls.modes) <= MODES):
            raise TypeError(f"{cls.__name__}.modes={set(cls.modes)!r} must be a non-empty subset of {sorted(MODES)}")
        if name in table:
            other = table[name].plugin
            reg.problems.append(DuplicateNameError(
                f"{kind} {name!r} is registered by both {other.name} {other.version} ({other.module}) and "
                f"{info.name} {info.version} ({info.module}); the second was refused"))
            continue
        table[name] = Entry(cls, info)


_REGISTRY: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, built on first use."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = build_registry()
    return _REGISTRY


def set_registry(registry: Registry | None) -> None:
    """Replace (or, with None, reset) the process-wide registry; for tests and embedding."""
    global _REGISTRY
    _REGISTRY = registry
