"""The README's "Writing a plugin" example works when copied: installed as written, it lists, checks, runs and tunes.

The fenced blocks under that heading are taken as they are: each block whose first line
is a comment naming a file (``# pyproject.toml``, ``# markerbench_mything/__init__.py``)
becomes that file, and the block with the ``DetectorContract`` test becomes the plugin's
test. The plugin is pip-installed into this interpreter's environment (no dependencies,
no build isolation: markerbench and setuptools are already there) and uninstalled
afterwards; every command runs in a subprocess, as a user would run it.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
HEADING = "## Writing a plugin"
#: A block's first line naming the file it is: ``# path/to/file.py`` or ``# pyproject.toml``.
FILE_LINE = re.compile(r"#\s*([\w./-]+\.(?:py|toml))\s*")


def guide_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block in the README's plugin section."""
    assert f"\n{HEADING}\n" in text, f"README has no {HEADING!r} section"
    section = text.split(f"\n{HEADING}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```(\w*)\n(.*?)^```", section, flags=re.DOTALL | re.MULTILINE)


def guide_files(blocks: list[tuple[str, str]]) -> dict[str, str]:
    """{relative path: text} of the blocks whose first line names their file."""
    files = {}
    for _, body in blocks:
        m = FILE_LINE.fullmatch(body.split("\n", 1)[0])
        if m:
            files[m.group(1)] = body
    return files


def _markerbench(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """``markerbench ARGS`` in a fresh interpreter, as a user runs it (``python -m markerbench``)."""
    return subprocess.run([sys.executable, "-m", "markerbench", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, check=False)


def _ok(proc: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    command = " ".join(map(str, proc.args))
    assert proc.returncode == 0, f"{command} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_readme_names_both_files_of_the_plugin() -> None:
    # Fast: the section still has the shape the installed test below relies on.
    files = guide_files(guide_blocks(README.read_text(encoding="utf-8")))
    assert "pyproject.toml" in files and any(p.endswith(".py") for p in files), sorted(files)


# Not marked slow: it is what keeps the README's plugin guide true (a pip install and five commands, ~40 s).
def test_the_readme_plugin_installs_lists_checks_runs_and_tunes(tmp_path: Path) -> None:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    blocks = guide_blocks(README.read_text(encoding="utf-8"))
    files = guide_files(blocks)
    plugin = tmp_path / "plugin"
    for rel, body in files.items():
        (plugin / rel).parent.mkdir(parents=True, exist_ok=True)
        (plugin / rel).write_text(body, encoding="utf-8")
    project = tomllib.loads(files["pyproject.toml"])["project"]
    dist = project["name"]
    assert project["entry-points"]["markerbench"], "the example declares no markerbench entry point"
    module = next(body for rel, body in files.items() if rel.endswith(".py"))
    name = re.search(r'^\s+name = "([^"]+)"', module, flags=re.MULTILINE).group(1)  # the detector class's name
    contract = [body for lang, body in blocks if lang == "python" and "DetectorContract" in body]
    assert len(contract) == 1, "expected one DetectorContract example"

    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    _ok(subprocess.run([*pip, "install", "--quiet", "--no-deps", "--no-build-isolation", "--force-reinstall",
                        str(plugin)], capture_output=True, text=True, timeout=300, check=False))
    try:
        # Each command runs beside the plugin's folder, not in it, so the import is the installed package's.
        listed = _ok(_markerbench("list", cwd=tmp_path)).stdout
        assert re.search(rf"^\s*{re.escape(name)}\s", listed, flags=re.MULTILINE), listed
        entry = {d["name"]: d for d in json.loads(_ok(_markerbench("list", "--json", cwd=tmp_path)).stdout)
                 ["detectors"]}[name]
        assert entry["plugin"] == dist

        check = _ok(_markerbench("check-plugin", name, cwd=tmp_path)).stdout
        assert "all checks passed" in check
        _ok(_markerbench("check-plugin", dist, cwd=tmp_path))  # by distribution name, as the README says

        out = tmp_path / "run"
        _ok(_markerbench("run", "--detectors", name, "--n", "200", "--tune-n", "100", "--no-fps", "--out", str(out),
                         cwd=tmp_path))
        row = json.loads((out / "results.json").read_text())["results"][0]
        assert row["detector"] == name and row["status"] == "ok", row
        assert row["f1"] > 0.5 and row["rmse_axis_px"] < 0.5  # it finds the markers, roughly where they are

        tuned = tmp_path / "tuned.json"
        _ok(_markerbench("tune", "--detectors", name, "--tune-n", "200", "--budget", "4", "--out", str(tuned),
                         "--quiet", cwd=tmp_path))
        scores = json.loads(tuned.read_text())["search"]["scores"][name]
        # The example's search= list was searched: more than the defaults tried, within the budget, none failed.
        assert scores["searched"] and 2 <= scores["evaluated"] <= 4 and scores["failed"] == 0, scores

        test_file = plugin / "tests" / "test_contract.py"
        test_file.parent.mkdir()
        test_file.write_text(contract[0], encoding="utf-8")
        _ok(subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(test_file)],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False))
    finally:
        subprocess.run([*pip, "uninstall", "--yes", "--quiet", dist], capture_output=True, text=True, timeout=300,
                       check=False)
