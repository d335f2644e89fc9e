"""The layering the tree promises: core never imports plugins, plugins use only public core names,
no import circle inside the core, and no detector named as a string in core code."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "markerbench"
PLUGIN_PACKAGES = sorted(p for p in (ROOT / "plugins").glob("*/markerbench_*") if p.is_dir())


def _modules(root: Path, package: str) -> dict[str, Path]:
    out = {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).with_suffix("")
        parts = [package, *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(path: Path, module: str) -> list[tuple[str, list[str]]]:
    """(imported module, names) for every import in the file, at any depth (lazy ones too)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")
                parts = parts if is_pkg else parts[:-1]
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(parts + ([base] if base else []))
            out.append((base, [a.name for a in node.names]))
    return out


def test_core_never_imports_a_plugin():
    bad = []
    for mod, path in _modules(CORE, "markerbench").items():
        for target, _ in _imports(path, mod):
            if target.split(".")[0].startswith("markerbench_"):
                bad.append(f"{mod} imports {target}")
    assert not bad, bad


def test_plugins_use_only_public_core_names():
    bad = []
    for pkg in PLUGIN_PACKAGES:
        for mod, path in _modules(pkg, pkg.name).items():
            for target, names in _imports(path, mod):
                if target.split(".")[0] != "markerbench":
                    continue
                if any(part.startswith("_") for part in target.split(".")):
                    bad.append(f"{mod} imports private module {target}")
                bad += [f"{mod} imports private {target}.{n}" for n in names if n.startswith("_")]
    assert not bad, bad


def test_no_import_circle_in_the_core():
    mods = _modules(CORE, "markerbench")
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        for target, names in _imports(path, mod):
            # The root package is the public namespace (version, re-exports): not a layer of its own.
            cands = [f"{target}.{n}" for n in names] + [target]
            for c in cands:
                if c in mods and c != "markerbench" and c != mod:
                    graph[mod].add(c)
                    break
    # Tarjan's strongly connected components: any component of 2+ modules is a circle.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    circles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not circles, circles


def _builtin_detector_names() -> set[str]:
    """Built-in detector names, less words that are also a dataset option's value (e.g. the
    ``targets=aruco`` ground-truth set of charuco-synthetic names marker corners, not a detector)."""
    from markerbench.plugins import build_registry

    reg = build_registry()
    vocabulary = {str(c) for e in reg.datasets.values() for o in e.cls.options.values() for c in (o.choices or ())}
    return {n for n, e in reg.detectors.items() if e.plugin.name.startswith("markerbench")} - vocabulary


def test_core_code_names_no_detector():
    """Detector knowledge (paper rows, the default baseline) is declared on the detector classes."""
    names = _builtin_detector_names()
    assert "corner-subpix" in names  # the check has something to find
    bad = []
    for mod, path in _modules(CORE, "markerbench").items():
        tree = ast.parse(path.read_text(), str(path))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                if node.value in names:
                    bad.append(f"{mod}:{node.lineno} {node.value!r}")
    assert not bad, bad
