"""User-given checkpoint paths are loaded with weights_only=True: weights load, code does not run."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from markerbench_hsmt4ft.training.checkpoints import read_checkpoint  # noqa: E402


class _Payload:
    """Unpickling this would call os.system: what a hostile checkpoint does."""

    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > /dev/null",))


def test_weights_and_the_torch_version_load(tmp_path):
    path = tmp_path / "ok.pt"
    torch.save({"model": {"w": torch.ones(2, 2)}, "torch": torch.__version__, "epoch": 3, "cfg": {"lr": 1e-3}}, path)
    ck = read_checkpoint(path)
    assert ck["epoch"] == 3 and torch.equal(ck["model"]["w"], torch.ones(2, 2))


def test_a_checkpoint_that_runs_code_is_refused_with_its_path(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"model": {}, "payload": _Payload()}, path)
    with pytest.raises(ValueError, match="evil.pt: not a markerbench training checkpoint"):
        read_checkpoint(path)


def test_init_from_a_model_name_is_the_checkpoint_behind_the_shipped_model(tmp_path):
    import json

    from markerbench_hsmt4ft.catalog import MODELS_DIR
    from markerbench_hsmt4ft.training.train import resolve_init

    work = json.loads((MODELS_DIR / "hsmt4ft-wider.json").read_text())["training"]["work"]
    got = resolve_init("hsmt4ft-wider", tmp_path)
    assert got.parent.name == work.rsplit("/", 1)[-1] and got.name == "best.pt" and got.is_file()
