"""Can the single pass learn what the 4-view mirror average knows? A self-distillation probe.

The 4-view TTA of hsmt4ft reads ~0.058 px where its single pass reads ~0.10, and the single
pass stalls at ~0.10 whatever is tried. Here the shipped hsmt4ft (student) trains on
streamed synthetic-easy samples whose position target is the frozen teacher's 4-view
average (``--alpha 1``; 0 = the ground truth as in normal training; between = a blend),
the confidence target stays the label. If the student gets well below 0.10 px on the
held-out validation split (scored against the truth), distillation is a route to a better
single pass at the same cost.

    python benchmarks/distill_probe.py --minutes 30 --alpha 1 --threads 2

Prints the validation rmse_axis (px, positives) of the EMA student every ``--every`` steps;
``--save DIR`` also keeps it as DIR/best.pt for ``markerbench export``. Needs the plugin's
train extra.

Result at batch 16 (session 8: ``--init checkpoints/hsmt4ft-bs16b/best.pt --alpha 1
--lr 5e-5 --ema 0.9999 --batch 16 --val-n 16000 --threads 1``, beside a plain
``markerbench train`` run from the same start at the same rate): the teacher's average read
0.0519 px, the student went 0.0876 -> 0.0886 px in 1.0 M samples (15 min, ~1,000/s: the
four teacher passes halve the rate), while the plain run was at 0.0882 after the same 15
minutes and 0.0873 after 2.9 M samples. Distilling towards the mirror average does not beat
the ground truth here (an exact target; the teacher's own 0.05 px error is added to it).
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
    ap.add_argument("--save", type=Path, default=None,
                    help="write the EMA student as DIR/best.pt (for `markerbench export hsmt4ft --work DIR`) at "
                         "every validation and at the end")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    init_ck = torch.load(args.init, map_location="cpu", weights_only=False)
    state = init_ck["model"]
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
                r = rmse_px(ema.module, val)
                print(f"  step {step:6d} ({step * args.batch / 1e6:.2f} M samples, {time.perf_counter() - t0:.0f} s): "
                      f"EMA student {r:.4f} px", flush=True)
                if args.save:
                    save(args, init_ck, ema.module, step, r, time.perf_counter() - t0)
            if frac >= 1.0:
                break
        epoch += 1
    r = rmse_px(ema.module, val)
    print(f"end: EMA student {r:.4f} px after {step * args.batch / 1e6:.2f} M samples", flush=True)
    if args.save:
        save(args, init_ck, ema.module, step, r, time.perf_counter() - t0)


def save(args: argparse.Namespace, init_ck: dict, student: torch.nn.Module, step: int, val_rmse: float,
         elapsed: float) -> None:
    """A checkpoint in the trainer's format, its config saying how this run differs from a normal one."""
    cfg = dict(init_ck["config"])
    cfg.update({"lr": args.lr, "batch_size": args.batch, "ema": args.ema, "seed": args.seed, "val_n": args.val_n,
                "threads": args.threads, "lr_decay_start": 0, "lr_final": args.lr / 100, "lr_peak": None,
                "work": str(args.save), "epochs": None, "patience": None})
    ck = {**init_ck, "config": cfg, "model": student.state_dict(), "epoch": None,
          "val": {"rmse_axis_px": val_rmse, "n": args.val_n},
          "samples_seen": step * args.batch, "elapsed_s": elapsed,
          "transfer": f"self-distilled (benchmarks/distill_probe.py, alpha {args.alpha}) from {args.init}: "
                      "position target = the frozen start's 4-view mirror average"}
    args.save.mkdir(parents=True, exist_ok=True)
    tmp = args.save / "best.pt.tmp"
    torch.save(ck, tmp)
    tmp.replace(args.save / "best.pt")


if __name__ == "__main__":
    main()
