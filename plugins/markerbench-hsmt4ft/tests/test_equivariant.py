"""Mirror-equivariant (D2) training: the tied stacks are exactly equivariant, their plain
form computes the same function with the catalogue's shapes, and training / export work."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("kornia")

from markerbench_hsmt4ft.training import equivariant as E  # noqa: E402
from markerbench_hsmt4ft.training import models as M  # noqa: E402
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint

D2_MODELS = ["hsmt4ft", "hsmt4ft-wider", "hsmt4ft-narrow", "hsmt4ft-pos", "hsmt4ft-s2", "hsmt4ft-s2w"]


def expected_under(out: torch.Tensor, g: int) -> torch.Tensor:
    """Where a mirror by ``g`` must send the outputs (x, y[, P]): x -> 1 - x, y -> 1 - y, P kept."""
    want = out.clone()
    if g & 1:
        want[:, 0] = 1 - want[:, 0]
    if g & 2:
        want[:, 1] = 1 - want[:, 1]
    return want


@pytest.mark.parametrize("name", D2_MODELS)
def test_the_tied_stack_is_exactly_mirror_equivariant(name):
    torch.manual_seed(1)
    net = M.build(name, "d2")
    x = torch.rand(6, 1, 24, 24)
    with torch.no_grad():
        for w in net.weights:  # larger weights than the init's, so the outputs spread widely
            w.mul_(2.5)
        out = net(x)
        assert out[:, 0].std() > 0.01 and out[:, 1].std() > 0.01  # not trivially constant
        for g in range(1, 4):
            got = net(E.mirror(x, g))
            assert torch.allclose(got, expected_under(out, g), atol=1e-5), g


def test_a_plain_stack_is_not_equivariant():
    # the property above is the tying's doing, not something any stack has
    torch.manual_seed(1)
    net = M.build("hsmt4ft")
    x = torch.rand(6, 1, 24, 24)
    with torch.no_grad():
        for conv in net.convs:
            conv.weight.mul_(2.5)
        assert not torch.allclose(net(E.mirror(x, 1)), expected_under(net(x), 1), atol=1e-3)


@pytest.mark.parametrize("name", D2_MODELS)
def test_the_plain_form_has_the_catalogue_shapes_and_the_same_function(name):
    torch.manual_seed(2)
    net = M.build(name, "d2")
    plain = net.to_plain()
    assert isinstance(plain, M.ConvStack)
    want = {k: v.shape for k, v in M.build(name).state_dict().items()}
    assert {k: v.shape for k, v in plain.state_dict().items()} == want
    x = torch.rand(4, 1, 24, 24)
    with torch.no_grad():
        assert torch.allclose(plain(x), net(x), atol=1e-6)
    tied = sum(p.numel() for p in net.parameters())
    free = sum(p.numel() for p in plain.parameters())
    assert tied < free / 3.5  # about a quarter of the free parameters
    assert M.macs(net) == M.macs(M.build(name))


def test_whole_frame_maps_are_equivariant_too():
    torch.manual_seed(3)
    net = M.build("hsmt4ft-s2", "d2")  # stride 2: the windows must still sit symmetrically
    x = torch.rand(2, 1, 40, 56)
    with torch.no_grad():
        m = net.forward_map(x)
        for g in (1, 2, 3):
            got = net.forward_map(E.mirror(x, g))
            want = E.mirror(m, g).clone()
            if g & 1:
                want[:, 0] = 1 - want[:, 0]
            if g & 2:
                want[:, 1] = 1 - want[:, 1]
            assert torch.allclose(got, want, atol=1e-5), g


def test_forms_that_cannot_be_equivariant_are_refused():
    with pytest.raises(ValueError, match="no mirror-equivariant form"):
        M.build("mixed-centroid", "d2")
    with pytest.raises(ValueError, match="no mirror-equivariant form"):
        M.build("mixed-centroid-bayer", "d2")
    with pytest.raises(ValueError, match="not mirror-symmetric"):
        E.D2ConvStack([1, 8, 3], [3, 11], strides=[2, 1])  # 24 - 3 is odd: windows off-centre
    with pytest.raises(ValueError, match="multiples of 4"):
        E.D2ConvStack([1, 6, 3], [3, 22])
    with pytest.raises(ValueError, match="only symmetry"):
        M.build("hsmt4ft", "c4")


def _cfg(tmp, **kw):
    from markerbench_hsmt4ft.training.train import TrainConfig

    base = dict(model="hsmt4ft", dataset="synthetic-easy", epochs=2, samples_per_epoch=512, batch_size=32,
                val_n=64, threads=1, work=str(tmp), progress=False, seed=3, equivariant="d2", lr=3e-3)
    base.update(kw)
    return TrainConfig(**base)


def test_equivariant_training_lowers_the_loss_resumes_and_exports_the_plain_graph(tmp_path):
    import json

    import numpy as np
    import onnxruntime as ort

    from markerbench_hsmt4ft.training.export import export, restore
    from markerbench_hsmt4ft.training.train import train

    work = tmp_path / "w"
    train(_cfg(work, epochs=3))
    ck = read_checkpoint(work / "last.pt")
    log = ck["state"]["log"]
    assert log[-1]["val_loss"] < 0.95 * log[0]["val_loss"]
    with pytest.raises(ValueError, match="equivariant"):
        train(_cfg(work, epochs=4, resume=True, equivariant=None))  # a resumed run keeps its form
    with pytest.raises(ValueError, match="--grow and --equivariant"):
        train(_cfg(tmp_path / "g", model="hsmt4ft", grow="2:1"))
    models = tmp_path / "models"
    models.mkdir()
    mans = export("hsmt4ft", work=work, models_dir=models, evaluate=False)
    man = json.loads((models / "hsmt4ft.json").read_text())
    assert man["training"]["equivariant"] == "d2" and mans["hsmt4ft"]["parameters"] == 8511
    best = read_checkpoint(work / "best.pt")
    plain = restore("hsmt4ft", best)
    x = np.random.default_rng(0).random((8, 1, 24, 24), dtype=np.float32)
    sess = ort.InferenceSession(str(models / "hsmt4ft.onnx"), providers=["CPUExecutionProvider"])
    got = sess.run(None, {sess.get_inputs()[0].name: x})[0].reshape(8, 3)
    flipped = sess.run(None, {sess.get_inputs()[0].name: x[..., ::-1].copy()})[0].reshape(8, 3)
    with torch.no_grad():
        assert np.abs(got - plain(torch.from_numpy(x)).numpy()).max() < 1e-5
    assert np.abs(flipped[:, 0] - (1 - got[:, 0])).max() < 1e-5  # the served graph is equivariant
    assert np.abs(flipped[:, 1:] - got[:, 1:]).max() < 1e-5


def test_init_from_refuses_a_plain_checkpoint_for_a_tied_run(tmp_path):
    from markerbench_hsmt4ft.training.train import train

    train(_cfg(tmp_path / "plain", equivariant=None, epochs=1, samples_per_epoch=64))
    with pytest.raises(ValueError, match="do not transfer"):
        train(_cfg(tmp_path / "tied", epochs=1, samples_per_epoch=64, init_from=str(tmp_path / "plain" / "best.pt")))
    train(_cfg(tmp_path / "tied2", epochs=1, samples_per_epoch=64, init_from=str(tmp_path / "plain" / "best.pt"),
               equivariant=None))  # plain from plain still works


def test_batch_norm_training_folds_back_into_the_plain_stack():
    from markerbench_hsmt4ft.training.reparam import BNConvStack

    torch.manual_seed(4)
    plain = M.build("hsmt4ft")
    x = torch.rand(256, 1, 24, 24)
    with torch.no_grad():
        ref = plain(x).clone()
    net = BNConvStack(plain)
    net.calibrate(x)
    with torch.no_grad():
        net.train()
        assert torch.allclose(net(x), ref, atol=1e-5)  # calibrated: the function is unchanged
        for bn in net.bns:  # any statistics and affine maps fold exactly
            bn.running_mean.uniform_(-0.5, 0.5)
            bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.2, 0.2)
        net.eval()
        folded = net.to_plain().eval()
        assert isinstance(folded, M.ConvStack)
        assert torch.allclose(folded(x), net(x), atol=1e-5)
        assert not torch.allclose(folded(x), ref, atol=1e-3)
