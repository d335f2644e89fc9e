"""Training throughput and rounding of ``markerbench train --precision bf16`` against fp32.

Run from the repository root, on a quiet machine (needs the [train] extra):

    python plugins/markerbench-hsmt4ft/benchmarks/train_precision.py [--models hsmt4ft-wider,hsmt4ft]
        [--threads 1] [--batch-size 32] [--repeats 7] [--checkpoint PATH]

For each model, in one process: Adam steps per second of the trainer's own forward
(``ConvStack.logits_map`` in train mode), loss and backward on random 24x24 batches, fp32
and bf16 interleaved round by round (median of ``--repeats`` rounds; read the ratio, not the
rates, on a shared machine). With ``--checkpoint`` (a best.pt of the first model) it also
prints how far the bf16 training forward moves the decoded positions from the fp32 one on
8,000 synthetic-easy tune samples, i.e. the rounding the bf16 gradients see.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from markerbench_hsmt4ft.training.models import build
from markerbench_hsmt4ft.training.precision import cpu_has_bf16, set_precision
from markerbench_hsmt4ft.training.checkpoints import read_checkpoint


def steps_per_s(model: torch.nn.Module, batch: int, steps: int) -> float:
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    x, t = torch.rand(batch, 1, 24, 24), torch.rand(batch, 3)
    model.train()
    t0 = time.perf_counter()
    for _ in range(steps):
        loss = ((torch.sigmoid(model.logits(x)) - t) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - t0)


def rounding(name: str, checkpoint: str) -> None:
    from markerbench_hsmt4ft.training.data import dataset
    from markerbench_hsmt4ft.training.export import restore

    ck = read_checkpoint(checkpoint)
    model = restore(name, ck)
    xs, pts = [], []
    for chunk in dataset("synthetic-easy").iter_chunks("tune", 8000):
        for img, p in zip(chunk.images, chunk.points):
            if len(p):
                xs.append(img)
                pts.append(p[0])
    x = torch.tensor(np.array(xs), dtype=torch.float32)[:, None] / 255
    truth = np.array(pts)
    with torch.no_grad():
        fp32 = model.eval()(x)[:, :2].numpy() * 24 - 0.5
        set_precision(model, "bf16")
        bf16 = model.train()(x)[:, :2].numpy() * 24 - 0.5  # train mode: the bf16 forward
    moved = np.sqrt(((bf16 - fp32) ** 2).mean())
    print(f"{name} ({checkpoint}), {len(x)} tune positives: rmse_axis fp32 "
          f"{np.sqrt(((fp32 - truth) ** 2).mean()):.4f} px, bf16 forward "
          f"{np.sqrt(((bf16 - truth) ** 2).mean()):.4f} px; bf16 moves positions {moved:.4f} px rms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="hsmt4ft-wider,hsmt4ft")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=40, help="Adam steps per timed round")
    ap.add_argument("--checkpoint", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch {args.batch_size}; "
          f"CPU bf16 units: {'yes' if cpu_has_bf16() else 'no (emulated)'}")
    for name in args.models.split(","):
        torch.manual_seed(0)
        nets = {p: set_precision(build(name), p) for p in ("fp32", "bf16")}
        for net in nets.values():
            steps_per_s(net, args.batch_size, 3)  # warm-up: oneDNN picks its kernels
        rates: dict[str, list[float]] = {p: [] for p in nets}
        for _ in range(args.repeats):
            for p, net in nets.items():
                rates[p].append(steps_per_s(net, args.batch_size, args.steps) * args.batch_size)
        ratios = [b / f for b, f in zip(rates["bf16"], rates["fp32"])]
        print(f"{name}: fp32 {statistics.median(rates['fp32']):,.0f} samples/s, bf16 "
              f"{statistics.median(rates['bf16']):,.0f} samples/s; bf16 / fp32 = {statistics.median(ratios):.2f} "
              f"(median of {args.repeats} paired rounds, range {min(ratios):.2f}-{max(ratios):.2f})")
    if args.checkpoint:
        rounding(args.models.split(",")[0], args.checkpoint)


if __name__ == "__main__":
    main()
