"""Whole-frame CNN detectors vs tiling the frame into 24x24 windows for the patch model.

Run from the repository root:

    python plugins/markerbench-hsmt4ft/benchmarks/frame_throughput.py [--sizes 640x480,1280x1024,2048x1536]
        [--threads 2] [--repeats 3] [--subset 16384] [--detectors hsmt4ft-frame,...]

For each whole-frame detector (hsmt4ft-frame, hsmt4ft-s2-frame, mixed-centroid-frame)
and frame size, in one process with one thread count:

* ``net``: frames/s of the one ONNX Runtime run over the frame (float32 (1,1,H,W));
  ``detect``: frames/s of ``detect(frame)`` (uint8 conversion + network + numpy NMS and
  refinement, then the cornerSubPix stage, ``subpix_win`` 4) on a 320x240-photo-tiled
  frame with a few markers; ``no subpix``: the same with ``subpix_win=0``;
* ``tiles``: frames/s of the same 24x24 windows pushed through the patch model instead,
  i.e. the patch model evaluated on every window the frame model covers, at stride 1
  (every window; the paper's Fig. 7 grid for hsmt4ft) and at the frame model's own
  stride. The patch model is the SAME ONNX file run on (B,1,24,24) batches (for the
  valid-conv stacks that is the patch model; the whole-frame Mixed Centroid on a 24x24
  input is the patch model too, exactly: see training/export.py verify_frame), batch
  size from the patch model's manifest (256 otherwise). Its windows/s rate is measured
  on ``--subset`` windows cropped from a 640x480 frame (crop + run; the copy into the
  batch is included) and extrapolated to every window of each frame size;
* ratios ``net / tiles`` (same process, same threads);
* GFLOP/s: ``eff`` = the patch-equivalent work (2 x patch MACs x windows, the work the
  tiles do) per second of the frame network, so it may exceed the machine's peak;
  ``net`` = the frame network's own arithmetic (2 x conv MACs + pooling adds, counted
  from the ONNX graph) per second; ``tiles`` = the patch model's GFLOP/s.

Timing: median of ``--repeats`` after one warm-up; the thread count is printed. The
machine may be shared (training jobs): compare ratios within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from markerbench_hsmt4ft.catalog import PATCH, onnx_path
from markerbench_hsmt4ft.frame_detector import shipped_frame_detectors
from markerbench_hsmt4ft.frame_scenes import random_frame
from markerbench_hsmt4ft.onnx_detector import make_session, read_manifest


def graph_cost(path, h: int, w: int) -> tuple[float, float]:
    """(conv MACs, pooling adds) of one run of the ONNX graph on a (1,1,h,w) input."""
    import onnx
    from onnx import helper, numpy_helper

    m = onnx.load(str(path))
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    shape = {m.graph.input[0].name: (1, h, w)}  # tensor -> (C, H, W) for the spatial tensors
    macs = adds = 0.0
    for node in m.graph.node:
        attrs = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        src = [shape[i] for i in node.input if i in shape]
        if not src:
            continue
        c, hh, ww = src[0]
        if node.op_type in ("Conv", "AveragePool", "MaxPool"):
            k = attrs.get("kernel_shape") or list(inits[node.input[1]].shape[2:])
            st = attrs.get("strides", [1, 1])
            p = attrs.get("pads", [0, 0, 0, 0])
            ho = (hh + p[0] + p[2] - k[0]) // st[0] + 1
            wo = (ww + p[1] + p[3] - k[1]) // st[1] + 1
            if node.op_type == "Conv":
                wt = inits[node.input[1]]
                macs += float(np.prod(wt.shape)) * ho * wo
                c = wt.shape[0]
            else:
                adds += float(c * k[0] * k[1]) * ho * wo
            out = (c, ho, wo)
        elif node.op_type == "Concat":
            out = (sum(s[0] for s in src), hh, ww)
        elif node.op_type.startswith("Reduce"):
            out = (c, 1, 1)
        else:  # element-wise, broadcasting
            out = (max(s[0] for s in src), max(s[1] for s in src), max(s[2] for s in src))
        for o in node.output:
            shape[o] = out
    return macs, adds


def median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def frame_of(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    im, _ = random_frame(np.random.default_rng(seed), (240, 320), n=8, background="photo")
    reps = (-(-shape[0] // 240), -(-shape[1] // 320))
    return np.ascontiguousarray(np.tile(im, reps)[: shape[0], : shape[1]])


def n_windows(h: int, w: int, s: int) -> int:
    return ((h - PATCH) // s + 1) * ((w - PATCH) // s + 1)


def patch_model_file(det, work: str) -> tuple[str, str]:
    """The ONNX file that is the patch model of ``det``, and how it was obtained.

    The valid-conv stacks: their own file. Mixed Centroid: the shipped patch model
    (models/mixed-centroid.onnx: fixed 24x24 graph, a per-patch reduction + MatMul; the
    same checkpoint as the whole-frame file); without it, its patch export written to a
    temporary file from the checkpoint in ``work`` when torch is here, else the
    whole-frame file on 24x24 inputs (the same outputs, a slower graph).
    """
    if det.spec.model == det.spec.base:
        return str(det.model_path), "its own ONNX file on (B,1,24,24)"
    shipped = onnx_path(det.spec.base)
    if shipped.exists():
        return str(shipped), f"the shipped patch model {shipped.name} on (B,1,24,24)"
    try:
        import tempfile
        from pathlib import Path

        from markerbench_hsmt4ft.training.export import export_onnx, load_checkpoint

        model, _, best = load_checkpoint(det.spec.base, work)
        path = Path(tempfile.mkdtemp()) / f"{det.spec.base}.onnx"
        export_onnx(model, path, fully_conv=False)
        return str(path), f"the patch export of {best} (temporary file)"
    except Exception as exc:  # no torch / no checkpoint
        return str(det.model_path), f"the whole-frame file on (B,1,24,24) ({type(exc).__name__}: {exc})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="640x480,1280x1024,2048x1536", help="WxH,...")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--subset", type=int, default=16384, help="windows timed through the patch model")
    ap.add_argument("--detectors", default=None)
    ap.add_argument("--mixed-work", default="plugins/markerbench-hsmt4ft/checkpoints/mixed-centroid-anybg2",
                    help="checkpoint folder of the mixed-centroid patch model, used only when "
                         "models/mixed-centroid.onnx is missing (for its patch ONNX graph)")
    args = ap.parse_args()
    sizes = [tuple(int(v) for v in s.split("x"))[::-1] for s in args.sizes.split(",")]  # (H, W)
    classes = {c.name: c for c in shipped_frame_detectors()}
    names = args.detectors.split(",") if args.detectors else list(classes)
    import onnxruntime

    print(f"threads {args.threads}; repeats {args.repeats}; onnxruntime {onnxruntime.__version__}; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs; load average "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'detector':21} {'frame':>9} {'s':>2} {'windows':>9} {'net fps':>8} {'detect':>8} {'no subpix':>9} {'tiles s=1':>9} "
          f"{'tiles s':>8} {'x s=1':>7} {'x s':>6} {'eff GF/s':>8} {'net GF/s':>8} {'tile GF/s':>9}")
    for name in names:
        det = classes[name]()
        det.set_threads(args.threads)
        plain = classes[name](subpix_win=0)
        plain.set_threads(args.threads)
        s = det.stride
        sess, inp = det.session, det._input
        pfile, how = patch_model_file(det, args.mixed_work)
        psess = make_session(pfile, args.threads)
        pinp = psess.get_inputs()[0].name
        bs = int(read_manifest(det.spec.base).get("batch_size") or 256)
        p_macs, _ = graph_cost(det.model_path, PATCH, PATCH)
        # the patch model on a subset of windows (crop + run), windows/s
        src = frame_of((480, 640), 1).astype(np.float32) / np.float32(255.0)
        views = np.lib.stride_tricks.sliding_window_view(src, (PATCH, PATCH))
        rng = np.random.default_rng(0)
        pos = rng.integers(0, [views.shape[0], views.shape[1]], size=(args.subset, 2))

        def tiles() -> None:
            for k in range(0, len(pos), bs):
                p = pos[k : k + bs]
                batch = np.ascontiguousarray(views[p[:, 0], p[:, 1]])[:, None]
                psess.run(None, {pinp: batch})

        win_rate = len(pos) / median_time(tiles, args.repeats)
        for h, w in sizes:
            im = frame_of((h, w))
            x = (im.astype(np.float32) / np.float32(255.0))[None, None]
            t_net = median_time(lambda: sess.run(None, {inp: x}), args.repeats)
            t_det = median_time(lambda: det.detect(im), args.repeats)
            t_plain = median_time(lambda: plain.detect(im), args.repeats)
            nw1, nws = n_windows(h, w, 1), n_windows(h, w, s)
            t_t1, t_ts = nw1 / win_rate, nws / win_rate
            macs, adds = graph_cost(det.model_path, h, w)
            eff = 2.0 * p_macs * nws / t_net / 1e9
            net = (2.0 * macs + adds) / t_net / 1e9
            tile_gf = 2.0 * p_macs * win_rate / 1e9
            print(f"{name:21} {w:>4}x{h:<4} {s:>2} {nws:>9,} {1 / t_net:8.2f} {1 / t_det:8.2f} {1 / t_plain:9.2f} {1 / t_t1:9.4f} "
                  f"{1 / t_ts:8.4f} {t_t1 / t_net:7.0f} {t_ts / t_net:6.0f} {eff:8.0f} {net:8.1f} {tile_gf:9.1f}",
                  flush=True)
        print(f"{'':21} patch model: {win_rate:,.0f} windows/s at batch {bs} (crop + run), "
              f"{p_macs / 1e6:.3f} M MACs/window; {how}", flush=True)


if __name__ == "__main__":
    main()
