"""``markerbench export MODEL``: ONNX (+ fp16 / int8 variants), verified, measured, with a manifest.

Steps: load ``best.pt`` from the work folder; export with ``torch.onnx.export``
(dynamic batch; dynamic H, W for the fully convolutional stacks, whose output is then
the (B, C, H', W') map, (B, C, 1, 1) for a 24x24 patch); check ONNX Runtime against
torch on random and real samples (max abs difference printed, asserted < 1e-4);
choose the batch size by measurement; optionally convert to fp16 (float32 inputs
and outputs kept) and quantise to int8 (static, QDQ, per-channel, calibrated on the
tune split); then evaluate every file with ``markerbench.run`` in one run beside a
baseline (corner-subpix), so throughput ratios come from the same run; and write
``models/NAME.onnx`` + ``models/NAME.json`` for each.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

import markerbench

from ..catalog import MODELS_DIR, PATCH, SPECS, manifest_path, onnx_path
from ..onnx_detector import choose_batch_size, detector_class, make_session
from . import data as D
from .models import LINEAR_XY, HeatmapNet, MixedCentroid, build, macs
from .train import DEFAULT_WORK, git_commit
from .checkpoints import read_checkpoint

OPSET = 18
MAX_DIFF = 1e-4


class ExportWrapper(nn.Module):
    """What the ONNX file computes: the served output only (the heatmap head is dropped)."""

    def __init__(self, model: nn.Module, fully_conv: bool) -> None:
        super().__init__()
        self.model = model
        self.fully_conv = fully_conv

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if self.fully_conv:
            return self.model.forward_map(image)
        return self.model(image)


def export_onnx(model: nn.Module, path: Path, fully_conv: bool, opset: int = OPSET) -> None:
    """torch.onnx.export with a dynamic batch axis (and dynamic H, W if fully convolutional)."""
    model.eval()
    wrapper = ExportWrapper(model, fully_conv).eval()
    x = torch.rand(2, 1, PATCH, PATCH)
    batch = torch.export.Dim("batch", min=1, max=1 << 20)
    shapes: dict[int, Any] = {0: batch}
    if fully_conv:
        shapes[2] = torch.export.Dim("height", min=PATCH, max=1 << 14)
        shapes[3] = torch.export.Dim("width", min=PATCH, max=1 << 14)
    path.parent.mkdir(parents=True, exist_ok=True)
    prog = torch.onnx.export(wrapper, (x,), None, input_names=["image"], output_names=["xyp"], opset_version=opset,
                             dynamo=True, dynamic_shapes={"image": shapes}, external_data=False, optimize=True,
                             verbose=False)
    prog.save(str(path), external_data=False)


def torch_reference(model: nn.Module, x: np.ndarray, fully_conv: bool) -> np.ndarray:
    with torch.no_grad():
        return ExportWrapper(model, fully_conv).eval()(torch.from_numpy(x)).numpy()


def verify(model: nn.Module, path: Path, fully_conv: bool, real: np.ndarray, tol: float = MAX_DIFF) -> dict[str, float]:
    """Max abs difference ONNX Runtime vs torch on random, real, batch-1 and (if dynamic) larger inputs."""
    sess = make_session(path, 1)
    rng = np.random.default_rng(0)
    cases = {"random": rng.random((37, 1, PATCH, PATCH), dtype=np.float32), "real": real,
             "batch1": real[:1]}
    if fully_conv:
        cases["frame_40x56"] = rng.random((3, 1, 40, 56), dtype=np.float32)
    out = {}
    for key, x in cases.items():
        got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
        ref = torch_reference(model, x, fully_conv)
        if got.shape != ref.shape:
            raise AssertionError(f"{path.name} {key}: ONNX output shape {got.shape} != torch {ref.shape}")
        out[key] = float(np.abs(got.astype(np.float64) - ref).max())
    worst = max(out.values())
    print(f"{path.name}: max |onnx - torch| = {worst:.2e} ({', '.join(f'{k} {v:.1e}' for k, v in out.items())})",
          flush=True)
    if not worst < tol:
        raise AssertionError(f"{path.name}: ONNX differs from torch by {worst:.3e} (> {tol})")
    return out


def real_samples(dataset: str, n: int, split: str = "tune") -> np.ndarray:
    ds = markerbench.get_dataset(dataset)
    chunk = next(ds.iter_chunks(split, n, n))
    return (np.asarray(chunk.images, dtype=np.float32) / 255.0)[:, None]


def to_fp16(src: Path, dst: Path) -> None:
    import onnx
    from onnxruntime.transformers.float16 import convert_float_to_float16

    m = onnx.load(str(src))
    onnx.save(convert_float_to_float16(m, keep_io_types=True), str(dst))


def output_layer_nodes(model: Any) -> list[str]:
    """Names of the last Conv / Gemm / MatMul node and every node after it (the output head)."""
    nodes = list(model.graph.node)
    last = max((i for i, n in enumerate(nodes) if n.op_type in ("Conv", "Gemm", "MatMul")), default=len(nodes))
    return [n.name for n in nodes[last:]]


def to_int8(src: Path, dst: Path, dataset: str, calib_n: int) -> None:
    """Static QDQ quantisation: int8 per-channel weights, uint8 activations, calibrated on tune.

    The output layer (and the sigmoid after it) stays fp32: quantising its logits to 8 bits
    costs ~0.2 px after the sigmoid (hsmt4ft: rmse_axis 0.345 px with it quantised, 0.157
    without, fp32 0.102, on 2,000 test positives; 16-bit activations reach 0.116 but run at
    half the fp32 speed on this CPU, so they buy nothing).
    """
    import onnx
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            x = real_samples(dataset, calib_n)
            self.batches = iter([{"image": x[i : i + 256]} for i in range(0, len(x), 256)])

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.batches, None)

    quantize_static(str(src), str(dst), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=CalibrationMethod.MinMax,
                    nodes_to_exclude=output_layer_nodes(onnx.load(str(src))))


def training_record(ck: dict[str, Any], run_state: dict[str, Any]) -> dict[str, Any]:
    """The manifest's ``training`` section from ``best.pt`` (``ck``) and ``last.pt``'s state."""
    cfg = ck["config"]
    return {"seed": cfg["seed"], "epochs_run": run_state.get("epoch"), "best_epoch": ck.get("epoch"),
            "finished": run_state.get("finished"), "samples_per_epoch": cfg["samples_per_epoch"],
            "batch_size": cfg["batch_size"], "lr": cfg["lr"], "patience": cfg["patience"],
            "lr_schedule": {k: cfg.get(k) for k in ("lr_decay_start", "lr_final", "lr_peak")},
            "ema": cfg.get("ema"), "work": cfg.get("work"),
            "mix": cfg.get("mix"), "mirror": cfg.get("mirror"), "equivariant": cfg.get("equivariant"),
            "precision": cfg.get("precision", "fp32"),
            "position_loss_scale": cfg.get("position_loss_scale"),
            "position_loss_on": cfg.get("position_loss_on", "all"),
            "grow": cfg.get("grow"), "grow_var": cfg.get("grow_var") if cfg.get("grow") else None,
            "curriculum": cfg["curriculum"], "curriculum_plan": curriculum_plan(ck),
            "threads": cfg["threads"],
            "samples_seen": run_state.get("samples_seen", ck.get("samples_seen")),
            "samples_seen_at_best": ck.get("samples_seen"),
            "training_time_s": round(float(run_state.get("elapsed_s", ck.get("elapsed_s") or 0.0)), 1),
            "validation": f"first {cfg['val_n']} samples of the tune split"
                          + (f" (+ half from {cfg['mix']})" if cfg.get("mix") else "")
                          + ("; and the same samples through the curriculum at full strength (a fixed draw); "
                             "best = the lowest mean of the two losses"
                             if (ck.get("val") or {}).get("val_aug_loss") is not None else ""),
            "transfer": ck.get("transfer")}


def curriculum_plan(ck: dict[str, Any]) -> dict[str, Any] | None:
    """The curriculum's name and stages as the checkpoint recorded them (checkpoints from before
    they were recorded: re-derived from the config's ``--curriculum`` text and dataset)."""
    if ck.get("curriculum") is not None:
        return ck["curriculum"]
    from .augment import parse_curriculum

    cfg = ck.get("config", {})
    try:
        raw = bool(markerbench.get_dataset(cfg["dataset"]).raw_input)
        return parse_curriculum(str(cfg.get("curriculum", "auto")), cfg["dataset"], raw).record()
    except (KeyError, ValueError):
        return None


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def contract_error(det: markerbench.Detector) -> float:
    """Max error on the contract's clean markers (markerbench.testing.checks)."""
    from markerbench.testing.checks import KNOWN_CENTRES, marker_images

    top = np.array([d.top().xy[0] for d in det.detect_batch(marker_images())])
    return float(np.hypot(*(top - KNOWN_CENTRES).T).max())


def export(model_name: str, work: str | Path | None = None, models_dir: str | Path | None = None, fp16: bool = False,
           int8: bool = False, evaluate: bool = True, eval_n: int = 32000, tune_n: int = 4000,
           threads: int | None = None, baseline: str | None = "corner-subpix", calib_n: int = 2000,
           eval_dataset: str | None = None) -> dict[str, dict[str, Any]]:
    """Export ``model_name`` (and variants); return {detector name: manifest}."""
    spec = SPECS[model_name]
    work = Path(work) if work else DEFAULT_WORK / model_name
    models_dir = Path(models_dir) if models_dir else MODELS_DIR
    best = work / "best.pt"
    if not best.exists():
        raise FileNotFoundError(f"{best} not found: run `markerbench train {model_name}` first")
    ck = read_checkpoint(best)
    last = work / "last.pt"
    run_state = read_checkpoint(last)["state"] if last.exists() else {}
    model = restore(model_name, ck)
    cfg = ck["config"]
    dataset = cfg["dataset"]
    fully_conv = spec.fully_conv and not isinstance(model, MixedCentroid)
    real = real_samples(dataset, 512)

    path = onnx_path(model_name, models_dir)
    t0 = time.perf_counter()
    export_onnx(model, path, fully_conv)
    diffs = verify(model, path, fully_conv, real)
    sess = make_session(path, threads)
    name_in = sess.get_inputs()[0].name
    bs, rates = choose_batch_size(lambda x: sess.run(None, {name_in: x}))
    print(f"{path.name}: batch size {bs} ({', '.join(f'{k}: {v:,.0f}/s' for k, v in rates.items())})", flush=True)
    import onnxruntime

    common = {
        "base_model": model_name, "arch": spec.arch, "outputs": spec.outputs, "position_only": spec.position_only,
        "raw_input": spec.raw_input,
        "convention": (f"outputs {'linear' if spec.arch in LINEAR_XY else 'sigmoid'} x, y in [0,1] of the patch "
                       "in pixel-edge units: x_px = x * W - 0.5"
                       + (" (position-only: no confidence output)" if spec.position_only
                          else "; third output = confidence P")),
        "input": {"name": "image", "shape": ["batch", 1, "height" if fully_conv else PATCH,
                                             "width" if fully_conv else PATCH],
                  "dtype": "float32", "scale": "uint8 / 255"},
        "output": {"name": "xyp", "shape": ["batch", spec.outputs, "h'", "w'"] if fully_conv else ["batch", spec.outputs]},
        "dataset": {"name": dataset, "version": ck.get("dataset_version"), "seed": markerbench.get_dataset(dataset, seed=cfg.get("dataset_seed")).seed},
        # the folder the checkpoint was exported from (the committed one), not where it trained
        "training": {**training_record(ck, run_state), "work": work.as_posix()},
        "val": ck.get("val"),
        "git_commit_trained": ck.get("git_commit"), "git_commit_exported": git_commit(),
        "torch_version": torch.__version__, "onnxruntime_version": onnxruntime.__version__, "opset": OPSET,
        "macs_per_patch": macs(model), "parameters": int(sum(p.numel() for p in model.parameters())),
    }
    manifests: dict[str, dict[str, Any]] = {}
    manifests[model_name] = {"name": model_name, "variant": "fp32", **common,
                             "export": {"max_abs_diff_vs_torch": diffs, "dynamic_axes":
                                        ["batch", "height", "width"] if fully_conv else ["batch"],
                                        "seconds": round(time.perf_counter() - t0, 1)},
                             "batch_size": bs, "batch_rates": {str(k): round(v) for k, v in rates.items()}}
    variants = (["fp16"] if fp16 else []) + (["int8"] if int8 else [])
    for v in variants:
        vname = f"{model_name}-{v}"
        vpath = onnx_path(vname, models_dir)
        if v == "fp16":
            to_fp16(path, vpath)
        else:
            to_int8(path, vpath, dataset, calib_n)
        vs = make_session(vpath, 1)
        got = vs.run(None, {vs.get_inputs()[0].name: real})[0]
        diff = float(np.abs(got.astype(np.float64) - torch_reference(model, real, fully_conv)).max())
        vsess = make_session(vpath, threads)
        vbs, vrates = choose_batch_size(lambda x: vsess.run(None, {vsess.get_inputs()[0].name: x}))
        print(f"{vpath.name}: max |{v} - torch fp32| = {diff:.2e} on real samples; batch size {vbs} "
              f"({', '.join(f'{k}: {r:,.0f}/s' for k, r in vrates.items())})", flush=True)
        extra = {"calibration": f"first {calib_n} samples of the {dataset} tune split, MinMax, QDQ, per-channel "
                                "int8 weights, uint8 activations"} if v == "int8" else {
                 "conversion": "onnxruntime.transformers.float16, float32 inputs/outputs kept"}
        manifests[vname] = {"name": vname, "variant": v, **common, **extra,
                            "export": {"max_abs_diff_vs_torch_fp32_real": diff},
                            "batch_size": vbs, "batch_rates": {str(k): round(r) for k, r in vrates.items()}}
    for name, man in manifests.items():
        p = onnx_path(name, models_dir)
        man["onnx_sha256"], man["onnx_bytes"] = sha256(p), p.stat().st_size
        manifest_path(name, models_dir).write_text(json.dumps(man, indent=2) + "\n")  # batch size read by the detector
    if evaluate:
        evaluate_models(manifests, models_dir, eval_dataset or dataset, eval_n, tune_n, threads, baseline)
    for name, man in manifests.items():
        manifest_path(name, models_dir).write_text(json.dumps(man, indent=2) + "\n")
        print(f"wrote {onnx_path(name, models_dir)} and {manifest_path(name, models_dir).name}", flush=True)
    return manifests


TEST_KEYS = ("n_samples", "n_positive", "rmse_px", "rmse_axis_px", "median_err_px", "p95_err_px", "precision",
             "recall", "f1", "accuracy", "threshold", "fps_single", "fps_batch", "batch_size", "tune_f1")


def evaluate_models(manifests: dict[str, dict[str, Any]], models_dir: Path, dataset: str, n: int, tune_n: int,
                    threads: int | None, baseline: str | None) -> None:
    """One ``markerbench.run`` over every exported file (+ the baseline); fills ``test_metrics``."""
    from markerbench.plugins import get_registry

    reg = get_registry()
    if dataset not in reg.datasets:
        for man in manifests.values():
            man["test_metrics"] = None
            man["test_note"] = f"dataset {dataset!r} is not registered here; evaluate later"
        return
    dets: list[Any] = [detector_class(name, models_dir)() for name in manifests]
    for d in dets:
        d.set_threads(threads)
        manifests[d.name]["contract_markers_max_err_px"] = round(contract_error(d), 4)
    ds_raw = bool(reg.datasets[dataset].cls.raw_input)
    if baseline and baseline in reg.detectors and not ds_raw:
        dets.append(reg.build_detector(baseline))
    res = markerbench.run(detectors=dets, dataset=dataset, n=n, tune_n=tune_n, threads=threads, fps=True,
                          progress=False)
    rows = {r["detector"]: r for r in res.rows}
    base = rows.get(baseline) if baseline else None
    for name, man in manifests.items():
        row = rows[name]
        man["test_metrics"] = {k: row.get(k) for k in TEST_KEYS}
        man["test_metrics"].update({"dataset": dataset, "split": "test", "threads": threads, "status": row["status"],
                                    "error": row["error"], "note": row.get("note")})
        same_run = {k: {"fps_single": r.get("fps_single"), "fps_batch": r.get("fps_batch"),
                        "rmse_axis_px": r.get("rmse_axis_px")} for k, r in rows.items() if k != name}
        man["same_run"] = same_run
        if base and base.get("fps_single") and row.get("fps_batch"):
            man["test_metrics"]["fps_batch_over_baseline_fps_single"] = round(row["fps_batch"] / base["fps_single"], 3)
            man["test_metrics"]["baseline"] = baseline
        fp32 = rows.get(man["base_model"])
        if man["variant"] != "fp32" and fp32 and fp32.get("fps_batch") and row.get("fps_batch"):
            man["test_metrics"]["fps_batch_over_fp32"] = round(row["fps_batch"] / fp32["fps_batch"], 3)
        tm = man["test_metrics"]
        print(f"{name}: rmse_axis {_fmt(tm['rmse_axis_px'])} px, F1 {_fmt(tm['f1'])}, fps_batch "
              f"{_fmt(tm['fps_batch'], ',.0f')}, fps_single {_fmt(tm['fps_single'], ',.0f')}", flush=True)
    if base:
        print(f"{baseline}: rmse_axis {_fmt(base['rmse_axis_px'])} px, F1 {_fmt(base['f1'])}, fps_single "
              f"{_fmt(base['fps_single'], ',.0f')}, fps_batch {_fmt(base['fps_batch'], ',.0f')} (same run)", flush=True)


def _fmt(v: Any, fmt: str = ".4f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


# --------------------------------------------------------------------------------------
# Whole-frame models (paper Sec. III-E, Fig. 7)

#: Catalogue models with a dedicated whole-frame export, and the file it writes. The
#: valid-convolution stacks (hsmt4ft, hsmt4ft-s2) need none: their own ONNX file has
#: dynamic H, W and the whole-frame detectors serve it directly.
FRAME_EXPORTS = {"mixed-centroid": "mixed-centroid-frame"}
DEFAULT_FRAME_STRIDE = 2
#: Frame sizes on which the exported file is checked against torch (odd sizes included).
FRAME_CHECK_SHAPES = ((24, 24), (24, 40), (40, 56), (61, 83), (97, 130))


def export_frame_onnx(frame: nn.Module, path: Path, opset: int = OPSET) -> None:
    """torch.onnx.export of a whole-frame module: dynamic batch, H and W (>= 24)."""
    frame.eval()
    x = torch.rand(1, 1, 48, 64)
    shapes = {0: torch.export.Dim("batch", min=1, max=1 << 10),
              2: torch.export.Dim("height", min=PATCH, max=1 << 14),
              3: torch.export.Dim("width", min=PATCH, max=1 << 14)}
    path.parent.mkdir(parents=True, exist_ok=True)
    prog = torch.onnx.export(frame, (x,), None, input_names=["image"], output_names=["xyp"], opset_version=opset,
                             dynamo=True, dynamic_shapes=(shapes,), external_data=False, optimize=True,
                             verbose=False)
    prog.save(str(path), external_data=False)


def padding_effect(patch_model: MixedCentroid, frame: nn.Module, n: int = 256, seed: int = 0,
                   pad: int | None = None) -> dict[str, float]:
    """How much the frame model's real neighbourhood moves the outputs (vs the patch model's zero padding).

    ``n`` easy markers (``sample_easy``) are rendered exactly in a (24 + 2 pad)^2 canvas,
    so the 24x24 crop at (pad, pad) is a training-like patch and the pixels around it are
    the marker's real surroundings (its background, the rest of a large disc). The patch
    model sees the crop (zero padding inside it); the frame model's window at (pad, pad)
    sees the same pixels with their real neighbours. Returns the max and mean of the
    position difference (px) and of |dP|, and each one's RMSE against the truth.
    """
    from markerbench.datasets.synthetic.distributions import sample_easy
    from markerbench.datasets.synthetic.render import render_batch

    s = int(frame.stride)
    pad = pad if pad is not None else s * -(-PATCH // s)  # >= 24 and a multiple of the stride
    rng = np.random.default_rng(seed)
    params, _ = sample_easy(rng, n)
    params.x = params.x + pad
    params.y = params.y + pad
    size = PATCH + 2 * pad
    big = np.clip(np.rint(render_batch(params, (size, size))), 0, 255).astype(np.float32) / 255.0
    crop = big[:, pad : pad + PATCH, pad : pad + PATCH]
    if pad % s:
        raise ValueError(f"pad {pad} must be a multiple of the stride {s}")
    with torch.no_grad():
        p = patch_model(torch.from_numpy(crop[:, None])).numpy().astype(np.float64)
        f = frame(torch.from_numpy(big[:, None])).numpy().astype(np.float64)[:, :, pad // s, pad // s]
    truth = np.stack([params.x - pad, params.y - pad], axis=1)
    pp, fp = p[:, :2] * PATCH - 0.5, f[:, :2] * PATCH - 0.5
    dpos = np.hypot(*(fp - pp).T)
    rmse = lambda e: float(np.sqrt(np.mean(np.sum(e ** 2, axis=1) / 2)))  # noqa: E731  (rmse_axis)
    return {"n": n, "max_position_diff_px": float(dpos.max()), "mean_position_diff_px": float(dpos.mean()),
            "max_abs_dP": float(np.abs(f[:, 2] - p[:, 2]).max()), "mean_abs_dP": float(np.abs(f[:, 2] - p[:, 2]).mean()),
            "patch_rmse_axis_px": rmse(pp - truth), "frame_window_rmse_axis_px": rmse(fp - truth)}


def verify_frame(patch_model: MixedCentroid, frame: nn.Module, path: Path, real: np.ndarray,
                 tol: float = MAX_DIFF) -> dict[str, float]:
    """Max abs differences of the whole-frame ONNX file against its definitions.

    * ``patch_*``: on a 24x24 input (one window; the frame's zero padding is the patch's)
      the frame model equals the patch model (real and random patches);
    * ``torch_HxW``: ONNX Runtime vs the torch frame module on random frames;
    * ``windows_HxW``: ONNX Runtime vs :func:`frame_models.window_reference` (the conv
      stack over the frame, then the patch model's own per-window code on every window).
    """
    from .frame_models import window_reference

    sess = make_session(path, 1)
    name = sess.get_inputs()[0].name
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}
    for key, x in (("patch_real", real), ("patch_random", rng.random((37, 1, PATCH, PATCH), dtype=np.float32))):
        got = sess.run(None, {name: x})[0]
        with torch.no_grad():
            ref = patch_model(torch.from_numpy(x)).numpy()
        if got.shape != (len(x), 3, 1, 1):
            raise AssertionError(f"{path.name}: a 24x24 input gave a map of shape {got.shape}")
        out[key] = float(np.abs(got[:, :, 0, 0].astype(np.float64) - ref).max())
    for h, w in FRAME_CHECK_SHAPES:
        x = rng.random((2, 1, h, w), dtype=np.float32)
        got = sess.run(None, {name: x})[0].astype(np.float64)
        with torch.no_grad():
            ref = frame(torch.from_numpy(x)).numpy()
        win = window_reference(patch_model, torch.from_numpy(x), int(frame.stride)).numpy()
        if got.shape != ref.shape or got.shape != win.shape:
            raise AssertionError(f"{path.name} {h}x{w}: ONNX map {got.shape}, torch {ref.shape}, windows {win.shape}")
        out[f"torch_{h}x{w}"] = float(np.abs(got - ref).max())
        out[f"windows_{h}x{w}"] = float(np.abs(got - win).max())
    worst = max(out.values())
    print(f"{path.name}: max |onnx - reference| = {worst:.2e} ({', '.join(f'{k} {v:.1e}' for k, v in out.items())})",
          flush=True)
    if not worst < tol:
        raise AssertionError(f"{path.name}: the whole-frame ONNX differs from its reference by {worst:.3e} (> {tol})")
    return out


def frame_rate(path: Path, shape: tuple[int, int] = (480, 640), threads: int | None = None,
               repeats: int = 5) -> float:
    """Frames/s of one ONNX Runtime run per frame (network only), median of ``repeats``."""
    sess = make_session(path, threads)
    name = sess.get_inputs()[0].name
    x = np.random.default_rng(0).random((1, 1, *shape), dtype=np.float32)
    sess.run(None, {name: x})
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sess.run(None, {name: x})
        times.append(time.perf_counter() - t0)
    return 1.0 / float(np.median(times))


def _display_path(p: Path) -> str:
    """``p`` relative to the working directory when it lies under it (manifests hold no machine paths)."""
    try:
        return str(Path(p).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def load_checkpoint(model_name: str, work: str | Path | None) -> tuple[nn.Module, dict[str, Any], Path]:
    work = Path(work) if work else DEFAULT_WORK / model_name
    best = work / "best.pt"
    if not best.exists():
        raise FileNotFoundError(f"{best} not found: run `markerbench train {model_name}` first (or pass --work)")
    ck = read_checkpoint(best)
    return restore(model_name, ck), ck, best


def restore(model_name: str, ck: dict[str, Any]) -> nn.Module:
    """The checkpoint's network in eval mode; a weight-tied (``--equivariant``) one as its
    plain ConvStack, so the exported graph is the catalogue's architecture."""
    model = build(model_name, ck.get("config", {}).get("equivariant"))
    model.load_state_dict(ck["model"])
    if hasattr(model, "to_plain"):
        model = model.to_plain()
    return model.eval()


def export_frame(model_name: str = "mixed-centroid", work: str | Path | None = None,
                 models_dir: str | Path | None = None, stride: int = DEFAULT_FRAME_STRIDE,
                 threads: int | None = None) -> dict[str, Any]:
    """Write the whole-frame ONNX file of ``model_name`` (+ manifest) from its ``best.pt``; return the manifest.

    ``markerbench export mixed-centroid --frame [--frame-stride S]`` calls this, so the
    file can be regenerated whenever the checkpoint is retrained.
    """
    from .frame_models import MixedCentroidFrame, numeric_range

    if model_name not in FRAME_EXPORTS:
        raise ValueError(f"no dedicated whole-frame export for {model_name!r} (have: {', '.join(FRAME_EXPORTS)}); "
                         "hsmt4ft and hsmt4ft-s2 are served whole-frame from their own ONNX files")
    if not 1 <= int(stride) <= PATCH:
        raise ValueError(f"stride {stride}: expected 1..{PATCH}")
    models_dir = Path(models_dir) if models_dir else MODELS_DIR
    model, ck, best = load_checkpoint(model_name, work)
    frame = MixedCentroidFrame(model, stride).eval()
    rng_bound = numeric_range(model)
    if rng_bound >= 87.0:
        print(f"warning: conv3's output range bound is {rng_bound:.1f} (>= 87): exp(h - frame max) may underflow in "
              "a window far below the frame's maximum (then clamped, not NaN); see frame_models.numeric_range",
              flush=True)
    fname = FRAME_EXPORTS[model_name]
    path = onnx_path(fname, models_dir)
    t0 = time.perf_counter()
    export_frame_onnx(frame, path)
    cfg = ck["config"]
    real = real_samples(cfg["dataset"], 256)
    diffs = verify_frame(model, frame, path, real)
    pad = padding_effect(model, frame)
    print(f"{path.name}: real neighbourhood vs the patch model's zero padding: position diff max "
          f"{pad['max_position_diff_px']:.3f} px, mean {pad['mean_position_diff_px']:.3f} px; |dP| max "
          f"{pad['max_abs_dP']:.3f}; rmse_axis patch {pad['patch_rmse_axis_px']:.4f} px, frame window "
          f"{pad['frame_window_rmse_axis_px']:.4f} px", flush=True)
    fps = frame_rate(path, (480, 640), threads)
    print(f"{path.name}: {fps:.1f} frames/s at 640x480 (network only, threads={threads})", flush=True)
    import onnxruntime

    man = {
        "name": fname, "variant": "fp32", "base_model": model_name, "arch": SPECS[model_name].arch, "frame": True,
        "stride": int(stride), "window": PATCH,
        "convention": f"output map (B, 3, H', W'), H' = (H - 24) // {stride} + 1: window (j, i) has its top-left at "
                      f"({stride}*j, {stride}*i); x_px = {stride}*j + x*24 - 0.5, y_px = {stride}*i + y*24 - 0.5 "
                      "(the patch model's sigmoid pixel-edge units inside the window); third output = confidence P",
        "padding": "the patch model zero-pads each 24x24 patch ('same' convs); here the convs run once over the frame, "
                   "so a window's features within 6 px of its border use the real neighbouring pixels (zero padding "
                   "only at the frame border). On a 24x24 input the two are the same network.",
        "numerics": {"exp_reference": "per-channel maximum over the frame (window sums are invariant to it)",
                     "conv3_output_range_bound": round(rng_bound, 3), "window_sum_floor": 1e-30},
        "input": {"name": "image", "shape": ["batch", 1, "height", "width"], "dtype": "float32",
                  "scale": "uint8 / 255"},
        "output": {"name": "xyp", "shape": ["batch", 3, "h'", "w'"]},
        "checkpoint": {"path": _display_path(best), "sha256": sha256(best), "epoch": ck.get("epoch"), "val": ck.get("val"),
                       "git_commit_trained": ck.get("git_commit"), "samples_seen": ck.get("samples_seen")},
        "dataset": {"name": cfg["dataset"], "version": ck.get("dataset_version")},
        "git_commit_exported": git_commit(), "torch_version": torch.__version__,
        "onnxruntime_version": onnxruntime.__version__, "opset": OPSET,
        "macs_per_pixel": int(sum(c.in_channels * c.out_channels * c.kernel_size[0] * c.kernel_size[1]
                                  for c in (model.conv1, model.conv2, model.conv3))),
        "export": {"max_abs_diff": diffs, "dynamic_axes": ["batch", "height", "width"],
                   "seconds": round(time.perf_counter() - t0, 1)},
        "padding_effect": pad,
        "frames_per_s_640x480_network_only": round(fps, 2), "threads": threads,
    }
    man["onnx_sha256"], man["onnx_bytes"] = sha256(path), path.stat().st_size
    manifest_path(fname, models_dir).write_text(json.dumps(man, indent=2) + "\n")
    print(f"wrote {path} and {manifest_path(fname, models_dir).name}", flush=True)
    return man
