"""Accuracy of the whole-frame CNN detectors and of their decoding variants on synthetic frames.

Run from the repository root:

    python plugins/markerbench-hsmt4ft/benchmarks/frame_accuracy.py [--frames 30] [--threads 1] [--detectors a,b]

Three frame sets from ``markerbench_hsmt4ft.frame_scenes.random_frame`` (exact box-filter
rendering, centres known exactly): "flat" (160x120, a uniform grey, 4 markers, no
noise), "noise" (320x240, uniform grey, 8 markers, Gaussian noise sigma 3 grey levels)
and "photo" (320x240, a crop of a negative photo around the markers, 8 markers, no
noise). Marker semi-axes from frame_scenes' defaults, easy-generator colours, random
rotations and shear.

If the core registers the ``secchi-frames`` dataset (640x480 frames, 3-12 Secchi disks
over photos and clutter, gradient, blur, noise), its first ``--frames`` tune frames are
a fourth set ("secchi-frames").

Reference rows ("patch@crop"): the patch model on the 24x24 crop whose centre is the
nearest pixel corner/centre to each true marker (the best case for a patch detector
that is handed the right window), where a patch model is shipped.

Each frame's map is computed once per detector; every decoding variant
(refine peak / cluster / centred x score peak / cluster) is applied to the same maps.
Per variant: recall within 4 px (every detection counts), AP (all-point, greedy
score-ordered matching within 4 px, markerbench.frame_metrics), F1 at the best
threshold, and over matched markers (every detection within 4 px, whatever its score)
the RMSE (Euclidean), rmse_axis, p95 and max error. ``*`` marks the detector's default
decoding (cluster_px 2.5, iterations 3 throughout), before its last stage; the row
``+subpix`` is that default with the cornerSubPix stage (``subpix_win``), i.e. what
``detect`` returns.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from markerbench.scoring.frame_metrics import FrameMatches, choose_frame_threshold, match_frame, pr_curve, average_precision
from markerbench_hsmt4ft.frame_detector import decode_map, shipped_frame_detectors
from markerbench_hsmt4ft.frame_scenes import random_frame
from markerbench_hsmt4ft.onnx_detector import shipped_detectors

SETS = {
    "flat": dict(shape=(120, 160), n=4, background="flat", noise=0.0),
    "noise": dict(shape=(240, 320), n=8, background="flat", noise=3.0),
    "photo": dict(shape=(240, 320), n=8, background="photo", noise=0.0),
}
#: Patch detector of each frame detector, for the "patch model on centred crops" reference rows.
PATCH_OF = {"hsmt4ft-frame": "hsmt4ft", "hsmt4ft-s2-frame": "hsmt4ft-s2", "mixed-centroid-frame": None}


def frames(kind: str, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    if kind == "secchi-frames":
        import markerbench

        chunk = next(markerbench.get_dataset("secchi-frames").iter_chunks("tune", count, count))
        return list(zip(chunk.images, chunk.points))
    rng = np.random.default_rng(seed)
    return [random_frame(rng, **SETS[kind]) for _ in range(count)]


def score_variant(maps: list[np.ndarray], truths: list[np.ndarray], stride: int, then=None, images=None,
                  **kw) -> dict[str, float]:
    """Scores of one decoding variant; ``then(image, detections)`` (with ``images``) is a last stage."""
    parts = []
    for k, (m, t) in enumerate(zip(maps, truths)):
        d = decode_map(m, stride, **kw)
        if then is not None and len(d):
            d = then(images[k], d)
        parts.append(match_frame(d.xy, d.score, None, t, None, 4.0))
    fm = FrameMatches.concat(parts)
    rec, prec, _ = pr_curve(fm)
    thr, f1 = choose_frame_threshold(fm)
    err = np.hypot(*fm.dxy[fm.hit].T) if fm.hit.any() else np.zeros(1)
    return {"recall": fm.hit.sum() / fm.n_true, "ap": average_precision(rec, prec) or 0.0, "f1": f1,
            "rmse": float(np.sqrt(np.mean(err ** 2))), "rmse_axis": float(np.sqrt(np.mean(err ** 2) / 2)),
            "p95": float(np.percentile(err, 95)), "max": float(err.max()), "dets": len(fm.score) / len(maps)}


def patch_reference(cls, fr, threads: int) -> dict[str, float]:
    det = cls()
    det.set_threads(threads)
    crops, origins, truth = [], [], []
    for im, t in fr:
        for x, y in t:
            x0, y0 = int(round(x - 11.5)), int(round(y - 11.5))
            if x0 < 0 or y0 < 0 or x0 + 24 > im.shape[1] or y0 + 24 > im.shape[0]:
                continue  # too close to the border for a centred crop
            crops.append(im[y0 : y0 + 24, x0 : x0 + 24])
            origins.append((x0, y0))
            truth.append((x, y))
    got = np.array([d.top().xy[0] for d in det.detect_batch(np.stack(crops))]) + np.array(origins)
    err = np.hypot(*(got - np.array(truth)).T)
    return {"rmse": float(np.sqrt(np.mean(err ** 2))), "rmse_axis": float(np.sqrt(np.mean(err ** 2) / 2)),
            "p95": float(np.percentile(err, 95)), "max": float(err.max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--detectors", default=None, help="comma-separated (default: every shipped frame detector)")
    args = ap.parse_args()
    classes = {c.name: c for c in shipped_frame_detectors()}
    patch_classes = {c.name: c for c in shipped_detectors()}
    names = args.detectors.split(",") if args.detectors else list(classes)
    kinds = list(SETS)
    from markerbench.plugins import get_registry

    if "secchi-frames" in get_registry().datasets:
        kinds.append("secchi-frames")
    sets = {k: frames(k, args.frames, args.seed + i) for i, k in enumerate(kinds)}
    n_true = {k: sum(len(t) for _, t in v) for k, v in sets.items()}
    print(f"frames per set: {args.frames}; markers: {n_true}; threads {args.threads}")
    hdr = f"{'detector':22} {'set':13} {'refine':8} {'score':8} {'recall':>6} {'AP':>6} {'F1':>6} {'rmse':>6} " \
          f"{'rmseAx':>6} {'p95':>6} {'max':>6} {'dets/fr':>7}"
    print(hdr)
    for name in names:
        det = classes[name]()
        det.set_threads(args.threads)
        for kind, fr in sets.items():
            maps = [det.run_map((im.astype(np.float32) / 255.0)[None, None])[0] for im, _ in fr]
            truths = [t for _, t in fr]
            if PATCH_OF.get(name) in patch_classes:
                r = patch_reference(patch_classes[PATCH_OF[name]], fr, args.threads)
                print(f"{name:22} {kind:13} {'patch@crop':17} {'':6} {'':6} {'':6} {r['rmse']:6.3f} "
                      f"{r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f}", flush=True)
            default = (det.config["refine"], det.config["score"])
            for refine, score in itertools.product(("peak", "cluster", "centred"), ("peak", "cluster")):
                r = score_variant(maps, truths, det.stride, refine=refine, score=score)
                mark = "*" if (refine, score) == default else " "
                print(f"{name:22} {kind:13} {refine:8} {score:8} {r['recall']:6.3f} {r['ap']:6.3f} {r['f1']:6.3f} "
                      f"{r['rmse']:6.3f} {r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f} {r['dets']:7.1f} {mark}",
                      flush=True)
            if det.config["subpix_win"]:
                r = score_variant(maps, truths, det.stride, then=det.subpix, images=[im for im, _ in fr],
                                  refine=default[0], score=default[1])
                print(f"{name:22} {kind:13} {'+subpix':8} {'':8} {r['recall']:6.3f} {r['ap']:6.3f} {r['f1']:6.3f} "
                      f"{r['rmse']:6.3f} {r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f} {r['dets']:7.1f}",
                      flush=True)


if __name__ == "__main__":
    main()
