"""Accuracy of the whole-frame CNN detectors and of their decoding variants on synthetic frames.

Run from the repository root:

    python plugins/markerbench-hsmt4ft/benchmarks/frame_accuracy.py [--frames 30] [--threads 1] [--detectors a,b]
        [--sets flat,noise,photo,secchi-frames,store-separation] [--grid] [--no-variants]

Three frame sets from ``markerbench_hsmt4ft.frame_scenes.random_frame`` (exact box-filter
rendering, centres known exactly): "flat" (160x120, a uniform grey, 4 markers, no
noise), "noise" (320x240, uniform grey, 8 markers, Gaussian noise sigma 3 grey levels)
and "photo" (320x240, a crop of a negative photo around the markers, 8 markers, no
noise). Marker semi-axes from frame_scenes' defaults, easy-generator colours, random
rotations and shear.

If the core registers the ``secchi-frames`` dataset (640x480 frames, 3-12 Secchi disks
over photos and clutter, gradient, blur, noise), its first ``--frames`` tune frames are
a fourth set ("secchi-frames"). ``--sets`` picks the sets; "store-separation" (the first
``--frames`` tune frames of the 1280x1024 flight-test video) is only read when named.
Only tune splits are read: what is chosen here must not have seen a test frame.

Reference rows ("patch@crop"): the patch model on the 24x24 crop whose centre is the
nearest pixel corner/centre to each true marker (the best case for a patch detector
that is handed the right window), where a patch model is shipped.

Each frame's map is computed once per detector; every decoding variant
(refine peak / cluster / centred x score peak / cluster) is applied to the same maps.
Per variant: recall within 4 px (every detection counts), AP (all-point, greedy
score-ordered matching within 4 px, markerbench.frame_metrics), F1 at the best
threshold, and over matched markers (every detection within 4 px, whatever its score)
the RMSE (Euclidean), rmse_axis, p95 and max error; then, at the F1-best threshold (what
a tracker keeps), the recall (``rec@t``), the RMSE (``rmse@t``) and max error
(``max@t``) of the matches scoring at least that. ``*`` marks the detector's default
decoding (cluster_px 2.5, iterations 3 throughout), before its last stage. The rows
``+STAGE`` (``w`` subpix_win, ``ms`` max_shift, ``s`` saddle_sigma, ``k``
saddle_half_window) are that default decoding followed by each last stage (``subpix`` =
cornersubpix, saddle, none, with the detector's other options), ``*`` again marking the
detector's own, i.e. what ``detect`` returns. ``--grid`` adds last stages over
``max_shift``, ``subpix_win`` and the saddle fit's ``saddle_sigma`` and
``saddle_half_window`` (how the whole-frame defaults were chosen; catalog.FRAME_SPECS);
``--no-variants`` leaves out the decoding variants.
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


#: Datasets read as frame sets (their tune split only).
DATASET_SETS = ("secchi-frames", "store-separation")
#: Last stages compared after each detector's default decoding: option overrides.
LAST_STAGES: tuple[dict[str, object], ...] = ({"subpix": "none"}, {"subpix": "cornersubpix"}, {"subpix": "saddle"})


#: Short labels of the last-stage options in the printed rows.
SHORT = {"subpix": "", "subpix_win": "w", "max_shift": "ms", "saddle_sigma": "s", "saddle_half_window": "k"}


def stage_grid() -> list[dict[str, object]]:
    """``--grid``: cornerSubPix windows and saddle fits over max_shift, smoothing and window size."""
    out: list[dict[str, object]] = [{"subpix": "cornersubpix", "subpix_win": w, "max_shift": m}
                                    for w in (3, 4, 5) for m in (1.5, 3.0, 6.0)]
    out += [{"subpix": "saddle", "saddle_sigma": sg, "saddle_half_window": k, "max_shift": m}
            for sg in (0.7, 1.0, 1.5) for k in (3, 4, 5) for m in (1.5, 3.0, 6.0)]
    return out


def frames(kind: str, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` (image, true centres) pairs of set ``kind`` (a dataset's tune split, or synthetic)."""
    if kind in DATASET_SETS:
        import markerbench

        chunk = next(markerbench.get_dataset(kind).iter_chunks("tune", count, count))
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
    at = fm.hit & (fm.score >= thr)  # the matches a tracker keeps at the F1-best threshold
    err_at = np.hypot(*fm.dxy[at].T) if at.any() else np.zeros(1)
    return {"recall": fm.hit.sum() / fm.n_true, "ap": average_precision(rec, prec) or 0.0, "f1": f1,
            "rmse": float(np.sqrt(np.mean(err ** 2))), "rmse_axis": float(np.sqrt(np.mean(err ** 2) / 2)),
            "p95": float(np.percentile(err, 95)), "max": float(err.max()), "dets": len(fm.score) / len(maps),
            "recall_at": at.sum() / max(1, fm.n_true), "rmse_at": float(np.sqrt(np.mean(err_at ** 2))),
            "max_at": float(err_at.max())}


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
    ap.add_argument("--sets", default=None, help="comma-separated frame sets: flat, noise, photo, secchi-frames, "
                                                 "store-separation (default: the first four)")
    ap.add_argument("--grid", action="store_true", help="also a grid of last-stage settings (see the docstring)")
    ap.add_argument("--no-variants", action="store_true", help="skip the decoding variants and patch@crop rows")
    args = ap.parse_args()
    classes = {c.name: c for c in shipped_frame_detectors()}
    patch_classes = {c.name: c for c in shipped_detectors()}
    names = args.detectors.split(",") if args.detectors else list(classes)
    from markerbench.plugins import get_registry

    if args.sets:
        kinds = args.sets.split(",")
    else:
        kinds = list(SETS) + (["secchi-frames"] if "secchi-frames" in get_registry().datasets else [])
    seeds = {k: args.seed + i for i, k in enumerate((*SETS, *DATASET_SETS))}  # a set's frames never depend on --sets
    sets = {k: frames(k, args.frames, seeds[k]) for k in kinds}
    n_true = {k: sum(len(t) for _, t in v) for k, v in sets.items()}
    print(f"frames per set: {args.frames}; markers: {n_true}; threads {args.threads}")
    hdr = f"{'detector':22} {'set':13} {'refine':8} {'score':8} {'recall':>6} {'AP':>6} {'F1':>6} {'rmse':>6} " \
          f"{'rmseAx':>6} {'p95':>6} {'max':>6} {'dets/fr':>7} {'rec@t':>6} {'rmse@t':>6} {'max@t':>6}"
    print(hdr)
    for name in names:
        det = classes[name]()
        det.set_threads(args.threads)
        for kind, fr in sets.items():
            maps = [det.run_map((im.astype(np.float32) / 255.0)[None, None])[0] for im, _ in fr]
            truths = [t for _, t in fr]
            if PATCH_OF.get(name) in patch_classes and not args.no_variants:
                r = patch_reference(patch_classes[PATCH_OF[name]], fr, args.threads)
                print(f"{name:22} {kind:13} {'patch@crop':17} {'':6} {'':6} {'':6} {r['rmse']:6.3f} "
                      f"{r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f}", flush=True)
            default = (det.config["refine"], det.config["score"])
            variants = [] if args.no_variants else itertools.product(("peak", "cluster", "centred"),
                                                                     ("peak", "cluster"))
            for refine, score in variants:
                r = score_variant(maps, truths, det.stride, refine=refine, score=score)
                mark = "*" if (refine, score) == default else " "
                print(f"{name:22} {kind:13} {refine:8} {score:8} {r['recall']:6.3f} {r['ap']:6.3f} {r['f1']:6.3f} "
                      f"{r['rmse']:6.3f} {r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f} {r['dets']:7.1f} "
                      f"{r['recall_at']:6.3f} {r['rmse_at']:6.3f} {r['max_at']:6.3f} {mark}",
                      flush=True)
            images = [im for im, _ in fr]
            for over in (*LAST_STAGES, *(stage_grid() if args.grid else ())):
                stage = type(det)(**{**det.config, **over})
                r = score_variant(maps, truths, det.stride, images=images,
                                  then=lambda im, d, st=stage: st.last_stage(im[None], [d])[0],
                                  refine=default[0], score=default[1])
                mark = "*" if all(det.config[k] == v for k, v in over.items()) else " "
                label = "+" + " ".join(f"{SHORT.get(k, k)}{v}" for k, v in over.items())
                print(f"{name:22} {kind:13} {label:17} {r['recall']:6.3f} {r['ap']:6.3f} {r['f1']:6.3f} "
                      f"{r['rmse']:6.3f} {r['rmse_axis']:6.3f} {r['p95']:6.3f} {r['max']:6.3f} {r['dets']:7.1f} "
                      f"{r['recall_at']:6.3f} {r['rmse_at']:6.3f} {r['max_at']:6.3f} {mark}",
                      flush=True)


if __name__ == "__main__":
    main()
