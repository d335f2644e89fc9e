"""The command line: exit codes and one-line errors."""

import json

import pytest

from markerbench.commands.cli import main


def test_list_json(registry, capsys):
    assert main(["list", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    names = {d["name"] for d in out["detectors"]}
    assert {"brightest-pixel", "harris", "shi-tomasi", "sift", "corner-subpix", "corner-subpix-oracle"} <= names
    ds = {d["name"]: d for d in out["datasets"]}
    assert ds["synthetic-easy"]["plugin"] == "markerbench" and ds["synthetic-easy"]["mode"] == "patch"
    oracle = {d["name"]: d["oracle"] for d in out["detectors"]}
    assert oracle["corner-subpix-oracle"] and not oracle["corner-subpix"]


def test_list_text(registry, capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "Detectors:" in out and "corner-subpix-oracle" in out and "[oracle]" in out


def test_run_exit_codes(registry, tmp_path, capsys):
    common = ["--dataset", "dots", "--n", "40", "--tune-n", "20", "--no-fps", "--quiet"]
    assert main(["run", "--detectors", "brightest-pixel", "--out", str(tmp_path / "a"), *common]) == 0
    assert main(["run", "--detectors", "brightest-pixel,crashes", "--out", str(tmp_path / "b"), *common]) == 1
    assert "crashes failed" in capsys.readouterr().err
    assert (tmp_path / "b" / "results.json").exists()


@pytest.mark.parametrize("argv, text", [
    (["run", "--detectors", "harriss"], "Did you mean 'harris'"),
    (["run", "--dataset", "synthetic-eazy"], "Did you mean 'synthetic-easy'"),
    (["run", "-O", "harris.kk=1", "--detectors", "harris"], "unknown option 'kk'"),
    (["run", "-O", "nonsense"], "expected DETECTOR.OPTION=VALUE"),
    (["run", "--n", "-3"], "positive integer"),
    (["check-plugin", "nope"], "unknown detector"),
])
def test_bad_usage_exits_2_with_one_line(registry, tmp_path, capsys, argv, text):
    with pytest.raises(SystemExit) as exc:
        code = main(argv + ["--out", str(tmp_path / "o")] if argv[0] == "run" else argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert text in err
    assert not (tmp_path / "o" / "results.json").exists()


def test_check_plugin(registry, capsys):
    assert main(["check-plugin", "corner-subpix"]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "coordinate_convention" in out and "all checks passed" in out
    assert main(["check-plugin", "crashes"]) == 1


@pytest.mark.parametrize("name, text", [
    ("opencv", "'opencv' is the entry-point name of plugin markerbench-opencv"),
    ("nope", "unknown detector or plugin 'nope'"),
])
def test_check_plugin_hints_at_distribution_and_entry_point_names(registry, capsys, name, text):
    assert main(["check-plugin", name]) == 2
    err = capsys.readouterr().err
    assert text in err
    assert "Plugins (distribution names): " in err and "markerbench-opencv" in err
    assert "entry-point names: " in err and "opencv (markerbench-opencv)" in err


def test_check_plugin_takes_a_distribution_name(registry):
    from markerbench.commands.check_plugin import detectors_to_check

    assert detectors_to_check(registry, "harris") == ["harris"]
    opencv = detectors_to_check(registry, "markerbench-opencv")
    assert {"harris", "corner-subpix", "shi-tomasi"} <= set(opencv) and opencv == sorted(opencv)
    assert "brightest-pixel" in detectors_to_check(registry, "GoodPlugin")  # an object plugin: its class name
