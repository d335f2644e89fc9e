"""Packaging: the data folder is package data found through importlib.resources, a missing one is
a clear error (never a detector failure), and the built wheels carry every file their packages
need (the slow test builds them with .ci/wheels --build-only)."""

from __future__ import annotations

import json
import shutil
import subprocess
import warnings
import zipfile
from importlib import metadata, resources
from pathlib import Path

import pytest

from markerbench import paths
from markerbench.commands.cli import main
from markerbench.datasets.real import real_dataset_classes
from markerbench.datasets.synthetic import negatives
from markerbench.errors import DatasetError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def no_env(monkeypatch):
    monkeypatch.delenv(paths.ENV_VAR, raising=False)


@pytest.fixture
def fresh_photos():
    """The negatives' photos are decoded once per process: forget them around a test that moves the data."""
    negatives.photo_sources.cache_clear()
    yield
    negatives.photo_sources.cache_clear()


# -- the data folder through the installed package --------------------------------------------------

def test_data_is_found_through_importlib_resources(no_env):
    metadata.distribution("markerbench")  # the installed (editable) distribution, not a bare path
    packaged = resources.files("markerbench") / "data"
    assert packaged.is_dir()
    assert paths.packaged_data_dir() == packaged == paths.data_dir()
    names = {p.name for p in packaged.iterdir()}
    assert {"negatives", "real"} <= names


def test_every_data_file_the_code_names_is_in_the_package(no_env):
    from markerbench.datasets.user import UserDataset
    from markerbench.plugins import build_registry

    data = resources.files("markerbench") / "data"
    for photo in negatives.PHOTOS:
        assert (data / negatives.SUBDIR / photo).is_file(), photo
    reg = build_registry(load_entrypoints=False)  # the built-in datasets only
    manifests = [e.cls for e in reg.datasets.values() if not issubclass(e.cls, UserDataset)]
    assert manifests
    for cls in manifests:
        assert (data / cls.name / f"v{cls.version}.json").is_file(), cls.name
    real = [p.parent.name for p in (data / "real").glob("*/dataset.json")]
    assert real and {c.name for c in real_dataset_classes()} == {
        json.loads((data / "real" / d / "dataset.json").read_text())["name"] for d in real}


def test_env_var_overrides(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.ENV_VAR, str(tmp_path))
    assert paths.data_dir() == tmp_path


def test_a_bad_env_var_names_itself(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.ENV_VAR, str(tmp_path / "absent"))
    with pytest.raises(DatasetError, match=f"{paths.ENV_VAR}=.*absent is not a folder"):
        paths.data_dir()


def test_a_missing_packaged_folder_says_how_to_install(no_env, monkeypatch):
    monkeypatch.setattr(paths, "SUBDIR", "no-such-data")
    with pytest.raises(DatasetError, match=r"no-such-data is missing.*pip install") as info:
        paths.data_dir()
    assert paths.ENV_VAR in str(info.value)


def test_missing_real_datasets_are_warned_about(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.ENV_VAR, str(tmp_path))  # a data folder without real/
    with pytest.warns(UserWarning, match="real datasets are not registered"):
        assert real_dataset_classes() == []
    monkeypatch.setenv(paths.ENV_VAR, str(tmp_path / "absent"))
    with pytest.warns(UserWarning, match="is not a folder.*real datasets are not registered"):
        assert real_dataset_classes() == []


@pytest.mark.parametrize("command", [
    ["run", "--detectors", "brightest-pixel", "--n", "20", "--tune-n", "20", "--no-fps"],
    ["sweep", "--detectors", "brightest-pixel", "--vary", "blur=0:1:2", "--n", "20", "--tune-n", "20"],
])
def test_missing_data_stops_the_command_with_exit_2(command, registry, tmp_path, monkeypatch, capsys, fresh_photos):
    monkeypatch.setenv(paths.ENV_VAR, str(tmp_path / "absent"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([*command, "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "absent is not a folder" in err and "failed" not in err  # the data, not the detector


# -- the wheels ---------------------------------------------------------------------------------

def _expected_files(project: Path, package: str) -> set[str]:
    """The package's files as the build sees them (tracked and new, not ignored), wheel-relative."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", package],
                         cwd=project, capture_output=True, text=True, check=True).stdout.split("\n")
    return {f for f in out if f and (project / f).is_file()}


def _projects() -> list[tuple[Path, str]]:
    """(project folder, top-level package) of markerbench and of every built-in plugin."""
    out = [(ROOT, "markerbench")]
    for pyproject in sorted(ROOT.glob("plugins/*/pyproject.toml")):
        packages = [p.name for p in pyproject.parent.glob("markerbench_*") if (p / "__init__.py").is_file()]
        assert len(packages) == 1, pyproject
        out.append((pyproject.parent, packages[0]))
    return out


@pytest.mark.slow
def test_wheels_carry_every_file_of_their_package(tmp_path):
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git checkout")
    subprocess.run(["bash", str(ROOT / ".ci" / "wheels"), "--build-only", str(tmp_path)], check=True,
                   capture_output=True, text=True)
    wheels = {w.name.split("-")[0]: w for w in tmp_path.glob("*.whl")}
    projects = _projects()
    assert set(wheels) == {package for _, package in projects}
    for project, package in projects:
        with zipfile.ZipFile(wheels[package]) as whl:
            names = {n for n in whl.namelist() if not n.endswith("/")}
            infos = {i.filename: i.file_size for i in whl.infolist()}
        content = {n for n in names if ".dist-info/" not in n}
        expected = _expected_files(project, package)
        assert expected - content == set(), f"{wheels[package].name} lacks files"
        assert content - expected == set(), f"{wheels[package].name} has files from outside its package"
        for name in (n for n in expected if not n.endswith(".py")):  # the data as in the checkout, not a stale copy
            assert infos[name] == (project / name).stat().st_size, name
        entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        with zipfile.ZipFile(wheels[package]) as whl:
            text = whl.read(entry_points).decode()
        assert ("[console_scripts]" if package == "markerbench" else "[markerbench]") in text
    with zipfile.ZipFile(wheels["markerbench"]) as whl:
        assert any(n.startswith("markerbench/data/real/") and n.endswith("/dataset.json") for n in whl.namelist())
    with zipfile.ZipFile(wheels["markerbench_hsmt4ft"]) as whl:
        onnx = [n for n in whl.namelist() if n.endswith(".onnx")]
        assert onnx and all(n.startswith("markerbench_hsmt4ft/models/") for n in onnx)
        assert any(n.startswith("markerbench_hsmt4ft/dataset_manifests/") for n in whl.namelist())
