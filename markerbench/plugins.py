"""Plugin discovery: the pluggy manager, entry-point loading, and the name registries.

Built-in parts register through the same hooks as third-party packages. Entry points
in the ``markerbench`` group are loaded one at a time, so a broken plugin is reported
by name with its traceback while the others load.

Rules, so that no plugin can change what another one provides:

- A plugin is registered all or nothing: every class it returns is checked (a subclass
  of the right base, a valid name and modes, every declared Option's default valid for
  its own type, range and choices) before any is added; one bad class refuses the whole
  plugin, reported as a failed plugin (``PluginLoadError``) while the others load.
- A name clash never replaces what is registered. The built-in plugins (the core and
  the distributions of :data:`BUILTIN_DISTRIBUTIONS`) are registered before any other
  entry point, whatever order the entry points come in, so they always win; between two
  third-party plugins the first loaded wins. Each clash is recorded twice: as a
  ``DuplicateNameError`` in ``problems`` (``markerbench list`` shows it) and as a
  :class:`NameClash` in ``clashes``, so a run can warn when it uses an affected name
  (:meth:`Registry.clash_warnings`).
- Hooks called after loading (``machine_info``, ``register_commands``) are called one
  plugin at a time by :func:`call_machine_info` and :func:`call_register_commands`: one
  that raises is reported as a warning naming the plugin and the rest go on.
"""

from __future__ import annotations

import copy
import difflib
import importlib
import json
import os
import re
import traceback
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from markerbench import __version__, hookspecs
from markerbench.commands import COMMAND_MODULES
from markerbench.dataset import Dataset
from markerbench.detector import INPUT_BIT_DEPTHS, MODES, Detector
from markerbench.errors import DuplicateNameError, PluginLoadError, UsageError
from markerbench.options import check_spec

ENTRY_POINT_GROUP = "markerbench"
BUILTIN_PLUGINS = ("markerbench.datasets.builtin", "markerbench.datasets.real", *COMMAND_MODULES)
#: The distributions shipped in this repository, each with the top-level module its entry
#: point loads. Both must match for an entry point to count as built-in, so a third-party
#: package cannot win a name clash just by calling itself ``markerbench-opencv``.
BUILTIN_DISTRIBUTIONS: Mapping[str, str] = {
    "markerbench-opencv": "markerbench_opencv",
    "markerbench-hsmt4ft": "markerbench_hsmt4ft",
    "markerbench-chess-corners": "markerbench_chess_corners",
    "markerbench-apriltag": "markerbench_apriltag",
}
CORE_DISTRIBUTION = "markerbench"
DISABLE_AUTOLOAD_ENV = "MARKERBENCH_DISABLE_PLUGIN_AUTOLOAD"
NAME_RE = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")


class PluginWarning(UserWarning):
    """A plugin misbehaved in a way that does not stop the run (a raising hook, a name clash)."""


@dataclass(frozen=True)
class PluginInfo:
    """Which distribution provides a plugin."""

    name: str
    version: str
    module: str
    #: True for the core and the distributions of BUILTIN_DISTRIBUTIONS.
    builtin: bool = field(default=False, compare=False)


@dataclass
class Entry:
    cls: type
    plugin: PluginInfo


@dataclass(frozen=True)
class NameClash:
    """Two plugins offered the same detector or dataset name; ``kept`` has it, ``refused`` not."""

    kind: str
    name: str
    kept: PluginInfo
    refused: PluginInfo

    @property
    def message(self) -> str:
        k, r = self.kept, self.refused
        why = " (built-in plugins always win)" if k.builtin and not r.builtin else ""
        return (f"{self.kind} {self.name!r} is registered by both {k.name} {k.version} ({k.module}) and "
                f"{r.name} {r.version} ({r.module}); the second was refused{why}")


@dataclass
class Registry:
    """Everything the loaded plugins offer, by name, with the problems met loading them."""

    pm: pluggy.PluginManager
    detectors: dict[str, Entry] = field(default_factory=dict)
    datasets: dict[str, Entry] = field(default_factory=dict)
    plugins: list[PluginInfo] = field(default_factory=list)
    problems: list[PluginLoadError | DuplicateNameError] = field(default_factory=list)
    clashes: list[NameClash] = field(default_factory=list)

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

    def clash_warnings(self, detectors: Iterable[str] = (), datasets: Iterable[str] = ()) -> list[str]:
        """One message per recorded clash on a detector or dataset name a run uses.

        What the run gets under such a name is the kept plugin's class; the message says
        which plugin that is and which was refused, so a surprise is visible.
        """
        wanted = {("detector", n) for n in detectors} | {("dataset", self._dataset_key(n)) for n in datasets}
        return [f"{c.message}; this run uses the one from {c.kept.name}" for c in self.clashes
                if (c.kind, c.name) in wanted]

    @staticmethod
    def _dataset_key(name: str) -> str:
        from markerbench.datasets.user import split_selector

        kind, _ = split_selector(name)
        return kind or name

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


def canonical_name(dist: str) -> str:
    """A distribution name as packaging compares them (PEP 503): ``Markerbench_OpenCV`` -> ``markerbench-opencv``."""
    return re.sub(r"[-_.]+", "-", dist).lower()


def is_builtin_entry_point(dist: str | None, value: str) -> bool:
    """Whether an entry point (its distribution's name, its ``module[:attr]`` value) is built-in."""
    if not dist:
        return False
    module = BUILTIN_DISTRIBUTIONS.get(canonical_name(dist))
    return module is not None and value.partition(":")[0].strip().split(".")[0] == module


def build_registry(extra_plugins: Iterable[Any] = (), load_entrypoints: bool | None = None) -> Registry:
    """Load the core, then the built-in entry points, then the others, then ``extra_plugins``.

    Entry points keep their order within each group; the built-in group goes first so its
    names can never be taken by a third-party plugin, whatever order the installer lists
    them in. ``extra_plugins`` (objects or modules) count as third-party.
    """
    if load_entrypoints is None:
        load_entrypoints = not os.environ.get(DISABLE_AUTOLOAD_ENV)
    reg = Registry(pm=_plugin_manager())
    core = PluginInfo(CORE_DISTRIBUTION, __version__, CORE_DISTRIBUTION, builtin=True)
    for modname in BUILTIN_PLUGINS:
        info = PluginInfo(CORE_DISTRIBUTION, __version__, modname, builtin=True)
        _register(reg, importlib.import_module(modname), info)
    if load_entrypoints:
        for ep, info in _ordered_entry_points(_iter_entry_points()):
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


def _ordered_entry_points(eps: Iterable[Any]) -> list[tuple[Any, PluginInfo]]:
    """Each entry point once, with its PluginInfo, built-in ones first (stable otherwise)."""
    infos: list[tuple[Any, PluginInfo]] = []
    for ep in eps:
        dist = getattr(ep, "dist", None)
        dist_name = getattr(dist, "name", None) if dist is not None else None
        info = PluginInfo(dist_name or ep.name, getattr(dist, "version", None) or "unknown", ep.value,
                          builtin=is_builtin_entry_point(dist_name, ep.value))
        infos.append((ep, info))
    # Sorted before de-duplicating, so another distribution declaring a built-in's very
    # entry point cannot take its place (and its label) by coming first.
    infos.sort(key=lambda pair: not pair[1].builtin)  # list.sort is stable
    seen: set[tuple[str, str]] = set()
    out: list[tuple[Any, PluginInfo]] = []
    for ep, info in infos:
        if (ep.name, ep.value) in seen:  # the same distribution visible twice on sys.path
            continue
        seen.add((ep.name, ep.value))
        out.append((ep, info))
    return out


def _register(reg: Registry, obj: Any, info: PluginInfo) -> None:
    """Register one plugin object: all its classes, or (on any problem) none of them."""
    try:
        reg.pm.register(obj, name=f"{info.name}:{info.module}")
        detectors = _checked("detector", _call_one(reg.pm, obj, "register_detectors"), Detector)
        datasets = _checked("dataset", _call_one(reg.pm, obj, "register_datasets"), Dataset)
    except Exception as exc:  # an exception in the plugin's own hook, or a bad class, is its load failure
        if reg.pm.is_registered(obj):
            reg.pm.unregister(obj)
        reg.problems.append(PluginLoadError(info.name, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        return
    # Only now, with every class checked, does anything reach the tables.
    _add(reg, "detector", reg.detectors, detectors, info)
    _add(reg, "dataset", reg.datasets, datasets, info)
    if info not in reg.plugins:
        reg.plugins.append(info)


def _call_one(pm: pluggy.PluginManager, obj: Any, hook_name: str) -> list[Any]:
    """Call one plugin's implementation of a hook (pluggy's call would ask every plugin)."""
    impl = getattr(pm.hook, hook_name)
    out: list[Any] = []
    for hookimpl in impl.get_hookimpls():
        if hookimpl.plugin is obj:
            result = hookimpl.function()
            if result is None:
                continue
            if isinstance(result, (str, bytes, Mapping, type)) or not isinstance(result, Iterable):
                raise TypeError(f"{hook_name} returned {type(result).__name__}; expected a list of classes")
            out.extend(result)
    return out


def _checked(kind: str, classes: list[Any], base: type) -> list[tuple[str, type]]:
    """(name, class) for each class a plugin returned; TypeError on the first bad one."""
    out: list[tuple[str, type]] = []
    seen: dict[str, type] = {}
    for cls in classes:
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise TypeError(f"register_{kind}s returned {cls!r}, which is not a {base.__name__} subclass")
        name = getattr(cls, "name", "")
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise TypeError(f"{cls.__name__}.name={name!r} must be lower-case words joined by hyphens")
        if name in seen:
            if seen[name] is cls:
                continue  # the same class listed twice: harmless
            raise TypeError(f"register_{kind}s returned two classes named {name!r} "
                            f"({seen[name].__name__} and {cls.__name__})")
        if not isinstance(getattr(cls, "description", ""), str):
            raise TypeError(f"{cls.__name__}.description must be a string")
        # What `markerbench list --json` and every report print must be plain values.
        flags = ("oracle", "raw_input", "constant_score") if kind == "detector" else ("raw_input",)
        for flag in flags:
            if not isinstance(getattr(cls, flag, False), bool):
                raise TypeError(f"{cls.__name__}.{flag}={getattr(cls, flag)!r} must be True or False")
        if kind == "dataset" and not isinstance(cls.version, str):
            raise TypeError(f"{cls.__name__}.version={cls.version!r} must be a string")
        if kind == "detector":
            modes = getattr(cls, "modes", None)
            if not (isinstance(modes, (set, frozenset, list, tuple)) and modes and set(modes) <= MODES):
                raise TypeError(f"{cls.__name__}.modes={modes!r} must be a non-empty subset of {sorted(MODES)}")
            depth = getattr(cls, "input_bit_depth", 8)
            if isinstance(depth, bool) or depth not in INPUT_BIT_DEPTHS:
                raise TypeError(f"{cls.__name__}.input_bit_depth={depth!r} must be one of {sorted(INPUT_BIT_DEPTHS)}")
        elif getattr(cls, "mode", None) not in MODES:
            raise TypeError(f"{cls.__name__}.mode={getattr(cls, 'mode', None)!r} must be one of {sorted(MODES)}")
        check_spec(f"{kind} {name}", getattr(cls, "options", {}))  # OptionDeclarationError naming the option
        seen[name] = cls
        out.append((name, cls))
    return out


def _add(reg: Registry, kind: str, table: dict[str, Entry], classes: list[tuple[str, type]], info: PluginInfo) -> None:
    for name, cls in classes:
        if name in table:  # never replace: the first registered (built-ins go first) keeps the name
            clash = NameClash(kind, name, table[name].plugin, info)
            reg.clashes.append(clash)
            reg.problems.append(DuplicateNameError(clash.message))
            continue
        table[name] = Entry(cls, info)


# -- hooks called after loading, one plugin at a time ------------------------------------------

def _impl_label(impl: Any) -> str:
    """The plugin a hook implementation belongs to, as registered ("dist:module" -> "dist")."""
    name = getattr(impl, "plugin_name", "") or repr(impl.plugin)
    return name.split(":", 1)[0]


def _call_impl(impl: Any, kwargs: Mapping[str, Any]) -> Any:
    if getattr(impl, "hookwrapper", False) or getattr(impl, "wrapper", False):
        raise TypeError("hook wrappers are not supported for this hook")
    return impl.function(*[kwargs[name] for name in impl.argnames])


def _warn(messages: list[str], warn: bool) -> list[str]:
    if warn:
        for message in messages:
            warnings.warn(message, PluginWarning, stacklevel=3)
    return messages


def call_machine_info(pm: pluggy.PluginManager, info: dict[str, Any], warn: bool = True) -> list[str]:
    """Let each plugin add keys to ``info`` (the ``machine_info`` hook); the problems met.

    Each implementation works on its own deep copy, so one that raises half way changes
    nothing. From what it returns, only new string keys with values results.json can hold
    (plain JSON, no NaN) are added; keys markerbench or an earlier plugin set are never
    overwritten. Each refusal is a message naming the plugin (also a PluginWarning when
    ``warn``), and the run goes on.
    """
    from markerbench.io import _jsonable

    problems: list[str] = []
    for impl in pm.hook.machine_info.get_hookimpls():
        label = _impl_label(impl)
        scratch = copy.deepcopy(info)
        try:
            _call_impl(impl, {"info": scratch})
        except Exception as exc:  # a plugin's bug must not lose a finished run
            problems.append(f"plugin {label}: machine_info raised {type(exc).__name__}: {exc}; its keys are left out")
            continue
        for key, value in scratch.items():
            if key in info:
                if not _same(info[key], value):
                    problems.append(f"plugin {label}: machine_info changed {key!r}, which is already set; "
                                    "the change is ignored (plugins may only add keys)")
                continue
            if not isinstance(key, str):
                problems.append(f"plugin {label}: machine_info key {key!r} is not a string; dropped")
                continue
            try:  # the same rules as the results writer, and a private copy of the value
                info[key] = json.loads(json.dumps(value, allow_nan=False, default=_jsonable))
            except (TypeError, ValueError, RecursionError) as exc:
                problems.append(f"plugin {label}: machine_info value of {key!r} is not JSON-serialisable "
                                f"({type(exc).__name__}: {exc}); dropped")
    return _warn(problems, warn)


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # e.g. numpy arrays: ambiguous truth value
        return False


def call_register_commands(pm: pluggy.PluginManager, subparsers: Any, warn: bool = True) -> list[str]:
    """Let each plugin add its subcommands (the ``register_commands`` hook); the problems met.

    A plugin whose hook raises (a bug, or a command name already taken) has whatever it
    added removed again, and the others still add theirs. Built-ins are registered first,
    so they add their commands first and a third-party command cannot take their names.
    """
    problems: list[str] = []
    for impl in pm.hook.register_commands.get_hookimpls():
        names = dict(getattr(subparsers, "choices", None) or {})
        actions = list(getattr(subparsers, "_choices_actions", []))
        try:
            _call_impl(impl, {"subparsers": subparsers})
        except Exception as exc:
            _roll_back_commands(subparsers, names, actions)
            problems.append(f"plugin {_impl_label(impl)}: register_commands raised {type(exc).__name__}: {exc}; "
                            "its commands are not available")
    return _warn(problems, warn)


def _roll_back_commands(subparsers: Any, names: dict[str, Any], actions: list[Any]) -> None:
    """Undo what a failed register_commands added (argparse has no public way to remove a parser)."""
    choices = getattr(subparsers, "choices", None)
    if isinstance(choices, dict):
        for name in [n for n in choices if n not in names]:
            del choices[name]
        choices.update(names)  # a name it replaced comes back
    if isinstance(getattr(subparsers, "_choices_actions", None), list):
        subparsers._choices_actions[:] = actions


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
