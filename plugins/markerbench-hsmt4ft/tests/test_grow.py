"""Layer-by-layer insertion (paper Sec. III-D): held layers are identities, inserted ones
follow the paper's initialisation, and a grown run resumes exactly."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("kornia")

from markerbench_hsmt4ft.training import grow as G  # noqa: E402
from markerbench_hsmt4ft.training import models as M  # noqa: E402
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint


def test_a_held_valid_layer_crops_and_replicates_channels():
    net = M.build("hsmt4ft")
    conv = G.convs_of(net)[2]  # 8 -> 16, 5x5 valid
    G.identity_(conv)
    x = torch.randn(3, 8, 14, 14)
    want = x[:, [o % 8 for o in range(16)], 2:-2, 2:-2]
    assert torch.equal(conv(x), want)


def test_a_held_same_padded_layer_passes_the_map_through():
    net = M.build("mixed-centroid")
    conv = G.convs_of(net)[2]  # conv3, 8 -> 16, 'same'
    G.identity_(conv)
    x = torch.randn(2, 8, 24, 24)
    assert torch.equal(conv(x), x[:, [o % 8 for o in range(16)]])


def test_insertion_keeps_the_mean_and_doubles_the_variance():
    conv = torch.nn.Conv2d(16, 16, 5, padding=2)
    G.insert_(conv, torch.Generator().manual_seed(0), var=1.0)
    c = 2
    centre = conv.weight[range(16), range(16), c, c]
    noise = conv.weight.clone()
    noise[range(16), range(16), c, c] -= 1.0
    assert abs(float(noise.detach().mean())) < 0.01 and abs(float(centre.detach().mean()) - 1.0) < 0.1
    x = torch.randn(8, 16, 32, 32)
    with torch.no_grad():
        y = conv(x)[..., 4:-4, 4:-4]  # away from the zero padding
    ratio = float(y.var() / x.var())
    assert 1.7 < ratio < 2.3, ratio
    assert float(y.mean() - x.mean()) == pytest.approx(0.0, abs=0.05)


def test_grow_specs_are_checked():
    net = M.build("hsmt4ft")
    assert G.insertable(net) == [0, 1, 2, 3, 4]  # the 6x6 output layer cannot be an identity
    assert G.parse_grow("2:10,3:20", net) == [(2, 10), (3, 20)]
    assert G.parse_grow(None, net) == []
    for bad, why in (("5:3", "cannot be held"), ("2:0", "epoch 1"), ("2-3", "LAYER:EPOCH"), ("2:3,2:4", "twice")):
        with pytest.raises(ValueError, match=why):
            G.parse_grow(bad, net)
    assert 0 not in G.insertable(M.build("hsmt4ft-s2"))  # stride-2 4x4 first conv


def _cfg(tmp, **kw):
    from markerbench_hsmt4ft.training.train import TrainConfig

    base = dict(model="hsmt4ft", dataset="synthetic-easy", epochs=3, samples_per_epoch=64, batch_size=16, val_n=32,
                threads=1, work=str(tmp), progress=False, seed=5, grow="2:1,3:2")
    base.update(kw)
    return TrainConfig(**base)


def _ckpt(work):
    return read_checkpoint(work / "last.pt")


def test_layers_stay_identities_until_their_epoch_then_train(tmp_path):
    from markerbench_hsmt4ft.training.train import train

    ident = M.build("hsmt4ft")
    for i in (2, 3):
        G.identity_(G.convs_of(ident)[i])
    ident = ident.state_dict()
    train(_cfg(tmp_path / "a", epochs=1))
    after0 = _ckpt(tmp_path / "a")
    for k in ("convs.2.weight", "convs.3.weight"):
        assert torch.equal(after0["model"][k], ident[k]), k  # held through epoch 0
    assert not torch.equal(after0["model"]["convs.1.weight"], ident["convs.1.weight"])  # the rest trained
    assert after0["state"]["grown"] == []
    train(_cfg(tmp_path / "a", epochs=2, resume=True))
    after1 = _ckpt(tmp_path / "a")
    assert after1["state"]["grown"] == [2]
    assert not torch.equal(after1["model"]["convs.2.weight"], ident["convs.2.weight"])
    assert torch.equal(after1["model"]["convs.3.weight"], ident["convs.3.weight"])


def test_a_grown_run_resumes_exactly(tmp_path):
    from markerbench_hsmt4ft.training.train import train

    straight, killed = tmp_path / "a", tmp_path / "b"
    train(_cfg(straight, ema=0.9))
    train(_cfg(killed, ema=0.9, stop_after_steps=6))  # killed in epoch 1, after the first insertion
    assert _ckpt(killed)["state"]["grown"] == [2]
    train(_cfg(killed, ema=0.9, resume=True))
    a, b = _ckpt(straight), _ckpt(killed)
    assert a["state"]["grown"] == b["state"]["grown"] == [2, 3]
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    for k in a["ema"]:
        assert torch.equal(a["ema"][k], b["ema"][k]), k
    with pytest.raises(ValueError, match="grow"):
        train(_cfg(killed, resume=True, grow="2:1"))
