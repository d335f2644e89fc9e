"""Where a patch detector's position error comes from: bias, sub-pixel phase, mirror views.

Reproduce from the repository root:

    .venv/bin/python benchmarks/patch_error_structure.py [--detectors hsmt4ft,corner-subpix] \
        [--dataset synthetic-easy] [--split tune] [--n 8000] [--threads 1]

For each detector, over the positives of the first ``--n`` samples of ``--split`` (tune by
default: the test split stays the benchmark's), using its top detection within 4 px:
- the mean error per axis (a global bias) and the RMSE with it removed;
- the mean and RMS error per axis in 8 bins of the true centre's sub-pixel phase
  (x − round(x); 0 = on a pixel centre): pixel locking shows as a phase-dependent mean;
- the RMSE in quartiles of the true centre's distance from the patch centre (markers near
  the border are partly outside the patch) and the share of the squared error carried by
  the worst 1 % and 5 % of samples (a heavy tail dominates an RMSE);
- for patch models, the correlation of the x (y) error of the plain view with the error
  of the left-right (top-bottom) mirrored view mapped back: near 0 means the
  errors of mirror views are independent, so averaging views (TTA) cancels them.
"""

from __future__ import annotations

import argparse

import numpy as np

from markerbench.plugins import get_registry

RADIUS = 4.0


def _top_errors(det, images: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N, 2) error of the top detection; NaN where there is none within RADIUS."""
    out = np.full((len(images), 2), np.nan)
    for i, d in enumerate(det.detect_batch(images)):
        if len(d):
            e = d.top().xy[0] - truth[i]
            if np.hypot(*e) <= RADIUS:
                out[i] = e
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--detectors", default="hsmt4ft,corner-subpix")
    ap.add_argument("--dataset", default="synthetic-easy")
    ap.add_argument("--split", default="tune")
    ap.add_argument("--n", type=int, default=8000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    reg = get_registry()
    ds = reg.build_dataset(args.dataset)
    chunks = list(ds.iter_chunks(args.split, args.n, 2000))
    keep = [np.array([len(p) > 0 for p in c.points]) for c in chunks]
    images = np.concatenate([c.images[k] for c, k in zip(chunks, keep)])
    truth = np.array([p[0] for c in chunks for p in c.points if len(p)])
    w = images.shape[-1]
    print(f"{args.dataset} {args.split}: {len(images)} positives of {args.n} samples")
    for name in args.detectors.split(","):
        det = reg.build_detector(name)
        det.set_threads(args.threads)
        err = _top_errors(det, images, truth)
        ok = ~np.isnan(err[:, 0])
        e, t = err[ok], truth[ok]
        mean = e.mean(axis=0)
        print(f"\n{name}: {ok.sum()} matched; rmse_axis {np.sqrt((e ** 2).mean()):.4f} px; mean error "
              f"({mean[0]:+.4f}, {mean[1]:+.4f}) px; rmse_axis without it {np.sqrt(((e - mean) ** 2).mean()):.4f}")
        bins = np.linspace(-0.5, 0.5, 9)
        for ax, label in ((0, "x"), (1, "y")):
            phase = t[:, ax] - np.round(t[:, ax])
            idx = np.clip(np.digitize(phase, bins) - 1, 0, 7)
            cells = [f"{(bins[k] + bins[k + 1]) / 2:+.2f}: {e[idx == k, ax].mean():+.3f}/{np.sqrt((e[idx == k, ax] ** 2).mean()):.3f}"
                     for k in range(8) if (idx == k).any()]
            print(f"  {label} by sub-pixel phase (mean/RMS px): " + "  ".join(cells))
        centre = (np.array(images.shape[-2:][::-1]) - 1) / 2.0
        off = np.hypot(*(t - centre).T)
        edges = np.quantile(off, [0.25, 0.5, 0.75])
        q = np.digitize(off, edges)
        cells = [f"{lo:.1f}-{hi:.1f} px: {np.sqrt((e[q == k] ** 2).mean()):.4f}"
                 for k, (lo, hi) in enumerate(zip([off.min(), *edges], [*edges, off.max()]))]
        print("  rmse_axis by distance of the centre from the patch centre (quartiles): " + "  ".join(cells))
        se = np.sort((e ** 2).sum(axis=1))[::-1]
        share = np.cumsum(se) / se.sum()
        print(f"  the worst 1 % / 5 % of samples carry {share[max(0, len(se) // 100 - 1)]:.0%} / "
              f"{share[max(0, len(se) // 20 - 1)]:.0%} of the squared error")
        if getattr(det, "modes", None) == frozenset({"patch"}) and images.shape[-1] == images.shape[-2]:
            for ax, label, flip in ((0, "x", images[:, :, ::-1]), (1, "y", images[:, ::-1, :])):
                mirrored_truth = truth.copy()
                mirrored_truth[:, ax] = (w - 1) - truth[:, ax]
                em = _top_errors(det, np.ascontiguousarray(flip), mirrored_truth)
                both = ok & ~np.isnan(em[:, ax])
                r = np.corrcoef(err[both, ax], -em[both, ax])[0, 1]
                print(f"  {label}: correlation of the plain view's error with the mirrored view's (mapped back): {r:+.3f}")


if __name__ == "__main__":
    main()
