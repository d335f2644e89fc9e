"""Compare option settings of the chess-corners detectors on a patch dataset's TUNE split.

The defaults of this plugin (padding, pad mode) were chosen with this script, on the tune
split only: the test split stays untouched for ``markerbench run``. Prints, per setting,
the best F1 over score thresholds (top candidate per patch, a hit within 4 px, the
runner's rule), the per-axis RMSE of the hits at that threshold and the share of
positives with any candidate within 4 px.

    python scripts/tune_split_probe.py --n 2000 chess-corners-saddle-point pad=0 pad=-1 pad_mode=reflect
"""

from __future__ import annotations

import argparse

import numpy as np

import markerbench

RADIUS_PX = 4.0


def top_candidates(det: markerbench.Detector, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, 2) top-candidate xy (NaN: none) and (B,) its score (-inf: none)."""
    xy, score = np.full((len(images), 2), np.nan), np.full(len(images), -np.inf)
    for i, d in enumerate(det.detect_batch(images)):
        if len(d):
            k = int(np.argmax(d.score))
            xy[i], score[i] = d.xy[k], d.score[k]
    return xy, score


def summarise(xy: np.ndarray, score: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Best F1 over thresholds, RMSE per axis of the hits there, and the positives' hit rate."""
    has_gt = ~np.isnan(truth[:, 0])
    err = np.hypot(*(xy - truth).T)
    hit = has_gt & (err <= RADIUS_PX)  # NaN compares False
    order = np.argsort(-score, kind="stable")
    tp, fp = np.cumsum(hit[order]), np.cumsum(~hit[order] & np.isfinite(score[order]))
    f1 = 2 * tp / (tp + fp + has_gt.sum())
    k = int(np.argmax(f1))
    kept = np.zeros(len(score), bool)
    kept[order[: k + 1]] = True
    e = err[kept & hit]
    return {"f1": float(f1[k]), "rmse_axis": float(np.sqrt(np.mean(e**2) / 2)) if e.size else float("nan"),
            "found": float(hit.sum() / has_gt.sum())}


def parse(setting: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in setting.split(",")) if setting else {}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("detector")
    ap.add_argument("settings", nargs="*", help="KEY=VALUE[,KEY=VALUE] per setting; none = the defaults")
    ap.add_argument("--dataset", default="synthetic-easy")
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    chunk = next(markerbench.get_dataset(args.dataset).iter_chunks("tune", args.n, args.n))
    truth = np.array([p[0] if len(p) else (np.nan, np.nan) for p in chunk.points])
    for setting in args.settings or [""]:
        det = markerbench.get_detector(args.detector, **parse(setting))
        res = summarise(*top_candidates(det, chunk.images), truth)
        print(f"{args.detector} {setting or 'defaults'}: F1 {res['f1']:.4f}  rmse_axis {res['rmse_axis']:.4f} px  "
              f"found {res['found']:.3f}")


if __name__ == "__main__":
    main()
