"""``markerbench train --curriculum flight-test``: the parser, the schedule, every augmentation's
shapes and range, exact target mapping of the geometric ones, hard negatives without an X-corner,
reproducibility, and a tiny run that trains, resumes exactly and records the curriculum in export."""

import json
import math
from itertools import pairwise

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("kornia")
cv2 = pytest.importorskip("cv2")

from markerbench_hsmt4ft.training import curricula as CU
from markerbench_hsmt4ft.training import flight as FL
from markerbench_hsmt4ft.training.augment import Curriculum, parse_curriculum
from markerbench_hsmt4ft.training.data import Batch
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint

W = 24
HARD_CHESS = FL.HARD_KINDS.index("chessboard")


def markers(n: int, seed: int = 1, lo: float = 8.0, hi: float = 15.0):
    """n high-contrast Secchi disks (box-filtered renders): (n, 1, 24, 24) in [0, 1] and (n, 2) centres."""
    from markerbench.datasets.synthetic.geometry import MarkerParams
    from markerbench.datasets.synthetic.render import render_batch

    rng = np.random.default_rng(seed)
    p = MarkerParams(x=rng.uniform(lo, hi, n), y=rng.uniform(lo, hi, n), sx=rng.uniform(12, 20, n),
                     sy=rng.uniform(12, 20, n), r1=rng.uniform(0, np.pi, n), r2=rng.uniform(0, np.pi, n),
                     dark=np.full(n, 30.0), bright=np.full(n, 220.0), background=np.full(n, 120.0))
    img = torch.from_numpy(render_batch(p, (W, W)) / 255.0).float()[:, None]
    return img, torch.tensor(np.stack([p.x, p.y], 1), dtype=torch.float32)


def batch_of(img: torch.Tensor, xy_px: torch.Tensor, p: torch.Tensor) -> Batch:
    xy = torch.where(p[:, None] > 0, (xy_px + 0.5) / W, torch.full_like(xy_px, 0.5))
    return Batch(img, xy, p, torch.where(p[:, None] > 0, xy_px, torch.full_like(xy_px, float("nan"))))


def only(op: str) -> CU.NamedCurriculum:
    """A curriculum that applies ``op`` alone to every sample (no clean share, probability 1)."""
    return CU.NamedCurriculum("only-" + op, (CU.Stage("s", 0, 1, (op,)),), clean_share=0.0, ops={op: (1.0, "")})


def subpix(img: np.ndarray, start: np.ndarray) -> np.ndarray:
    c = np.array([[start]], np.float32)
    cv2.cornerSubPix(np.ascontiguousarray(img, np.float32), c, (4, 4), (-1, -1),
                     (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    return c[0, 0]


# -- the parser and the schedule ---------------------------------------------------------
def test_the_parser_accepts_the_name_keeps_the_old_forms_and_rejects_unknown_ones():
    assert parse_curriculum("flight-test", "synthetic-easy") is FL.FLIGHT_TEST
    assert parse_curriculum(" Flight-Test ", "synthetic-medium") is FL.FLIGHT_TEST
    assert parse_curriculum("none", "synthetic-medium") == Curriculum(None)
    assert parse_curriculum("auto", "synthetic-easy") == Curriculum(None)
    assert parse_curriculum("auto", "synthetic-medium") == Curriculum((5, 10, 15))
    assert parse_curriculum("1,2,3", "synthetic-easy").stage(2) == "noise"
    for bad in ("flight-tset", "3,2,1", "1,2", "fast"):
        with pytest.raises(ValueError, match="expected none, auto, flight-test or three ascending epochs"):
            parse_curriculum(bad, "synthetic-easy")
    with pytest.raises(ValueError, match="grey-input"):
        parse_curriculum("flight-test", "synthetic-bayer", raw=True)


def test_the_command_line_takes_the_name_and_refuses_a_typo(capsys):
    from markerbench.commands.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["train", "hsmt4ft", "--curriculum", "flight-test"]).curriculum == "flight-test"
    assert parser.parse_args(["train", "hsmt4ft", "--curriculum", "2,4,6"]).curriculum == "2,4,6"
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "hsmt4ft", "--curriculum", "flight-tset"])
    assert "curriculum 'flight-tset': expected none, auto, flight-test" in capsys.readouterr().err


def test_the_schedule_ramps_monotonically_and_is_described():
    cur = FL.FLIGHT_TEST
    ops = [op for st in cur.stages for op in st.ops]
    assert sorted(ops) == sorted(CU.OPS) and len(ops) == len(set(ops))  # every augmentation in one stage
    rows = [cur.strengths(e) for e in range(40)]
    for st in cur.stages:
        for op in st.ops:
            s = [r[op] for r in rows]
            assert all(b >= a for a, b in pairwise(s)), op
            assert s[st.start - 1] == 0.0 and 0.0 < s[st.start] < 1.0 and s[st.start + st.ramp - 1] == 1.0, op
    assert rows[0] == {op: 0.0 for op in ops} and cur.stage(0) == "easy"
    assert cur.stage(39) == max(cur.stages, key=lambda s: s.start).name
    text = cur.describe()
    assert text.startswith("flight-test") and all(f"{s.name} from epoch {s.start}" in text for s in cur.stages)
    rec = json.loads(json.dumps(cur.record()))
    assert rec["name"] == "flight-test" and [s["name"] for s in rec["stages"]] == [s.name for s in cur.stages]


# -- each augmentation ---------------------------------------------------------------------
@pytest.mark.parametrize("op", sorted(CU.OPS))
def test_each_augmentation_keeps_shape_dtype_and_range_and_changes_the_image(op):
    img, xy_px = markers(16)
    hn, _ = FL.hard_negatives(16, kinds=torch.arange(16) % len(FL.HARD_KINDS))
    p = torch.cat([torch.ones(16), torch.zeros(16)])
    b = batch_of(torch.cat([img, hn]), torch.cat([xy_px, torch.zeros(16, 2)]), p)
    torch.manual_seed(0)
    out = FL.FlightTestAugmenter(only(op))(b, {op: 1.0})
    assert out.x.shape == b.x.shape and out.x.dtype == torch.float32
    assert out.xy.shape == b.xy.shape and out.p.shape == b.p.shape and out.xy_px.shape == b.xy_px.shape
    assert torch.isfinite(out.x).all() and float(out.x.min()) >= 0.0 and float(out.x.max()) <= 1.0
    changed = (out.x - b.x).abs().flatten(1).amax(1) > 0.5 / 255
    if op == "hard_negatives":  # negatives only, each replaced
        assert changed[16:].all() and not changed[:16].any()
    else:  # a strength drawn near 0 (or salt and pepper hitting no pixel) may leave a few alone
        assert changed.float().mean() >= 0.75, op
    if op not in ("perspective", "scale"):  # only geometry moves targets
        assert torch.equal(out.p, b.p) and torch.equal(out.xy, b.xy)
        assert torch.equal(torch.nan_to_num(out.xy_px, -1.0), torch.nan_to_num(b.xy_px, -1.0))


def test_blur_kernels_are_normalised_and_centred():
    # a centred, symmetric kernel moves no point-symmetric structure: the X-corner target stays
    g = FL.gaussian_kernels(torch.tensor([0.0, 0.7, 3.0]))
    t = torch.arange(g.shape[1], dtype=torch.float32) - FL.BLUR_RADIUS
    assert torch.allclose(g.sum(1), torch.ones(3)) and (g @ t).abs().max() < 1e-6
    assert g[0, FL.BLUR_RADIUS] == pytest.approx(1.0)  # sigma 0: the identity
    m = FL.motion_kernels(torch.tensor([0.0, 4.0, 3.0 * math.sqrt(12)]), torch.tensor([0.3, 1.0, 2.5]))
    yy, xx = torch.meshgrid(t, t, indexing="ij")
    assert torch.allclose(m.sum((1, 2)), torch.ones(3))
    assert (m * xx).sum((1, 2)).abs().max() < 1e-5 and (m * yy).sum((1, 2)).abs().max() < 1e-5
    # the spread along the motion is the sigma asked for, 3 px, plus what the bilinear splat adds
    # (at most 1/4 px^2 of variance: sqrt(9.25) = 3.04)
    along = (m[2] * (xx * math.cos(2.5) + yy * math.sin(2.5)) ** 2).sum().sqrt()
    assert 3.0 <= float(along) <= 3.05


# -- geometry: the target moves with the image ---------------------------------------------
def test_a_quarter_turn_about_the_patch_centre_is_an_exact_pixel_permutation():
    # A 90 deg turn about (11.5, 11.5) maps pixel centres onto pixel centres, so bilinear warping
    # is exact; a half-pixel slip in the convention would turn about (12, 12) and move everything 1 px.
    img, xy_px = markers(4)
    c = torch.full((4, 2), (W - 1) / 2.0, dtype=torch.float64)
    zero, one = torch.zeros(4, dtype=torch.float64), torch.ones(4, dtype=torch.float64)
    h = FL.translation(c) @ FL.tilt_homography(zero, zero, one * 100, one * (math.pi / 2), one) @ FL.translation(-c)
    got = FL.warp(img, h)
    src = img[:, 0].numpy()
    want = np.empty_like(src)
    ys, xs = np.mgrid[0:W, 0:W]
    want[:, xs, (W - 1) - ys] = src[:, ys, xs]  # pixel (x, y) -> (23 - y, x): row x, column 23 - y
    assert np.abs(got[:, 0].numpy() - want).max() < 1e-5
    mapped = FL.map_points(h, xy_px.double())
    assert torch.allclose(mapped, torch.stack([(W - 1) - xy_px[:, 1], xy_px[:, 0]], 1).double(), atol=1e-9)


def test_random_geometry_moves_the_x_corner_to_the_mapped_target():
    # Full strength (tilt to 60 deg, any rotation, scale 0.65-1.8x). cv2.cornerSubPix finds the
    # X-corner on the unwarped renders within 0.11 px (max; 0.05 mean); after bilinear warping its
    # error grows to about 0.08 px median and 0.3 px at worst (strong foreshortening), so the
    # bounds are 0.15 px median, 0.45 px max. A slip of half a pixel in the convention (the
    # homography applied in pixel-edge coordinates) lands 0.3 px or more off in the median.
    n = 48
    img, xy_px = markers(n)
    hit = torch.ones(n, dtype=torch.bool)
    e0 = [np.hypot(*(subpix(i[0].numpy(), t.numpy() + [0.6, -0.5]) - t.numpy())) for i, t in zip(img, xy_px)]
    assert max(e0) < 0.15
    torch.manual_seed(0)
    x2, t2 = FL.random_geometry(img, xy_px, 1.0, 1.0, hit, hit)
    assert ((t2 >= FL.TARGET_MARGIN) & (t2 <= W - 1 - FL.TARGET_MARGIN)).all()
    assert (t2 - xy_px).abs().max() > 2.0  # it did move them
    found = np.array([subpix(i[0].numpy(), t.numpy() + [0.6, -0.5]) for i, t in zip(x2, t2)])
    err = np.hypot(*(found - t2.numpy()).T)
    assert np.median(err) < 0.15 and err.max() < 0.45
    # the same draw, homography applied to pixel-edge coordinates (x + 0.5), then back
    torch.manual_seed(0)
    _, slipped = FL.random_geometry(img, xy_px + 0.5, 1.0, 1.0, hit, hit)
    assert np.median(np.hypot(*(found - (slipped - 0.5).numpy()).T)) > 0.3


def test_the_augmenter_keeps_normalised_and_pixel_targets_consistent():
    img, xy_px = markers(32)
    b = batch_of(img, xy_px, torch.ones(32))
    cur = CU.NamedCurriculum("geo", (CU.Stage("g", 0, 1, ("perspective", "scale")),), clean_share=0.25,
                             ops={"perspective": (1.0, ""), "scale": (1.0, "")})
    torch.manual_seed(3)
    out = FL.FlightTestAugmenter(cur)(b, cur.full())
    moved = (out.xy_px - b.xy_px).abs().amax(1) > 1e-4
    assert 0 < int(moved.sum()) < 32  # the clean share stays as generated
    assert torch.allclose(out.xy, (out.xy_px + 0.5) / W, atol=1e-6)
    assert torch.equal(out.x[~moved], b.x[~moved])



def test_the_augmenter_marks_the_samples_outside_the_clean_share():
    img, xy_px = markers(64)
    b = batch_of(img, xy_px, torch.ones(64))
    cur = CU.NamedCurriculum("blur", (CU.Stage("b", 0, 1, ("gaussian_blur",)),), clean_share=0.5,
                             ops={"gaussian_blur": (1.0, "")})
    torch.manual_seed(5)
    out = FL.FlightTestAugmenter(cur)(b, cur.full())
    assert out.augmented is not None and out.augmented.dtype == torch.bool and out.augmented.shape == (64,)
    assert 10 < int(out.augmented.sum()) < 54
    # every sample in the clean share is exactly as generated; (nearly) every marked one is blurred
    assert torch.equal(out.x[~out.augmented], b.x[~out.augmented])
    changed = (out.x - b.x).abs().flatten(1).amax(1) > 0
    assert float(changed[out.augmented].float().mean()) > 0.9
    assert out.augmented.shape == FL.FlightTestAugmenter(cur).fixed(b, seed=1).augmented.shape

# -- hard negatives ----------------------------------------------------------------------------
def x_corner_points(img: torch.Tensor, step: float = 0.25, lo: float = 4.0, hi: float = 19.0,
                    tol_deg: float = 8.0, min_contrast: float = 0.08) -> torch.Tensor:
    """(H, W) image -> (k, 2) points (px) where it looks like an X-corner: on rings of radius 2, 3
    and 4 px about the point the image, thresholded at each ring's mid-level, changes side exactly
    4 times and at the same angles on every ring (within ``tol_deg``): four alternating sectors
    meeting at the point. Edges and L- or T-junctions change 2 times; a bar, a stroke's end or
    joint, or two lines converging elsewhere change at angles that depend on the radius."""
    from torch.nn import functional as F

    h, w = img.shape
    g = torch.arange(lo, hi + 1e-9, step)
    cy, cx = (t.flatten() for t in torch.meshgrid(g, g, indexing="ij"))
    n_ang = 64
    ang = torch.arange(n_ang) * 2 * math.pi / n_ang
    ok = torch.ones(len(cx), dtype=torch.bool)
    changes = []
    for r in (2.0, 3.0, 4.0):
        sx, sy = cx[:, None] + r * torch.cos(ang)[None], cy[:, None] + r * torch.sin(ang)[None]
        grid = torch.stack([2 * sx / (w - 1) - 1, 2 * sy / (h - 1) - 1], -1)[None]
        ring = F.grid_sample(img[None, None].float(), grid, mode="bilinear", align_corners=True)[0, 0]
        top, bottom = ring.max(1).values, ring.min(1).values
        side = ring > (0.5 * (top + bottom))[:, None]
        change = side != torch.roll(side, -1, 1)
        ok &= (top - bottom > min_contrast) & (change.sum(1) == 4)
        changes.append(change)
    idx = torch.arange(n_ang)
    d = (idx[:, None] - idx[None]).abs()
    close = (torch.minimum(d, n_ang - d) <= round(tol_deg / (360 / n_ang))).float()

    def within(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # every change of b near one of a
        return (b & ~((a.float() @ close) > 0)).sum(1) == 0

    for i in (0, 1):
        ok &= within(changes[i], changes[2]) & within(changes[2], changes[i])
    return torch.stack([cx[ok], cy[ok]], 1)


def test_the_x_corner_check_finds_the_markers_it_is_used_to_rule_out():
    img, xy_px = markers(24, seed=5, lo=5.0, hi=18.0)
    for im, t in zip(img, xy_px):
        pts = x_corner_points(im[0])
        assert len(pts) and float(torch.hypot(*(pts - t).T).min()) < 0.5


def test_hard_negatives_have_no_x_corner_and_label_0():
    torch.manual_seed(0)
    kinds = torch.arange(60) % len(FL.HARD_KINDS)
    img, meta = FL.hard_negatives(60, kinds=kinds)
    assert img.shape == (60, 1, W, W) and img.dtype == torch.float32
    assert float(img.min()) >= 0 and float(img.max()) <= 1
    assert torch.equal(torch.round(img * 255), img * 255)  # 8-bit levels, as the generators'
    assert (img.flatten(1).amax(1) - img.flatten(1).amin(1) > 0.1).all()  # each shows a structure
    for im, k in zip(img, kinds):
        assert len(x_corner_points(im[0])) == 0, FL.HARD_KINDS[int(k)]
    # the chessboards' X-corners all lie at least HARD_NEGATIVE_MARGIN px outside the patch
    corners = FL.chessboard_corners(meta["origin"], meta["angle"], meta["skew"], meta["period"], reach=4)
    assert len(corners) == int((kinds == HARD_CHESS).sum())
    assert float(FL.distance_to_patch(corners, W, W).min()) >= FL.HARD_NEGATIVE_MARGIN
    assert FL.distance_to_patch(torch.tensor([[11.0, 11.0], [-4.5, 5.0], [26.5, 27.5]]), W, W).tolist() == \
        pytest.approx([0.0, 4.0, 5.0])
    # through the augmenter they are negatives: P = 0, position (0.5, 0.5), no pixel target
    pos, xy_px = markers(8)
    b = batch_of(torch.cat([pos, img[:8]]), torch.cat([xy_px, torch.zeros(8, 2)]),
                 torch.cat([torch.ones(8), torch.zeros(8)]))
    out = FL.FlightTestAugmenter(only("hard_negatives"))(b, {"hard_negatives": 1.0})
    assert torch.equal(out.p, b.p) and (out.xy[8:] == 0.5).all() and torch.isnan(out.xy_px[8:]).all()


# -- reproducibility ---------------------------------------------------------------------------
def test_augmentation_is_a_function_of_the_seed_and_fixed_leaves_the_generator_alone():
    img, xy_px = markers(16)
    b = batch_of(torch.cat([img, img]), torch.cat([xy_px, xy_px]), torch.cat([torch.ones(16), torch.zeros(16)]))
    aug = FL.FlightTestAugmenter(FL.FLIGHT_TEST)
    full = FL.FLIGHT_TEST.full()
    torch.manual_seed(7)
    a = aug(b, full)
    torch.manual_seed(7)
    c = aug(b, full)
    torch.manual_seed(8)
    d = aug(b, full)
    assert torch.equal(a.x, c.x) and torch.equal(a.p, c.p) and not torch.equal(a.x, d.x)
    torch.manual_seed(1)
    state = torch.get_rng_state()
    f1, f2 = aug.fixed(b, 5, chunk=8), aug.fixed(b, 5, chunk=8)
    assert torch.equal(torch.get_rng_state(), state) and torch.equal(f1.x, f2.x)


# -- a tiny training run ---------------------------------------------------------------------
def _cfg(tmp, **kw):
    from markerbench_hsmt4ft.training.train import TrainConfig

    base = {"model": "hsmt4ft", "dataset": "synthetic-easy", "epochs": 2, "samples_per_epoch": 4096, "batch_size": 32,
            "val_n": 256, "threads": 1, "work": str(tmp), "progress": False, "seed": 3, "lr": 3e-3,
            "curriculum": "flight-test"}
    base.update(kw)
    return TrainConfig(**base)


def test_a_tiny_run_lowers_the_loss_and_export_records_the_curriculum(tmp_path):
    from markerbench_hsmt4ft.training.export import training_record
    from markerbench_hsmt4ft.training.train import Trainer, train

    untrained = Trainer(_cfg(tmp_path / "u"))
    untrained.setup()
    v0 = untrained.validate()
    assert {"val_loss", "val_aug_loss", "val_aug_rmse_axis_px", "val_aug_acc", "val_select"} <= set(v0)
    assert v0["val_select"] == pytest.approx(0.5 * (v0["val_loss"] + v0["val_aug_loss"]))
    train(_cfg(tmp_path / "w"))
    ck = read_checkpoint(tmp_path / "w" / "last.pt")
    log = ck["state"]["log"]
    assert [r["stage"] for r in log] == ["easy", "photometric"]
    assert log[-1]["val_select"] < 0.85 * v0["val_select"] and log[-1]["train_loss"] < log[0]["train_loss"]
    assert ck["curriculum"] == FL.FLIGHT_TEST.record() and ck["config"]["curriculum"] == "flight-test"
    # the manifest's training section, as export writes it (test_precision runs a whole export)
    best = read_checkpoint(tmp_path / "w" / "best.pt")
    man = json.loads(json.dumps(training_record(best, ck["state"])))
    assert man["curriculum"] == "flight-test"
    assert man["curriculum_plan"]["name"] == "flight-test"
    assert [s["name"] for s in man["curriculum_plan"]["stages"]] == [s.name for s in FL.FLIGHT_TEST.stages]
    assert "full strength" in man["validation"]


def test_a_killed_run_resumes_exactly_with_every_augmentation_on(tmp_path, monkeypatch):
    # every stage from epoch 0 at full strength, so each augmentation's draws are exercised
    early = CU.NamedCurriculum("flight-test", tuple(CU.Stage(s.name, 0, 1, s.ops) for s in FL.FLIGHT_TEST.stages),
                               clean_share=FL.FLIGHT_TEST.clean_share)
    monkeypatch.setitem(CU.NAMED, "flight-test", early)
    from markerbench_hsmt4ft.training.train import train

    kw = {"samples_per_epoch": 96, "batch_size": 16, "val_n": 32}
    train(_cfg(tmp_path / "a", **kw))
    train(_cfg(tmp_path / "b", stop_after_steps=4, **kw))
    train(_cfg(tmp_path / "b", resume=True, **kw))
    a, b = (read_checkpoint(tmp_path / d / "last.pt") for d in "ab")
    assert a["state"]["samples_seen"] == b["state"]["samples_seen"] == 192
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert [r["val_aug_loss"] for r in a["state"]["log"]] == [r["val_aug_loss"] for r in b["state"]["log"]]
    # a checkpoint of another definition of the name is refused on resume
    monkeypatch.setitem(CU.NAMED, "flight-test", FL.FLIGHT_TEST)
    with pytest.raises(ValueError, match="defined differently"):
        train(_cfg(tmp_path / "b", resume=True, epochs=3, **kw))


def test_a_charbonnier_on_the_augmented_samples_only_validates_clean_with_the_square(tmp_path):
    from markerbench_hsmt4ft.training.export import training_record
    from markerbench_hsmt4ft.training.train import Trainer, train

    with pytest.raises(ValueError, match="needs --position-loss-scale"):
        Trainer(_cfg(tmp_path / "x", position_loss_on="augmented"))
    with pytest.raises(ValueError, match="named --curriculum"):
        Trainer(_cfg(tmp_path / "y", position_loss_on="augmented", position_loss_scale=0.5, curriculum="none"))
    kw = {"samples_per_epoch": 64, "batch_size": 16, "val_n": 64, "epochs": 1}
    plain, masked = (Trainer(_cfg(tmp_path / d, position_loss_scale=0.5, position_loss_on=on, **kw))
                     for d, on in (("p", "all"), ("m", "augmented")))
    sq = Trainer(_cfg(tmp_path / "s", **kw))
    for t in (plain, masked, sq):
        t.setup()
    # the same untrained net (same seed): the clean validation loss is Eq. 3's under "augmented"
    v_sq, v_masked, v_plain = sq.validate(), masked.validate(), plain.validate()
    assert v_masked["val_loss"] == pytest.approx(v_sq["val_loss"], rel=1e-6)
    assert v_masked["val_loss"] != pytest.approx(v_plain["val_loss"], rel=1e-3)
    train(_cfg(tmp_path / "m", position_loss_scale=0.5, position_loss_on="augmented", **kw))
    ck = read_checkpoint(tmp_path / "m" / "last.pt")
    assert ck["config"]["position_loss_on"] == "augmented"
    assert training_record(ck, ck["state"])["position_loss_on"] == "augmented"
