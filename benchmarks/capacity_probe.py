"""Is the single-pass HSMT4FT limited by its capacity or by its training? A memorisation probe.

The streamed training never shows a sample twice, and train loss stays at or above
validation loss, so the stalled ~0.10 px could be either. Here the network trains, from
the given weights, on a FIXED set of the first ``N`` train samples for many epochs. If it
cannot push even that set's error well below the streamed plateau, the function class
(at this width, with Adam) is the limit; if it can while the held-out error stays put,
the plateau is about what generalises, and more data or epochs on the same net will not
move it much either.

    python benchmarks/capacity_probe.py --sizes 2000,16000 --epochs 40

Prints, per set size, the fixed set's rmse_axis (px, positives) and the validation
split's (first --val-n tune samples), every few epochs. Needs the plugin's train extra.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import torch

from markerbench_hsmt4ft.training import data as D
from markerbench_hsmt4ft.training.loss import eq3_loss
from markerbench_hsmt4ft.training.models import build

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_INIT = ROOT / "plugins/markerbench-hsmt4ft/checkpoints/hsmt4ft-ema/best.pt"


def fixed_set(ds, n: int) -> D.Batch:
    parts = [D.chunk_tensors(c) for c in ds.iter_chunks("train", n, 4096)]
    return D.Batch(*(torch.cat([getattr(p, f) for p in parts]) for f in ("x", "xy", "p", "xy_px")))


@torch.no_grad()
def rmse_px(model: torch.nn.Module, b: D.Batch) -> float:
    was = model.training
    model.eval()  # batch-normalised nets: the running statistics, as exported
    try:
        return _rmse_px(model, b)
    finally:
        model.train(was)


def _rmse_px(model: torch.nn.Module, b: D.Batch) -> float:
    sq, npos = 0.0, 0
    for s in range(0, len(b.x), 4096):
        _, parts = eq3_loss(model.logits(b.x[s : s + 4096]), b.xy[s : s + 4096], b.p[s : s + 4096], 24 * 24)
        sq += float(parts["sq_err_px"])
        npos += int(parts["n_pos"])
    return math.sqrt(sq / max(npos, 1) / 2.0)


def probe(model_name: str, init: Path | None, n: int, epochs: int, lr: float, batch: int, every: int,
          val: D.Batch, ds, seed: int, bn: bool = False) -> None:
    torch.manual_seed(seed)
    model = build(model_name)
    if init is not None:
        model.load_state_dict(torch.load(init, map_location="cpu", weights_only=False)["model"])
    train = fixed_set(ds, n)
    if bn:
        from markerbench_hsmt4ft.training.reparam import BNConvStack

        model = BNConvStack(model)
        model.calibrate(train.x[:4096])
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr / 100)
    t0 = time.perf_counter()
    print(f"N={n:,} ({int((train.p > 0).sum()):,} positives), {sum(p.numel() for p in model.parameters()):,} "
          f"parameters; start: fixed {rmse_px(model, train):.4f} px, validation {rmse_px(model, val):.4f} px",
          flush=True)
    g = torch.Generator().manual_seed(seed)
    for ep in range(1, epochs + 1):
        order = torch.randperm(len(train.x), generator=g)
        for s in range(0, len(order), batch):
            idx = order[s : s + batch]
            loss, _ = eq3_loss(model.logits(train.x[idx]), train.xy[idx], train.p[idx], 24 * 24)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        sched.step()
        if ep % every == 0 or ep == epochs:
            print(f"  epoch {ep:3d}: fixed {rmse_px(model, train):.4f} px, validation {rmse_px(model, val):.4f} px "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="hsmt4ft")
    ap.add_argument("--init", type=Path, default=DEFAULT_INIT,
                    help="starting weights (a training checkpoint; default: the shipped hsmt4ft's); 'none' = fresh")
    ap.add_argument("--sizes", default="2000,16000", help="fixed training-set sizes (samples, half positives)")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--lr", type=float, default=3e-4, help="Adam, cosine-decayed to lr/100")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--every", type=int, default=5, help="print every this many epochs")
    ap.add_argument("--val-n", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--bn", action="store_true", help="train with BatchNorm after each hidden conv (foldable)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    init = None if str(args.init) == "none" else args.init
    ds = D.dataset("synthetic-easy")
    val = D.validation_set(ds, args.val_n)
    for n in (int(s) for s in args.sizes.split(",")):
        probe(args.model, init, n, args.epochs, args.lr, args.batch, args.every, val, ds, args.seed, args.bn)


if __name__ == "__main__":
    main()
