"""Training-side tests (torch): shapes, loss masking, transfer, resumable training, ONNX export.

Skipped cleanly without the ``train`` extra.
"""

import math
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("kornia")
pytest.importorskip("onnx")

from markerbench_hsmt4ft.catalog import SPECS  # noqa: E402
from markerbench_hsmt4ft.training import models as M  # noqa: E402
from markerbench_hsmt4ft.training.loss import eq3_loss  # noqa: E402
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint


@pytest.mark.parametrize("name", sorted(SPECS))
def test_shapes(name):
    torch.manual_seed(0)
    m = M.build(name)
    x = torch.rand(5, 1, 24, 24)
    y = m(x)
    assert y.shape == (5, SPECS[name].outputs)
    assert m.logits(x).shape == y.shape
    if SPECS[name].arch not in M.LINEAR_XY:
        assert float(y.min()) >= 0.0 and float(y.max()) <= 1.0
    elif y.shape[1] == 3:  # linear x, y; the confidence still through a sigmoid
        assert float(y[:, 2].min()) >= 0.0 and float(y[:, 2].max()) <= 1.0
    if SPECS[name].fully_conv:
        assert m.forward_map(torch.rand(2, 1, 40, 56)).shape[:2] == (2, SPECS[name].outputs)


def test_simpleconv_matches_the_paper():
    m = M.build("hsmt4ft")
    convs = [(c.in_channels, c.out_channels, c.kernel_size[0]) for c in m.convs]
    assert convs == [(1, 4, 3), (4, 8, 5), (8, 16, 5), (16, 8, 5), (8, 4, 5), (4, 3, 6)]
    assert 1.2e6 < M.macs(m) < 1.3e6  # "about 1.25 M multiply-adds per 24x24 patch"
    w = M.build("hsmt4ft-wider")
    assert [(c.in_channels, c.out_channels) for c in w.convs][:2] == [(1, 64), (64, 32)]


def test_heatmap_head():
    m = M.build("hsmt4ft-heatmap")
    logits, heat = m.logits_and_heatmap(torch.rand(3, 1, 24, 24))
    assert logits.shape == (3, 3) and heat.shape == (3, 24, 24)
    from markerbench_hsmt4ft.training.data import gaussian_heatmap

    g = gaussian_heatmap(torch.tensor([[11.5, 3.0], [float("nan"), float("nan")]]), (24, 24))
    assert g.shape == (2, 24, 24) and float(g[1].abs().max()) == 0.0
    assert abs(float(g[0, 3, 11]) - np.exp(-0.25 / 8)) < 1e-6  # pixel (11, 3) is 0.5 px from the centre


def test_centroid_is_numerically_safe():
    m = M.build("mixed-centroid")
    with torch.no_grad():
        m.conv3.bias.fill_(500.0)  # exp(500) would overflow without the max subtraction
    y = m(torch.rand(2, 1, 24, 24))
    assert torch.isfinite(y).all()


def test_loss_masks_position_of_negatives():
    logits = torch.tensor([[0.0, 0.0, 2.0], [3.0, -3.0, -2.0]])
    xy = torch.tensor([[0.5, 0.5], [0.1, 0.9]])
    p = torch.tensor([1.0, 0.0])
    loss, parts = eq3_loss(logits, xy, p, 576)
    # positive predicts exactly (0.5, 0.5); the negative's wild position must not count
    assert float(parts["pos"]) == pytest.approx(0.0, abs=1e-7)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(torch.tensor([2.0, -2.0]), p)
    assert float(loss) == pytest.approx(float(bce), rel=1e-6)
    # moving the positive's target adds K * d^2 / B
    loss2, _ = eq3_loss(logits, torch.tensor([[0.6, 0.5], [0.1, 0.9]]), p, 576)
    assert float(loss2 - loss) == pytest.approx(576 * 0.01 / 2, rel=1e-5)


def test_position_only_loss_averages_over_positives():
    logits = torch.zeros(4, 2)
    xy = torch.tensor([[0.6, 0.5], [0.5, 0.5], [0.0, 0.0], [1.0, 1.0]])
    p = torch.tensor([1.0, 1.0, 0.0, 0.0])
    loss, parts = eq3_loss(logits, xy, p, 576)
    assert float(loss) == pytest.approx(576 * 0.01 / 2, rel=1e-5)


def test_transfer_copies_weights_and_grows_the_last_layer():
    torch.manual_seed(1)
    src = M.build("hsmt4ft-pos")
    dst = M.build("hsmt4ft")
    copied = M.transfer(dst, src.state_dict())
    assert len(copied) == 12
    for a, b in zip(src.convs[:-1], dst.convs[:-1]):
        assert torch.equal(a.weight, b.weight) and torch.equal(a.bias, b.bias)
    assert torch.equal(dst.convs[-1].weight[:2], src.convs[-1].weight)
    assert dst.convs[-1].weight.shape[0] == 3
    hm = M.build("hsmt4ft-heatmap")
    assert len(M.transfer(hm, src.state_dict())) == 12


def test_transfer_widens_a_narrow_stack_without_changing_its_function():
    torch.manual_seed(2)
    src, dst = M.build("hsmt4ft"), M.build("hsmt4ft-wider")
    assert len(M.transfer(dst, src.state_dict())) == 12
    x = torch.rand(16, 1, 24, 24)
    with torch.no_grad():
        assert float((src(x) - dst(x)).abs().max()) < 1e-5
    # the copies of a channel get unequal shares of the next layer's weight (symmetry broken)
    w1 = dst.convs[1].weight  # (32, 64, 5, 5): input channels 4.. are copies of 0..3
    assert w1.shape[1] == 64 and not torch.allclose(w1[:, 0], w1[:, 4:].mean(1))
    assert M.widen(M.build("hsmt4ft-s2"), src.state_dict()) == []  # different depth/kernels: no widening
    pos_wider = M.build("hsmt4ft-pos-wider")  # wider and position-only: x, y of the narrow full net
    assert len(M.transfer(pos_wider, src.state_dict())) == 12
    with torch.no_grad():
        assert float((pos_wider(x) - src(x)[:, :2]).abs().max()) < 1e-5


def _cfg(tmp, **kw):
    from markerbench_hsmt4ft.training.train import TrainConfig

    base = dict(model="hsmt4ft", dataset="synthetic-easy", epochs=2, samples_per_epoch=96, batch_size=16, val_n=32,
                threads=1, work=str(tmp), progress=False, seed=3)
    base.update(kw)
    return TrainConfig(**base)


def _state(work):
    ck = read_checkpoint(work / "last.pt")
    return ck


def _same(a, b):
    assert a["state"]["epoch"] == b["state"]["epoch"] and a["state"]["step"] == b["state"]["step"]
    assert a["state"]["samples_seen"] == b["state"]["samples_seen"]
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    for k in sa:
        for f in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[k][f], sb[k][f])
    la = [(r["train_loss"], r["val_loss"]) for r in a["state"]["log"]]
    lb = [(r["train_loss"], r["val_loss"]) for r in b["state"]["log"]]
    assert la == lb


def test_training_resumes_exactly(tmp_path):
    from markerbench_hsmt4ft.training.train import train

    straight, killed, epochwise = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    train(_cfg(straight))
    # killed in the middle of epoch 0, then resumed
    out = train(_cfg(killed, stop_after_steps=4))
    assert out["stopped"] == "stop_after_steps"
    assert _state(killed)["state"]["step"] == 4
    train(_cfg(killed, resume=True))
    _same(_state(straight), _state(killed))
    # one epoch, then more epochs asked for
    train(_cfg(epochwise, epochs=1))
    train(_cfg(epochwise, resume=True))
    _same(_state(straight), _state(epochwise))
    assert (straight / "loss_log.csv").read_text().count("\n") == 3
    assert (straight / "loss.png").exists() and (straight / "best.pt").exists()
    with pytest.raises(FileExistsError):
        train(_cfg(straight))
    with pytest.raises(ValueError):
        train(_cfg(straight, resume=True, batch_size=8))


def test_batch_size_defaults_to_32_and_a_resume_keeps_the_checkpoints(tmp_path):
    from markerbench_hsmt4ft.training.train import DEFAULT_BATCH_SIZE, train

    assert DEFAULT_BATCH_SIZE == 32
    fresh, straight, killed = tmp_path / "f", tmp_path / "a", tmp_path / "b"
    train(_cfg(fresh, batch_size=None, epochs=1, samples_per_epoch=64))
    ck = _state(fresh)
    adam_steps = int(ck["optimizer"]["state"][0]["step"])
    assert ck["config"]["batch_size"] == 32 and adam_steps == 2  # 64 samples in batches of 32
    # a run at batch 16, killed, then resumed without --batch-size: it goes on at 16, exactly
    train(_cfg(straight))
    train(_cfg(killed, stop_after_steps=4))
    train(_cfg(killed, resume=True, batch_size=None))
    assert _state(killed)["config"]["batch_size"] == 16
    _same(_state(straight), _state(killed))


def test_val_n_defaults_to_16000_and_a_resume_keeps_the_checkpoints(tmp_path, monkeypatch):
    from markerbench_hsmt4ft.training import train as T

    assert T.DEFAULT_VAL_N == 16000
    monkeypatch.setattr(T, "DEFAULT_VAL_N", 40)  # the default's path, at a test's size
    fresh, killed = tmp_path / "f", tmp_path / "b"
    T.train(_cfg(fresh, val_n=None, epochs=1))
    assert _state(fresh)["config"]["val_n"] == 40
    # a run validated on 32 samples, killed, then resumed without --val-n: it keeps 32
    T.train(_cfg(killed, stop_after_steps=4))
    T.train(_cfg(killed, resume=True, val_n=None))
    assert _state(killed)["config"]["val_n"] == 32
    with pytest.raises(ValueError, match="val-n"):
        T.train(_cfg(tmp_path / "z", val_n=0))


def test_ema_weights_are_validated_saved_and_resumed(tmp_path):
    from markerbench_hsmt4ft.training.train import Trainer, train

    straight, killed = tmp_path / "a", tmp_path / "b"
    train(_cfg(straight, ema=0.9, epochs=1))  # one epoch: best.pt is that epoch's end, as last.pt
    last, best = _state(straight), read_checkpoint(straight / "best.pt")
    ema = {k[len("module."):]: v for k, v in last["ema"].items() if k.startswith("module.")}
    assert set(ema) == set(last["model"])
    assert any(not torch.equal(ema[k], last["model"][k]) for k in ema)  # the average is not the raw weights
    assert all(torch.equal(best["model"][k], ema[k]) for k in ema)  # best.pt holds the averaged weights
    train(_cfg(killed, ema=0.9, epochs=1, stop_after_steps=4))
    train(_cfg(killed, ema=0.9, epochs=1, resume=True))
    again = _state(killed)
    assert all(torch.equal(again["ema"][k], last["ema"][k]) for k in last["ema"])
    with pytest.raises(ValueError, match="ema"):
        Trainer(_cfg(tmp_path / "c", ema=1.5)).setup()


def test_init_from_a_trained_position_net(tmp_path):
    from markerbench_hsmt4ft.training.train import Trainer

    train_pos = Trainer(_cfg(tmp_path / "hsmt4ft-pos", model="hsmt4ft-pos", epochs=1))
    train_pos.run()
    t = Trainer(_cfg(tmp_path / "hsmt4ft", init_from="hsmt4ft-pos", epochs=1))
    t.setup()
    src = read_checkpoint(tmp_path / "hsmt4ft-pos" / "best.pt")["model"]
    assert torch.equal(t.model.convs[2].weight, src["convs.2.weight"])
    assert t.transfer_note and len(t.transfer_note["copied"]) == 12


def test_augmentations_keep_shape_and_range():
    from markerbench_hsmt4ft.training.augment import Augmenter, Curriculum, bayer_mosaic

    c = Curriculum.parse("1,2,3", "synthetic-easy")
    assert [c.stage(e) for e in range(5)] == ["easy", "blur", "noise", "bloom", "bloom"]
    assert Curriculum.parse("auto", "synthetic-easy").starts is None
    aug = Augmenter()
    x = torch.rand(8, 1, 24, 24)
    torch.manual_seed(0)
    y = aug(x, "bloom")
    assert y.shape == x.shape and float(y.min()) >= 0 and float(y.max()) <= 1
    m = bayer_mosaic(torch.full((2, 1, 4, 4), 0.5))
    assert m.shape == (2, 1, 4, 4) and float(m[0, 0, 0, 1]) == pytest.approx(0.5)  # green site unchanged


def test_s2_refine_crops_the_window_around_the_estimate():
    m = M.build("hsmt4ft-s2-refine")
    x = torch.rand(4, 1, 24, 24)
    est = torch.tensor([[11.2, 11.9], [3.0, 20.5], [-8.0, 30.0], [17.99, 6.0]])
    window, origin = m.crop(x, est)
    assert window.shape == (4, 1, 12, 12)
    padded = torch.nn.functional.pad(x, (6, 6, 6, 6), mode="replicate")
    for i in range(4):
        ox, oy = (int(v) + 6 for v in origin[i])
        assert torch.equal(window[i, 0], padded[i, 0, oy : oy + 12, ox : ox + 12])
    # The estimate lands in the window's middle pixel pair (5 <= est - origin < 6) ...
    assert torch.all((est[[0, 1, 3]] - origin[[0, 1, 3]] >= 5) & (est[[0, 1, 3]] - origin[[0, 1, 3]] < 6))
    # ... unless it lies off the padded patch, where the window stops at the padding.
    assert origin[2].tolist() == [-6.0, 18.0]


def test_s2_refine_trains_the_refiner_only_and_keeps_the_trunks_confidence():
    torch.manual_seed(0)
    s2 = M.build("hsmt4ft-s2")
    m = M.build("hsmt4ft-s2-refine")
    assert M.transfer(m, s2.state_dict())  # trunk.convs.* from the s2 checkpoint
    trunk0 = {k: v.clone() for k, v in m.trunk.state_dict().items()}
    refine0 = {k: v.clone() for k, v in m.refine.state_dict().items()}
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    m.train()
    x = torch.rand(8, 1, 24, 24)
    loss, _ = eq3_loss(m.logits(x), torch.full((8, 2), 0.5), torch.ones(8), 576, linear_xy=True)
    loss.backward()
    opt.step()
    assert all(torch.equal(v, trunk0[k]) for k, v in m.trunk.state_dict().items())
    assert any(not torch.equal(v, refine0[k]) for k, v in m.refine.state_dict().items())
    m.eval()
    with torch.no_grad():
        assert torch.allclose(m(x)[:, 2], s2(x)[:, 2])


@pytest.mark.parametrize("name", ["hsmt4ft", "mixed-centroid-bayer", "hsmt4ft-s2-refine"])
def test_export_matches_torch(tmp_path, name):
    from markerbench_hsmt4ft.training.export import export_onnx, real_samples, verify

    torch.manual_seed(0)
    m = M.build(name).eval()
    fully = SPECS[name].fully_conv
    path = tmp_path / f"{name}.onnx"
    export_onnx(m, path, fully)
    diffs = verify(m, path, fully, real_samples("synthetic-easy", 16))  # asserts < 1e-4
    assert max(diffs.values()) < 1e-4 and "batch1" in diffs
    if fully:
        assert "frame_40x56" in diffs


def test_int8_keeps_the_output_layer_fp32(tmp_path):
    import onnx

    from markerbench_hsmt4ft.training.export import export_onnx, output_layer_nodes, to_int8

    torch.manual_seed(0)
    export_onnx(M.build("hsmt4ft").eval(), tmp_path / "m.onnx", True)
    fp32 = onnx.load(str(tmp_path / "m.onnx"))
    ops = {n.name: n.op_type for n in fp32.graph.node}
    assert [ops[n] for n in output_layer_nodes(fp32)] == ["Conv", "Sigmoid"]
    to_int8(tmp_path / "m.onnx", tmp_path / "q.onnx", "synthetic-easy", 64)
    q = onnx.load(str(tmp_path / "q.onnx"))
    made_by = {o: n for n in q.graph.node for o in n.output}
    convs = [n for n in q.graph.node if n.op_type == "Conv"]
    assert len(convs) == 6
    quantised = [made_by.get(c.input[1]) is not None and made_by[c.input[1]].op_type == "DequantizeLinear"
                 for c in convs]
    assert quantised == [True] * 5 + [False]  # every conv but the output layer reads int8 weights


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SPECS))
def test_export_every_variant(tmp_path, name):
    from markerbench_hsmt4ft.training.export import export_onnx, real_samples, verify

    m = M.build(name).eval()
    fully = SPECS[name].fully_conv
    export_onnx(m, tmp_path / "m.onnx", fully)
    verify(m, tmp_path / "m.onnx", fully, real_samples("synthetic-easy", 16))


def test_mixed_training_draws_half_of_each_batch_from_the_second_dataset(tmp_path):
    from markerbench_hsmt4ft.training import data as D
    from markerbench_hsmt4ft.training.train import Trainer, train

    easy, medium = D.dataset("synthetic-easy"), D.dataset("synthetic-medium")
    stream = D.TrainStream(easy, 1, 64, 16, 0, mix=medium)
    batches = list(stream)
    assert len(batches) == stream.batches_per_epoch() == 4
    x = torch.cat([b.x for b in batches])
    # epoch 1's share of each dataset: easy train samples [32, 64) and medium's [32, 64)
    want = torch.cat([D.chunk_tensors(c).x for c in easy.iter_chunks("train", 32, 64, start=32)]
                     + [D.chunk_tensors(c).x for c in medium.iter_chunks("train", 32, 64, start=32)])
    key = lambda t: sorted(t.flatten(1).sum(1).tolist())  # noqa: E731
    assert key(x) == key(want)
    assert not torch.equal(batches[0].x, want[:16])  # shuffled together, not one dataset after the other
    val = D.validation_set(easy, 10, mix=medium)
    assert len(val.x) == 10
    # a resumed mixed run is the same run
    a, b = tmp_path / "a", tmp_path / "b"
    train(_cfg(a, mix="synthetic-medium", epochs=1))
    train(_cfg(b, mix="synthetic-medium", epochs=1, stop_after_steps=3))
    train(_cfg(b, mix="synthetic-medium", epochs=1, resume=True))
    _same(_state(a), _state(b))
    with pytest.raises(ValueError, match="mix"):
        Trainer(_cfg(tmp_path / "c", mix="synthetic-hard")).setup()


def test_random_mirrors_move_the_targets_with_the_image():
    from markerbench_hsmt4ft.training.augment import random_mirrors

    torch.manual_seed(0)
    n = 64
    x = torch.zeros(n, 1, 24, 24)
    cols, rows = torch.randint(0, 24, (n,)), torch.randint(0, 24, (n,))
    x[torch.arange(n), 0, rows, cols] = 1.0  # one bright pixel per image, at its target
    xy_px = torch.stack([cols, rows], 1).float()
    xy_px[0] = float("nan")  # a negative
    xy = torch.where(torch.isnan(xy_px), torch.full_like(xy_px, 0.5), (xy_px + 0.5) / 24)
    mx, mxy, mpx = random_mirrors(x, xy, xy_px)
    where = torch.stack([mx[:, 0].amax(1).argmax(1), mx[:, 0].amax(2).argmax(1)], 1).float()
    assert torch.equal(where[1:], mpx[1:])  # the bright pixel is where the mapped target says
    assert torch.allclose(mxy[1:], (mpx[1:] + 0.5) / 24)
    assert torch.isnan(mpx[0]).all() and torch.equal(mxy[0], torch.tensor([0.5, 0.5]))
    flipped = (mpx[1:] != xy_px[1:]).any(1).float().mean()
    assert 0.5 < float(flipped) < 0.95  # about 3/4 of the images get at least one mirror


def test_charbonnier_position_loss_is_squared_near_zero_and_linear_far_out():
    from markerbench_hsmt4ft.training.loss import charbonnier

    # Normalised targets on a 24 x 24 patch: an offset of d px is d / 24 in each unit.
    p = torch.tensor([1.0, 1.0])
    target = torch.tensor([[0.5, 0.5], [0.5, 0.5]])
    for d_px, close in ((0.01, True), (6.0, False)):
        pred = target + torch.tensor([[d_px / 24, 0.0], [0.0, d_px / 24]])
        logits = torch.cat([torch.logit(pred), torch.full((2, 1), 5.0)], 1)
        plain, _ = eq3_loss(logits, target, p, 576)
        robust, _ = eq3_loss(logits, target, p, 576, robust_scale_px=0.5)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits[:, 2], p)
        if close:  # well under the scale: the paper's squared error
            assert float(robust - bce) == pytest.approx(float(plain - bce), rel=1e-3)
        else:  # far above it: 2 s |e| - 2 s^2, much less than e^2
            assert float(robust - bce) == pytest.approx(2 * 0.5 * 6.0 - 2 * 0.25, rel=0.01)
            assert float(robust - bce) < 0.2 * float(plain - bce)
    e2 = torch.tensor([0.0, 1e-4, 100.0])
    assert torch.allclose(charbonnier(e2, 0.5), torch.tensor([0.0, 1e-4, 2 * 0.25 * (math.sqrt(401) - 1)]), rtol=1e-3)


def test_a_robust_mask_keeps_the_squared_error_on_the_unmarked_samples():
    # two positives 6 px off: the marked one gets the Charbonnier, the other Eq. 3's square
    p = torch.tensor([1.0, 1.0])
    target = torch.tensor([[0.5, 0.5], [0.5, 0.5]])
    pred = target + torch.tensor([[6.0 / 24, 0.0], [6.0 / 24, 0.0]])
    logits = torch.cat([torch.logit(pred), torch.full((2, 1), 5.0)], 1)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits[:, 2], p)
    plain, _ = eq3_loss(logits, target, p, 576)
    robust, _ = eq3_loss(logits, target, p, 576, robust_scale_px=0.5)
    mixed, _ = eq3_loss(logits, target, p, 576, robust_scale_px=0.5, robust_mask=torch.tensor([True, False]))
    assert float(mixed - bce) == pytest.approx(0.5 * (float(plain - bce) + float(robust - bce)), rel=1e-4)
    none, _ = eq3_loss(logits, target, p, 576, robust_scale_px=0.5, robust_mask=torch.tensor([False, False]))
    assert float(none) == pytest.approx(float(plain), rel=1e-5)
