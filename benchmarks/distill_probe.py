"""Can the single pass learn what the 4-view mirror average knows? A self-distillation probe.

The 4-view TTA of hsmt4ft reads ~0.058 px where its single pass reads ~0.10, and the single
pass stalls at ~0.10 whatever is tried. Here the shipped hsmt4ft (student) trains on
streamed synthetic-easy samples whose position target is the frozen teacher's 4-view
average (``--alpha 1``; 0 = the ground truth as in normal training; between = a blend),
the confidence target stays the label. If the student gets well below 0.10 px on the
held-out validation split (scored against the truth), distillation is a route to a better
single pass at the same cost.

    python benchmarks/distill_probe.py --minutes 30 --alpha 1 --threads 2

Prints the validation rmse_axis (px, positives) of the EMA student every ``--every`` steps.
Needs the plugin's train extra.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from capacity_probe import DEFAULT_INIT, rmse_px  # noqa: E402

from markerbench_hsmt4ft.training import data as D  # noqa: E402
from markerbench_hsmt4ft.training.loss import eq3_loss  # noqa: E402
from markerbench_hsmt4ft.training.models import build  # noqa: E402
from markerbench_hsmt4ft.training.train import ema_avg_fn  # noqa: E402


@torch.no_grad()
def mirror_average(model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """The 4-view average of the (x, y) outputs, in normalised patch units."""
    total = torch.zeros(len(x), 2)
    for dims in ((), (-1,), (-2,), (-1, -2)):
        out = model(x.flip(dims) if dims else x)[:, :2].clone()
        if -1 in dims:
            out[:, 0] = 1 - out[:, 0]
        if -2 in dims:
            out[:, 1] = 1 - out[:, 1]
        total += out
    return total / 4


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--init", type=Path, default=DEFAULT_INIT, help="teacher and starting student weights")
    ap.add_argument("--alpha", type=float, default=1.0, help="weight of the teacher in the position target")
    ap.add_argument("--minutes", type=float, default=30.0, help="training time (the cosine spans it)")
    ap.add_argument("--lr", type=float, default=2e-4, help="Adam, cosine-decayed over --minutes to lr/100")
    ap.add_argument("--ema", type=float, default=0.999)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--every", type=int, default=1000, help="validate every this many steps")
    ap.add_argument("--val-n", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    state = torch.load(args.init, map_location="cpu", weights_only=False)["model"]
    teacher, student = build("hsmt4ft"), build("hsmt4ft")
    teacher.load_state_dict(state)
    student.load_state_dict(state)
    teacher.eval()
    from torch.optim.swa_utils import AveragedModel

    ema = AveragedModel(student, avg_fn=ema_avg_fn(args.ema))
    opt = torch.optim.Adam(student.parameters(), lr=args.lr)
    ds = D.dataset("synthetic-easy")
    val = D.validation_set(ds, args.val_n)
    print(f"alpha {args.alpha}: start: student {rmse_px(student, val):.4f} px, teacher's 4-view average "
          f"{math.sqrt(float(((mirror_average(teacher, val.x) - val.xy)[val.p > 0.5] * 24).pow(2).mean())):.4f} px "
          "(validation, positives)", flush=True)
    t0, step, epoch = time.perf_counter(), 0, 1000  # epochs beyond the shipped runs': unseen samples
    budget = args.minutes * 60
    while time.perf_counter() - t0 < budget:
        for b in D.TrainStream(ds, epoch, 64000, args.batch, args.seed, False).iterate(0):
            frac = min(1.0, (time.perf_counter() - t0) / budget)
            for g in opt.param_groups:
                g["lr"] = args.lr / 100 + 0.5 * (args.lr - args.lr / 100) * (1 + math.cos(math.pi * frac))
            target = b.xy if args.alpha == 0 else args.alpha * mirror_average(teacher, b.x) + (1 - args.alpha) * b.xy
            loss, _ = eq3_loss(student.logits(b.x), target, b.p, 24 * 24)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            ema.update_parameters(student)
            step += 1
            if step % args.every == 0:
                print(f"  step {step:6d} ({step * args.batch / 1e6:.2f} M samples, {time.perf_counter() - t0:.0f} s): "
                      f"EMA student {rmse_px(ema.module, val):.4f} px", flush=True)
            if frac >= 1.0:
                break
        epoch += 1
    print(f"end: EMA student {rmse_px(ema.module, val):.4f} px after {step * args.batch / 1e6:.2f} M samples", flush=True)


if __name__ == "__main__":
    main()
