"""``markerbench train --precision bf16``: which layers run in bf16, that only the training
forward changes, and that a bf16 run trains, resumes in fp32 and records its precision."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("kornia")

from markerbench_hsmt4ft.training import models as M  # noqa: E402
from markerbench_hsmt4ft.training.precision import bf16_layers, set_precision  # noqa: E402
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint


def test_the_early_convolutions_run_bf16_and_the_last_two_stay_fp32():
    assert bf16_layers(M.build("hsmt4ft-wider")) == (0, 1, 2, 3)
    assert bf16_layers(M.build("hsmt4ft")) == (0, 1, 2, 3)


def test_only_the_training_forward_changes():
    torch.manual_seed(0)
    net = M.build("hsmt4ft-wider")
    x = torch.rand(16, 1, 24, 24)
    with torch.no_grad():
        ref = net.eval()(x).clone()
        set_precision(net, "bf16")
        # eval (validation, export) is fp32: channels-last fp32 kernels may sum in another order on
        # some CPUs (an ulp, 6e-8 here), far below what bf16's rounding moves (1e-5 and more)
        assert (net.eval()(x) - ref).abs().max().item() <= 1e-6
        low = net.train()(x)
    diff = (low - ref).abs().max().item()
    assert 0 < diff < 0.01  # bf16 was used, and it rounds, not breaks
    assert low.dtype == torch.float32


def test_gradients_reach_the_fp32_weights():
    net = set_precision(M.build("hsmt4ft"), "bf16").train()
    net(torch.rand(4, 1, 24, 24)).sum().backward()
    for conv in net.convs:
        assert conv.weight.dtype == torch.float32
        assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0


def test_unsupported_forms_and_names_are_refused():
    with pytest.raises(ValueError, match="plain convolution stacks"):
        set_precision(M.build("mixed-centroid"), "bf16")
    with pytest.raises(ValueError, match="plain convolution stacks"):
        set_precision(M.build("hsmt4ft", "d2"), "bf16")
    with pytest.raises(ValueError, match="expected one of fp32, bf16"):
        set_precision(M.build("hsmt4ft"), "fp16")
    set_precision(M.build("mixed-centroid"), "fp32")  # fp32 is every model's


def test_bf16_training_lowers_the_loss_resumes_in_fp32_and_records_it(tmp_path):
    import json

    from markerbench_hsmt4ft.training.export import export
    from markerbench_hsmt4ft.training.train import TrainConfig, train

    def cfg(**kw):
        base = dict(model="hsmt4ft", dataset="synthetic-easy", epochs=3, samples_per_epoch=2048, batch_size=32,
                    val_n=64, threads=1, work=str(tmp_path / "w"), progress=False, seed=3, lr=1e-3,
                    precision="bf16")  # at 3e-3 this tiny run stayed on its first plateau on some CPUs, fp32 too
        base.update(kw)
        return TrainConfig(**base)

    train(cfg())
    ck = read_checkpoint(tmp_path / "w" / "last.pt")
    log = ck["state"]["log"]
    assert log[-1]["val_loss"] < 0.95 * log[0]["val_loss"]
    assert ck["config"]["precision"] == "bf16"
    train(cfg(epochs=4, resume=True, precision="fp32"))  # a last fp32 polish may follow
    ck = read_checkpoint(tmp_path / "w" / "last.pt")
    assert ck["state"]["epoch"] == 4 and ck["config"]["precision"] == "fp32"
    models = tmp_path / "models"
    models.mkdir()
    export("hsmt4ft", work=tmp_path / "w", models_dir=models, evaluate=False)
    best = read_checkpoint(tmp_path / "w" / "best.pt")  # saved by either phase
    assert json.loads((models / "hsmt4ft.json").read_text())["training"]["precision"] == best["config"]["precision"]
    with pytest.raises(ValueError, match="plain convolution stacks"):
        train(cfg(model="mixed-centroid", work=str(tmp_path / "c")))
