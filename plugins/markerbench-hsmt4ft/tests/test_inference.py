"""The ONNX Runtime detectors: no torch at inference, input handling, registration, manifests."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import markerbench_hsmt4ft
from markerbench_hsmt4ft.catalog import MODELS_DIR, SPECS, all_names, base_name, spec_of
from markerbench_hsmt4ft.onnx_detector import choose_batch_size, detector_class, shipped_detectors

SHIPPED = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}
need_model = pytest.mark.skipif("hsmt4ft" not in SHIPPED, reason="models/hsmt4ft.onnx not exported yet")
PLUGIN_ROOT = Path(__file__).resolve().parents[1]


@need_model
def test_inference_never_imports_torch():
    code = (
        "import sys, numpy as np\n"
        f"sys.path.insert(0, {str(PLUGIN_ROOT)!r})\n"
        "import markerbench, markerbench_hsmt4ft\n"
        "classes = {c.name: c for c in markerbench_hsmt4ft.register_detectors()}\n"
        "det = classes['hsmt4ft']()\n"
        "det.set_threads(1)\n"
        "det.detect(np.zeros((24, 24), np.uint8)); det.detect_batch(np.zeros((5, 24, 24), np.uint8))\n"
        "markerbench.get_detector('hsmt4ft').detect(np.full((24, 24), 9, np.uint8))\n"
        "assert 'torch' not in sys.modules, 'torch was imported at inference time'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


@need_model
def test_shapes_small_and_wrong_sizes():
    det = SHIPPED["hsmt4ft"]()
    assert len(det.detect(np.zeros((10, 30), np.uint8))) == 0
    small = det.detect_batch(np.zeros((3, 8, 8), np.uint8))
    assert len(small) == 3 and all(len(d) == 0 for d in small)
    with pytest.raises(ValueError, match="24x24 patch model"):
        det.detect(np.zeros((32, 32), np.uint8))
    d = det.detect(np.zeros((24, 24), np.uint8))
    assert d.xy.shape == (1, 2) and d.score.shape == (1,) and 0.0 <= d.score[0] <= 1.0
    assert det.detect_batch(np.zeros((0, 24, 24), np.uint8)) == []


@need_model
def test_batches_are_split_and_threads_recreate_the_session():
    det = SHIPPED["hsmt4ft"]()
    rng = np.random.default_rng(0)
    ims = rng.integers(0, 256, (11, 24, 24), dtype=np.uint8)
    full = det.detect_batch(ims)
    det.batch_size = 4
    split = det.detect_batch(list(ims))
    assert all(np.allclose(a.xy, b.xy, atol=1e-5) and np.allclose(a.score, b.score, atol=1e-5) for a, b in zip(full, split))
    s1 = det.session
    det.set_threads(1)
    assert det.session is not s1
    s2 = det.session
    det.set_threads(1)
    assert det.session is s2


@need_model
def test_data_parallel_runs_match_one_run_at_a_time():
    """Shards run on the thread budget's workers give the same outputs as serial batches."""
    rng = np.random.default_rng(1)
    ims = rng.integers(0, 256, (37, 24, 24), dtype=np.uint8)
    serial = SHIPPED["hsmt4ft"]()
    serial.set_threads(1)
    assert serial.workers == 1
    ref = serial.detect_batch(ims)
    par = SHIPPED["hsmt4ft"]()
    par.set_threads(3)
    par.batch_size = 8
    assert par.workers == 3
    out = par.detect_batch(ims)
    assert par._pool is not None and par._pool_key[0] == 3  # the work was really spread over workers
    assert all(np.allclose(a.xy, b.xy, atol=1e-5) and np.allclose(a.score, b.score, atol=1e-5) for a, b in zip(ref, out))
    par.set_threads(2)
    again = par.detect_batch(ims)
    assert par._pool_key[0] == 2
    assert all(np.allclose(a.xy, b.xy, atol=1e-5) for a, b in zip(ref, again))


def test_predict_gives_every_worker_a_share_of_a_small_call():
    """A call smaller than workers x batch_size is cut so that no worker sits idle."""
    from markerbench_hsmt4ft.onnx_detector import OnnxPatchDetector

    class Fake(OnnxPatchDetector):
        name = "fake-shards"
        model_path = MODELS_DIR / "absent.onnx"

        def __init__(self):
            self.threads, self.batch_size, self.calls = 2, 256, []

        def run_raw(self, x):
            self.calls.append(len(x))
            return np.tile([0.5, 0.5, 1.0], (len(x), 1))

    fake = Fake()
    assert fake.predict(np.zeros((100, 1, 24, 24), np.float32)).shape == (100, 3)
    assert sorted(fake.calls) == [50, 50]
    fake.calls, fake.threads = [], 1
    fake.predict(np.zeros((100, 1, 24, 24), np.float32))
    assert fake.calls == [100]


def test_missing_model_is_an_absence(tmp_path):
    assert shipped_detectors(tmp_path) == []
    if "hsmt4ft" in SHIPPED:
        shutil.copy(MODELS_DIR / "hsmt4ft.onnx", tmp_path / "hsmt4ft-s2.onnx")
        names = [c.name for c in shipped_detectors(tmp_path)]
        assert names == ["hsmt4ft-s2", "hsmt4ft-s2-tta", "hsmt4ft-s2-subpix"]  # the model, its TTA and hybrid views
        shutil.copy(MODELS_DIR / "hsmt4ft.onnx", tmp_path / "hsmt4ft.onnx")
        names = [c.name for c in shipped_detectors(tmp_path)]
        assert {"hsmt4ft", "hsmt4ft-tta", "hsmt4ft-tta2"} <= set(names)


def test_tta_averages_the_four_mirror_views():
    """A model whose x is biased by +d reads x - d through a mirror: the mean cancels it."""
    from markerbench_hsmt4ft.onnx_detector import TtaPatchDetector

    class Fake(TtaPatchDetector):
        name = "fake-tta"
        model_path = MODELS_DIR / "absent.onnx"

        def __init__(self):
            self.batch_size = 4

        def run_raw(self, x):
            # "finds" the brightest column/row, plus a +0.1 normalised bias on x
            col = x[:, 0].mean(axis=1).argmax(axis=1)
            row = x[:, 0].mean(axis=2).argmax(axis=1)
            return np.stack([(col + 0.5) / 24 + 0.1, (row + 0.5) / 24, np.full(len(x), 0.9)], axis=1)

    img = np.zeros((1, 1, 24, 24), np.float32)
    img[0, 0, :, 5] = 1.0
    img[0, 0, 17, :] = 1.0
    out = Fake().predict(img)
    assert np.allclose(out[0], [(5 + 0.5) / 24, (17 + 0.5) / 24, 0.9])  # bias cancelled, position kept


def test_tta2_averages_the_patch_and_its_left_right_mirror():
    """Two views cancel a bias in x (mirrored by the left-right flip) but not one in y."""
    from markerbench_hsmt4ft.onnx_detector import TtaPatchDetector

    class Fake(TtaPatchDetector):
        name = "fake-tta2"
        model_path = MODELS_DIR / "absent.onnx"
        views = 2
        mirrors = TtaPatchDetector.mirrors[:2]

        def __init__(self):
            self.batch_size = 4
            self.passes = 0

        def run_raw(self, x):
            self.passes += len(x)
            col = x[:, 0].mean(axis=1).argmax(axis=1)
            row = x[:, 0].mean(axis=2).argmax(axis=1)
            return np.stack([(col + 0.5) / 24 + 0.1, (row + 0.5) / 24 + 0.05, np.full(len(x), 0.9)], axis=1)

    img = np.zeros((1, 1, 24, 24), np.float32)
    img[0, 0, :, 5] = 1.0
    img[0, 0, 17, :] = 1.0
    fake = Fake()
    out = fake.predict(img)
    assert np.allclose(out[0], [(5 + 0.5) / 24, (17 + 0.5) / 24 + 0.05, 0.9])
    assert fake.passes == 2


def test_catalogue_names():
    names = all_names()
    for n in ("hsmt4ft", "hsmt4ft-wider", "hsmt4ft-pos-relu", "hsmt4ft-pos", "hsmt4ft-pos-wider", "mixed-centroid",
              "mixed-centroid-bayer", "hsmt4ft-heatmap", "hsmt4ft-fp16", "hsmt4ft-int8", "hsmt4ft-s2"):
        assert n in names
    assert base_name("hsmt4ft-wider-int8") == ("hsmt4ft-wider", "int8")
    assert spec_of("mixed-centroid-bayer").raw_input
    cls = detector_class("hsmt4ft-pos")
    assert cls.constant_score and cls.modes == frozenset({"patch"})
    assert detector_class("mixed-centroid-bayer").raw_input


def test_choose_batch_size_picks_the_fastest():
    import time

    def run(x):  # per-call overhead dominates: bigger is faster
        time.sleep(1e-4)

    best, rates = choose_batch_size(run, candidates=(8, 64), total=256, repeats=1)
    assert best == 64 and set(rates) == {8, 64}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_every_shipped_model_has_a_manifest(name):
    """Each detector's model file has a manifest (a whole-frame detector may serve a patch model's file)."""
    import hashlib

    path = SHIPPED[name].model_path
    man = json.loads(path.with_suffix(".json").read_text())
    keys = ("export", "onnx_sha256", "dataset") + (() if man.get("frame") else ("training", "batch_size"))
    for key in keys:
        assert key in man, f"{path.with_suffix('.json').name} lacks {key}"
    assert man["dataset"]["name"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == man["onnx_sha256"]


def test_train_without_torch_says_how_to_install(monkeypatch, capsys):
    import argparse

    from markerbench_hsmt4ft import commands

    monkeypatch.setattr(commands, "_have_training_deps", lambda: False)
    assert commands.cmd_train(argparse.Namespace()) == 2
    assert commands.cmd_export(argparse.Namespace()) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].endswith("install the training extra: pip install -e 'plugins/markerbench-hsmt4ft[train]'")


def test_commands_are_registered():
    from markerbench.commands.cli import build_parser

    p = build_parser()
    args = p.parse_args(["train", "hsmt4ft", "--epochs", "3", "--resume"])
    assert args.handler.__name__ == "cmd_train" and args.epochs == 3 and args.resume
    args = p.parse_args(["export", "hsmt4ft-wider", "--int8"])
    assert args.handler.__name__ == "cmd_export" and args.int8
