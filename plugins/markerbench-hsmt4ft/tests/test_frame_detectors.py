"""The whole-frame detectors (paper Sec. III-E, Fig. 7): accuracy on rendered frames, NMS, sizes, ONNX vs torch.

Frames come from ``frame_scenes.random_frame``: markers rendered exactly (box filter,
markerbench.datasets.synthetic.render_batch) into the frame at known sub-pixel centres.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from markerbench import Detections
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch
from markerbench.testing import CHECKS
from markerbench.testing.checks import run_check

import markerbench_hsmt4ft
from markerbench_hsmt4ft.catalog import FRAME_SPECS, MODELS_DIR, onnx_path
from markerbench_hsmt4ft.frame_detector import (FRAME_OPTIONS, _greedy_dedup, _max_filter, decode_map,
                                                shipped_frame_detectors)
from markerbench_hsmt4ft.frame_scenes import random_frame
from markerbench_hsmt4ft.subpix_refine import refine_in_frame

FRAME = {c.name: c for c in shipped_frame_detectors()}
NAMES = sorted(FRAME)
PLUGIN_ROOT = Path(__file__).resolve().parent.parent
REPO_ROOT = PLUGIN_ROOT.parent.parent
#: the checkpoint the shipped whole-frame Mixed Centroid was exported from (its manifest says which)
_FRAME_MANIFEST = MODELS_DIR / "mixed-centroid-frame.json"
CHECKPOINT = (REPO_ROOT / json.loads(_FRAME_MANIFEST.read_text())["checkpoint"]["path"] if _FRAME_MANIFEST.exists()
              else PLUGIN_ROOT / "checkpoints" / "mixed-centroid" / "best.pt")
#: Every marker of the test frames must be found this close by the detector as served, whose
#: last stage refines each detection with cornerSubPix (``subpix_win`` 4; worst 0.068 px for
#: each detector on these frames) or the saddle fit (the robust frames; worst 0.022 px).
TOLERANCE_PX = {"hsmt4ft-frame": 0.15, "hsmt4ft-s2-frame": 0.15, "mixed-centroid-frame": 0.15,
                "hsmt4ft-s2-robust-frame": 0.15, "hsmt4ft-wider-robust-frame": 0.15}
#: ... and by the network's own decoding (``subpix=none``). mixed-centroid-frame runs a
#: patch-trained network whose 'same' padding inside each 24x24 patch becomes real
#: neighbouring pixels on a frame; that costs it accuracy (see the README), hence its
#: looser bound until it is trained for whole-frame use. The curriculum-trained (robust)
#: models buy detection, not placement (worst 0.45 px here), and their weights may be
#: retrained: their bound is the contract's 1 px.
NET_TOLERANCE_PX = {"hsmt4ft-frame": 0.5, "hsmt4ft-s2-frame": 0.5, "mixed-centroid-frame": 2.5,
                    "hsmt4ft-s2-robust-frame": 1.0, "hsmt4ft-wider-robust-frame": 1.0}
#: The whole-frame forms of the curriculum-trained models, and their map strides.
ROBUST_FRAMES = {"hsmt4ft-s2-robust-frame": 2, "hsmt4ft-wider-robust-frame": 1}
#: The whole-frame detectors that existed before the ``subpix`` option: their last stage is
#: still cornerSubPix with a 9x9 window and a 3 px trust limit.
CORNERSUBPIX_FRAMES = ("hsmt4ft-frame", "hsmt4ft-s2-frame", "mixed-centroid-frame")


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(0)
    return [random_frame(rng, (120, 160), n=5) for _ in range(3)]


@pytest.fixture(scope="module", params=NAMES)
def det(request):
    d = FRAME[request.param]()
    d.set_threads(1)
    return d


def test_registered_with_frame_mode():
    names = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
    assert "hsmt4ft-frame" in names and "hsmt4ft-s2-frame" in names and "mixed-centroid-frame" in names
    for n in FRAME_SPECS:
        assert names[n].modes == frozenset({"frame"}) and names[n].input_shape is None
    assert names["hsmt4ft-frame"].stride == 1 and names["hsmt4ft-s2-frame"].stride == 2
    assert names["mixed-centroid-frame"].stride == json.loads((MODELS_DIR / "mixed-centroid-frame.json").read_text())["stride"]


def test_every_marker_found_no_duplicates(det, frames):
    tol = TOLERANCE_PX[det.name]
    worst = 0.0
    low = []
    for image, truth in frames:
        assert len(truth) == 5
        out = det.detect(image)
        assert out.xy.dtype == np.float64 and out.score.shape == (len(out),)
        for p in truth:
            d = np.hypot(*(out.xy - p).T)
            i = int(np.argmin(d))
            assert d[i] <= tol, f"{det.name}: marker at {p.round(3)} nearest detection {d[i]:.3f} px away"
            if out.score[i] < 0.5:
                low.append(f"{det.name}: marker at {p.round(3)} scored only {out.score[i]:.3f}")
            worst = max(worst, float(d[i]))
        # no two detections within 4 px (the matching radius): no duplicates at any threshold
        if len(out) > 1:
            pair = np.hypot(*(out.xy[:, None] - out.xy[None]).transpose(2, 0, 1))
            pair[np.diag_indices(len(out))] = np.inf
            assert pair.min() >= 4.0, f"{det.name}: two detections {pair.min():.2f} px apart"
    print(f"{det.name}: max error {worst:.3f} px over {sum(len(t) for _, t in frames)} markers")
    assert not low, "; ".join(low)


def test_network_decoding_alone_finds_every_marker(det, frames):
    """Without the last stage the network's own positions still find every marker."""
    own = type(det)(subpix="none")
    own.set_threads(1)
    for image, truth in frames:
        out = own.detect(image)
        for p in truth:
            err = np.hypot(*(out.xy - p).T).min()
            assert err <= NET_TOLERANCE_PX[det.name], f"{det.name}: marker at {p.round(3)} {err:.3f} px away"


def test_robust_frame_detectors_are_listed():
    """The robust models' whole-frame forms are registered wherever their model file is shipped."""
    names = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
    for name, stride in ROBUST_FRAMES.items():
        spec = FRAME_SPECS[name]
        assert spec.model == spec.base == name[: -len("-frame")] and spec.stride == stride
        if not onnx_path(spec.model, MODELS_DIR).exists():
            continue
        assert name in names and name in FRAME, f"{name}: models/{spec.model}.onnx is shipped but not registered"
        assert names[name].modes == frozenset({"frame"}) and names[name].stride == stride
        assert names[name].options["subpix"].default in names[name].options["subpix"].choices


@pytest.mark.parametrize("check", sorted(CHECKS))
@pytest.mark.parametrize("name", sorted(ROBUST_FRAMES))
def test_robust_frame_detectors_pass_the_contract(name, check):
    if name not in FRAME:
        pytest.skip(f"models/{FRAME_SPECS[name].model}.onnx not shipped")
    res = run_check(check, FRAME[name])
    assert res.passed, f"{name}: {check}: {res.message}"


def test_existing_frame_detectors_keep_cornersubpix():
    """The ``subpix`` option changed nothing for the detectors that predate it: their default is
    still cornerSubPix (9x9 window, 3 px trust limit) on the decoded positions."""
    assert FRAME_OPTIONS["subpix"].default == "cornersubpix"
    assert FRAME_OPTIONS["subpix_win"].default == 4 and FRAME_OPTIONS["max_shift"].default == 3.0
    rng = np.random.default_rng(7)
    image, _ = random_frame(rng, (120, 160), n=5, background="photo")
    x = (image.astype(np.float32) * np.float32(1.0 / 255.0))[None, None]  # as detect scales it
    for name in CORNERSUBPIX_FRAMES:
        if name not in FRAME:
            continue
        assert "subpix" not in dict(FRAME_SPECS[name].defaults), name
        d = FRAME[name]()
        assert (d.config["subpix"], d.config["subpix_win"], d.config["max_shift"]) == ("cornersubpix", 4, 3.0)
        c = d.config
        dec = decode_map(d.run_map(x)[0], d.stride, c["min_confidence"], c["nms_radius"], c["refine"],
                         c["cluster_px"], c["dedup_px"], c["score"], c["iterations"])
        xy = refine_in_frame(image, dec.xy, 4, 3.0)  # the last stage as it was written before the option
        keep = _greedy_dedup(xy, c["dedup_px"])
        got = d.detect(image)
        assert np.array_equal(got.xy, xy[keep]) and np.array_equal(got.score, dec.score[keep]), name
        none = FRAME[name](subpix="none").detect(image)
        assert np.array_equal(FRAME[name](subpix_win=0).detect(image).xy, none.xy), name


def _x_corner_frames(shape: tuple[int, int] = (72, 96)) -> tuple[np.ndarray, np.ndarray]:
    """One Secchi marker (an X-corner) per frame, rendered exactly by markerbench's renderer at
    sub-pixel centres whose phases cover the pixel; returns (B, H, W) uint8 and (B, 2) centres."""
    centres = np.array([[40.5, 30.5], [47.25, 35.75], [52.6, 38.3], [43.0, 33.0], [49.8, 31.1], [45.4, 36.2]])
    k = len(centres)
    params = MarkerParams(x=centres[:, 0], y=centres[:, 1], sx=np.full(k, 11.0), sy=np.linspace(9.0, 11.0, k),
                          r1=np.linspace(0.1, 1.4, k), r2=np.linspace(0.0, 0.6, k), dark=np.full(k, 40.0),
                          bright=np.full(k, 200.0), background=np.full(k, 110.0))
    return np.clip(np.rint(render_batch(params, shape)), 0, 255).astype(np.uint8), centres


def test_saddle_stage_moves_detections_onto_the_true_centre(det):
    """``subpix=saddle`` puts each detection on the rendered X-corner's centre, closer than the
    network's own decoding (``subpix=none``) and within a few hundredths of a pixel."""
    images, truth = _x_corner_frames()
    err = {}
    for stage in ("none", "saddle"):
        d = type(det)(subpix=stage)
        d.set_threads(1)
        out = d.detect_batch(images)
        err[stage] = np.array([np.hypot(*(o.xy - p).T).min() if len(o) else np.inf for o, p in zip(out, truth)])
    assert np.isfinite(err["none"]).all(), f"{det.name}: a marker was not detected"
    rms = {k: float(np.sqrt(np.mean(v ** 2))) for k, v in err.items()}
    assert err["saddle"].max() < 0.05, (det.name, err)
    assert rms["saddle"] < rms["none"], (det.name, rms)


def test_saddle_stage_keeps_the_network_point_when_not_trusted():
    """Independent of any weights: the stage itself on given seeds. A seed 0.7 px off moves onto
    the centre; one farther than ``max_shift`` from the centre, or on a blank frame (no saddle),
    keeps its place; scores are kept and two seeds converging on one centre merge."""
    name = next((n for n in sorted(FRAME)), None)
    if name is None:
        pytest.skip("no whole-frame model shipped")
    images, truth = _x_corner_frames()
    blank = np.full(images.shape[1:], 110, np.uint8)
    stage = FRAME[name](subpix="saddle", max_shift=1.5)
    near = truth[0] + [0.5, -0.5]
    far = truth[1] + [2.0, 1.5]  # 2.5 px: the fit would have to move farther than max_shift
    dets = [Detections(np.array([near, near + [0.3, 0.3]]), np.array([0.9, 0.8])),
            Detections(far[None], np.array([0.7])), Detections(np.array([[40.0, 30.0]]), np.array([0.6])),
            Detections.empty()]
    out = stage.saddle(np.stack([images[0], images[1], blank, blank]), dets)
    assert len(out[0]) == 1 and np.hypot(*(out[0].xy[0] - truth[0])) < 0.02 and out[0].score[0] == 0.9
    assert np.array_equal(out[1].xy, far[None]) and out[1].score[0] == 0.7
    assert np.array_equal(out[2].xy, [[40.0, 30.0]]) and len(out[3]) == 0
    loose = FRAME[name](subpix="saddle", max_shift=6.0).saddle(images[1:2], [dets[1]])[0]
    assert np.hypot(*(loose.xy[0] - truth[1])) < 0.02
    one = FRAME[name](subpix="saddle", max_shift=1.5).saddle(images[:1], dets[:1])[0]
    assert np.array_equal(one.xy, out[0].xy)  # a frame's result does not depend on the rest of the batch


@pytest.mark.skipif(not (MODELS_DIR / "hsmt4ft-s2-refine.onnx").exists(), reason="hsmt4ft-s2-refine not shipped")
def test_refine_net_places_each_detection_with_a_patch_model(frames):
    """``refine_net``: an all-CNN last stage (the patch cascade on the crop around each detection)."""
    if "hsmt4ft-s2-frame" not in FRAME:
        pytest.skip("models/hsmt4ft-s2.onnx not exported")
    cls = FRAME["hsmt4ft-s2-frame"]
    own, net = cls(subpix_win=0), cls(subpix_win=0, refine_net="hsmt4ft-s2-refine")
    errs = {"own": [], "net": []}
    for image, truth in frames:
        for key, d in (("own", own), ("net", net)):
            out = d.detect(image)
            errs[key] += [np.hypot(*(out.xy - p).T).min() for p in truth]
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errs.items()}
    assert max(errs["net"]) <= 0.15, rms  # as tight as the cornerSubPix stage on these frames
    assert rms["net"] < rms["own"], rms
    with pytest.raises(ValueError, match="refine_net='no-such-model'.*no-such-model.onnx is missing"):
        cls(refine_net="no-such-model").detect(frames[0][0])


def test_mixed_centroid_frame_network_within_half_a_pixel(frames):
    """Its own decoding, despite patch-trained zero padding meeting real neighbours in a frame.

    This was an xfail (and the test above xfailed on confidences down to 0.44) until the
    weights were fine-tuned on half synthetic-easy-anybg (checkpoints/mixed-centroid-anybg2).
    """
    if "mixed-centroid-frame" not in FRAME:
        pytest.skip("models/mixed-centroid-frame.onnx not exported")
    d = FRAME["mixed-centroid-frame"](subpix_win=0)  # the network's own positions
    for image, truth in frames:
        out = d.detect(image)
        assert all(np.hypot(*(out.xy - p).T).min() <= 0.5 for p in truth)


def test_blank_frames_give_no_confident_detection(det):
    for value in (0, 90, 128, 255):
        out = det.detect(np.full((120, 160), value, np.uint8))
        assert not (out.score >= 0.5).any(), f"{det.name}: {int((out.score >= 0.5).sum())} detections on a {value} frame"


@pytest.mark.parametrize("shape", [(24, 24), (25, 37), (121, 163), (24, 100), (101, 24)])
def test_odd_sizes_do_not_crash(det, shape):
    im = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    out = det.detect(im)
    assert np.isfinite(out.xy).all() and np.isfinite(out.score).all()
    assert len(det.detect_batch(np.stack([im, im]))) == 2


@pytest.mark.parametrize("shape", [(1, 1), (8, 8), (23, 100), (100, 23), (23, 23)])
def test_smaller_than_a_window_is_empty(det, shape):
    assert len(det.detect(np.zeros(shape, np.uint8))) == 0
    assert [len(d) for d in det.detect_batch(np.zeros((2, *shape), np.uint8))] == [0, 0]


def test_batch_and_mixed_sizes(det, frames):
    ims = [f[0] for f in frames]
    single = [det.detect(im) for im in ims]
    for got in (det.detect_batch(np.stack(ims)), det.detect_batch(ims + [ims[0][:50, :70]])[:3]):
        for a, b in zip(single, got):
            assert len(a) == len(b) and np.allclose(a.xy, b.xy, atol=1e-4) and np.allclose(a.score, b.score, atol=1e-4)


def test_map_equals_the_patch_model_on_every_window():
    """Valid convolutions: the whole-frame map at (j, i) is the patch model on that window."""
    from markerbench_hsmt4ft.onnx_detector import shipped_detectors

    patch = {c.name: c for c in shipped_detectors()}
    rng = np.random.default_rng(2)
    image, _ = random_frame(rng, (61, 75), n=2)
    x = (image.astype(np.float32) / 255.0)[None, None]
    for name in ("hsmt4ft-frame", "hsmt4ft-s2-frame", *ROBUST_FRAMES):
        if name not in FRAME:
            continue
        f = FRAME[name]()
        base = patch[FRAME_SPECS[name].base]()
        m = f.run_map(x)[0]
        s = f.stride
        ii, jj = np.meshgrid(np.arange(m.shape[1]), np.arange(m.shape[2]), indexing="ij")
        crops = np.stack([x[0, 0, s * i : s * i + 24, s * j : s * j + 24] for i, j in zip(ii.ravel(), jj.ravel())])
        ref = base.run_raw(crops[:, None].astype(np.float32))
        assert np.abs(ref - m.reshape(3, -1).T).max() < 1e-5


def test_decode_nms_and_refinement():
    """A synthetic map: two markers seen by many windows, saturated confidences, a weak blob."""
    h, w = 40, 60
    out = np.zeros((3, h, w))
    truth = [(20.3, 15.6), (45.1, 30.2)]
    for tx, ty in truth:
        for i in range(h):
            for j in range(w):
                lx, ly = tx - j, ty - i
                if 4 <= lx <= 19 and 4 <= ly <= 19:
                    out[0, i, j] = (lx + 0.5 + 0.05 * np.sin(i + j)) / 24  # noisy predictions
                    out[1, i, j] = (ly + 0.5 + 0.05 * np.cos(i - j)) / 24
                    out[2, i, j] = 1.0  # saturated
    out[2, 0, 0], out[0, 0, 0], out[1, 0, 0] = 0.2, 0.5, 0.5
    for refine in ("peak", "cluster", "centred"):
        d = decode_map(out, 1, refine=refine)
        strong = d.xy[d.score >= 0.5]
        assert len(strong) == 2, (refine, d.xy, d.score)
        for p in truth:
            assert np.hypot(*(strong - p).T).min() < (0.1 if refine != "peak" else 0.2)
    assert len(decode_map(out, 1, min_confidence=0.3)) == 2  # the 0.2 blob is below the floor
    assert len(decode_map(np.zeros((3, 0, 5)), 1)) == 0
    a = np.random.default_rng(0).random((7, 9))
    ref = np.array([[a[max(0, i - 2) : i + 3, max(0, j - 2) : j + 3].max() for j in range(9)] for i in range(7)])
    assert np.array_equal(_max_filter(a, 2), ref)


@pytest.mark.skipif("hsmt4ft-frame" not in FRAME, reason="models/hsmt4ft.onnx not exported")
def test_frame_inference_never_imports_torch():
    code = (
        "import sys, numpy as np\n"
        f"sys.path.insert(0, {str(PLUGIN_ROOT)!r})\n"
        "import markerbench, markerbench_hsmt4ft\n"
        f"for n in {tuple(FRAME_SPECS)!r}:\n"
        "    try:\n"
        "        d = markerbench.get_detector(n)\n"
        "    except Exception:\n"
        "        continue\n"
        "    d.detect(np.full((60, 80), 100, np.uint8)); d.detect_batch(np.zeros((2, 30, 40), np.uint8))\n"
        "assert 'torch' not in sys.modules, 'torch was imported at inference time'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


# ---- the whole-frame Mixed Centroid against its torch definitions (needs the train extra)

def _torch_models():
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} not present")
    from markerbench_hsmt4ft.training.export import load_checkpoint, sha256
    from markerbench_hsmt4ft.training.frame_models import MixedCentroidFrame

    man = json.loads((MODELS_DIR / "mixed-centroid-frame.json").read_text())
    assert man["checkpoint"]["sha256"] == sha256(CHECKPOINT), (
        "models/mixed-centroid-frame.onnx was exported from another checkpoint: regenerate it with "
        f"`markerbench export mixed-centroid --frame --work {CHECKPOINT.parent}`")
    model, _, _ = load_checkpoint("mixed-centroid", CHECKPOINT.parent)
    return torch, model, MixedCentroidFrame(model, man["stride"]).eval(), man


@pytest.mark.skipif("mixed-centroid-frame" not in FRAME, reason="models/mixed-centroid-frame.onnx not exported")
def test_mixed_centroid_frame_onnx_matches_torch():
    torch, model, frame, man = _torch_models()
    from markerbench_hsmt4ft.training.frame_models import window_reference

    det = FRAME["mixed-centroid-frame"]()
    rng = np.random.default_rng(3)
    # (1) a 24x24 input is one window and the frame's zero padding is the patch's: the patch model exactly
    patches = np.stack([random_frame(rng, (24, 24), n=1, margin=9.0)[0] for _ in range(8)] +
                       [rng.integers(0, 256, (24, 24), dtype=np.uint8) for _ in range(4)])
    x = (patches.astype(np.float32) / 255.0)[:, None]
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    got = det.run_map(x)
    assert got.shape == (12, 3, 1, 1)
    d_patch = float(np.abs(got[:, :, 0, 0] - ref).max())
    # (2) any frame (odd sizes): ONNX == the torch frame module == the patch model's per-window code
    #     applied to the frame's convolution outputs (real neighbourhood)
    d_frame = 0.0
    for shape in ((48, 48), (61, 83), (120, 160)):
        im, _ = random_frame(rng, shape, n=2)
        xf = (im.astype(np.float32) / 255.0)[None, None]
        got = det.run_map(xf)
        with torch.no_grad():
            r1 = frame(torch.from_numpy(xf)).numpy()
        r2 = window_reference(model, torch.from_numpy(xf), man["stride"]).numpy()
        d_frame = max(d_frame, float(np.abs(got - r1).max()), float(np.abs(got - r2).max()))
    print(f"mixed-centroid-frame: max |onnx - patch model| on 24x24 inputs {d_patch:.2e}; "
          f"max |onnx - torch window reference| on frames {d_frame:.2e}")
    assert d_patch < 1e-5 and d_frame < 1e-4


@pytest.mark.skipif("mixed-centroid-frame" not in FRAME, reason="models/mixed-centroid-frame.onnx not exported")
def test_mixed_centroid_padding_effect_is_bounded():
    """A marker patch inside its real surroundings (48x48 render): the window over the patch vs the patch model.

    Only the padding differs (zeros inside the patch model, real pixels on the frame), so
    the difference is the padding effect; it is recorded in the manifest and bounded here.
    """
    torch, model, frame, man = _torch_models()
    from markerbench_hsmt4ft.training.export import padding_effect

    eff = padding_effect(model, frame, n=64)
    print(f"padding effect: {eff}")
    assert eff["max_position_diff_px"] < 3.0 and eff["frame_window_rmse_axis_px"] < 1.0


def test_export_frame_regenerates_from_the_checkpoint(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} not present")
    from markerbench_hsmt4ft.training.export import export_frame

    man = export_frame("mixed-centroid", work=CHECKPOINT.parent, models_dir=tmp_path, stride=4, threads=1)
    assert (tmp_path / "mixed-centroid-frame.onnx").exists() and man["stride"] == 4
    assert max(man["export"]["max_abs_diff"].values()) < 1e-4
    from markerbench_hsmt4ft.frame_detector import frame_detector_class

    cls = frame_detector_class("mixed-centroid-frame", tmp_path)
    assert cls.stride == 4
    im, truth = random_frame(np.random.default_rng(5), (96, 128), n=3)
    out = cls().detect(im)
    assert all(np.hypot(*(out.xy - p).T).min() < 4.0 for p in truth)


def test_export_frame_command_for_the_valid_conv_stacks(capsys):
    from markerbench.commands.cli import build_parser

    args = build_parser().parse_args(["export", "hsmt4ft", "--frame"])
    assert args.frame and args.frame_stride == 2
    from markerbench_hsmt4ft import commands

    if not commands._have_training_deps():
        pytest.skip("train extra not installed")
    assert args.handler(args) == 0
    assert "hsmt4ft-frame serves models/hsmt4ft.onnx directly" in capsys.readouterr().out
    args = build_parser().parse_args(["export", "hsmt4ft-wider", "--frame"])
    assert args.handler(args) == 2
