"""Quick accuracy / separation / speed check of the OpenCV detectors (not part of the test suite).

Positives: the paper's easy distribution rendered with markerbench.datasets.synthetic.reference
(centre U(3.5, 19.5), sx, sy U(8, 30), r1, r2 U(0, pi), dark U(0, 90), bright = dark +
U(60, 165), background = dark + U(0, 60)), plus the notebook's uniform noise of amplitude
U(0, 0.01) x 255, rounded to uint8. Negatives: random 24x24 crops of the OpenCV sample
photos (grayscale) and 10 % constant images.

    .venv/bin/python plugins/markerbench-opencv/scripts/sanity_check.py [--n 500] [--seed 0]
        [--detectors harris,shi-tomasi] [--opt harris:block_size=4 ...]
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # markerbench_opencv, if not installed
sys.path.insert(1, os.path.join(HERE, "..", "..", ".."))  # markerbench, if not installed

from markerbench.datasets.synthetic.geometry import MarkerParams  # noqa: E402
from markerbench.datasets.synthetic.reference import render_reference  # noqa: E402

NEG_DIR = os.path.join(HERE, "..", "..", "..", "..", "shared", "datasets", "real", "opencv_samples_data", "negatives")
SIZE = 24
RADIUS = 4.0


def positives(n: int, rng: np.random.Generator, noise: float = 0.0, blur: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray]:
    dark = rng.uniform(0, 90, n)
    p = MarkerParams(
        x=rng.uniform(3.5, 19.5, n), y=rng.uniform(3.5, 19.5, n),
        sx=rng.uniform(8, 30, n), sy=rng.uniform(8, 30, n),
        r1=rng.uniform(0, np.pi, n), r2=rng.uniform(0, np.pi, n),
        dark=dark, bright=dark + rng.uniform(60, 165, n), background=dark + rng.uniform(0, 60, n),
    )
    img = render_reference(p, (SIZE, SIZE), ss=8)
    amp = rng.uniform(0, 0.01 * 255, (n, 1, 1))
    img = img + rng.uniform(-1, 1, img.shape) * amp
    if blur > 0:
        img = np.stack([cv2.GaussianBlur(im, (0, 0), blur) for im in img])
    if noise > 0:
        img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), np.stack([p.x, p.y], 1)


def negatives(n: int, rng: np.random.Generator) -> np.ndarray:
    photos = []
    for f in sorted(glob.glob(os.path.join(NEG_DIR, "*"))):
        im = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        if im is not None and min(im.shape) >= SIZE:
            photos.append(im)
    out = np.empty((n, SIZE, SIZE), np.uint8)
    for i in range(n):
        if rng.random() < 0.1:
            out[i] = rng.integers(0, 256)
        else:
            im = photos[rng.integers(len(photos))]
            y, x = rng.integers(0, im.shape[0] - SIZE + 1), rng.integers(0, im.shape[1] - SIZE + 1)
            out[i] = im[y : y + SIZE, x : x + SIZE]
    return out


def top(det):
    if len(det) == 0:
        return np.array([np.nan, np.nan]), -np.inf
    i = int(np.argmax(det.score))
    return det.xy[i], float(det.score[i])


def evaluate(detector, pos_imgs, truth, neg_imgs) -> dict:
    oracle = getattr(detector, "oracle", False)
    pxy, psc = [], []
    for im, t in zip(pos_imgs, truth):
        d = detector.detect_with_hint(im, np.round(t)) if oracle else detector.detect(im)
        xy, s = top(d)
        pxy.append(xy)
        psc.append(s)
    nsc = []
    for im in neg_imgs:
        d = detector.detect_with_hint(im, np.array([11.5, 11.5])) if oracle else detector.detect(im)
        nsc.append(top(d)[1])
    pxy, psc, nsc = np.array(pxy), np.array(psc), np.array(nsc)
    err = np.linalg.norm(pxy - truth, axis=1)
    near = np.nan_to_num(err, nan=np.inf) <= RADIUS
    rmse_axis = float(np.sqrt(np.mean((pxy[near] - truth[near]) ** 2))) if near.any() else float("nan")
    # best F1 over thresholds: a positive counts TP if detected >= t and near, FP if detected >= t but far
    thr = np.unique(np.concatenate([psc, nsc]))
    thr = thr[np.isfinite(thr)]
    best = (0.0, None, 0.0, float("nan"))
    npos = len(truth)
    for t in thr:
        acc_p = psc >= t
        tp = int(np.sum(acc_p & near))
        fp = int(np.sum(acc_p & ~near) + np.sum(nsc >= t))
        fn = npos - tp
        f1 = 2 * tp / max(1, 2 * tp + fp + fn)
        if f1 > best[0]:
            sel = acc_p & near
            r = float(np.sqrt(np.mean((pxy[sel] - truth[sel]) ** 2))) if sel.any() else float("nan")
            acc = (tp + int(np.sum(nsc < t))) / (npos + len(nsc))
            best = (f1, float(t), acc, r)
    return {"rmse_axis_near": rmse_axis, "frac_near": float(near.mean()), "best_f1": best[0],
            "threshold": best[1], "acc_at_best": best[2], "rmse_axis_at_best": best[3]}


def speed(detector, imgs, repeats: int = 3) -> float:
    oracle = getattr(detector, "oracle", False)
    hint = np.array([12.0, 12.0])
    call = (lambda im: detector.detect_with_hint(im, hint)) if oracle else detector.detect
    for im in imgs[:50]:
        call(im)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for im in imgs:
            call(im)
        rates.append(len(imgs) / (time.perf_counter() - t0))
    return float(np.median(rates))


def main() -> None:
    import markerbench_opencv as mo

    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--detectors", default="all")
    ap.add_argument("--opt", nargs="*", default=[], help="name:key=value")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--noise", type=float, default=0.0, help="extra Gaussian noise sigma on positives, grey levels")
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma on positives, px")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    pos_imgs, truth = positives(args.n, rng, args.noise, args.blur)
    neg_imgs = negatives(args.n, rng)
    classes = {c.name: c for c in mo.register_detectors()}
    names = list(classes) if args.detectors == "all" else args.detectors.split(",")
    opts: dict[str, dict] = {}
    for o in args.opt:
        name, kv = o.split(":", 1)
        k, v = kv.split("=", 1)
        opts.setdefault(name, {})[k] = v
    print(f"cv2 {cv2.__version__}, threads {cv2.getNumThreads()}, n={args.n}+{args.n}, seed={args.seed}")
    print(f"{'detector':22s} {'rmse_axis(<=4px)':>16s} {'near':>6s} {'bestF1':>7s} {'acc':>6s} "
          f"{'rmse@F1':>8s} {'threshold':>10s} {'patch/s':>9s}")
    for name in names:
        det = classes[name](**opts.get(name, {}))
        r = evaluate(det, pos_imgs, truth, neg_imgs)
        fps = float("nan") if args.no_speed else speed(det, np.concatenate([pos_imgs, neg_imgs]))
        print(f"{name:22s} {r['rmse_axis_near']:16.3f} {r['frac_near']:6.3f} {r['best_f1']:7.3f} "
              f"{r['acc_at_best']:6.3f} {r['rmse_axis_at_best']:8.3f} {r['threshold']:10.4g} {fps:9.0f}")


if __name__ == "__main__":
    main()
