"""``markerbench train MODEL`` and ``markerbench export MODEL`` (the ``register_commands`` hook).

torch is imported inside the handlers only; without it they print one line saying how
to install the training extra and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .catalog import SPECS
from .training.curricula import NAMED, check_curriculum_text

NEEDS_EXTRA = "install the training extra: pip install -e 'plugins/markerbench-hsmt4ft[train]'"
EXIT_USAGE = 2


def _have_training_deps() -> bool:
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("torch", "kornia", "onnx"))


def _curriculum_arg(text: str) -> str:
    """argparse type of ``--curriculum``: an unknown form is a usage error naming the accepted ones."""
    try:
        return check_curriculum_text(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_commands(subparsers: Any) -> None:
    models = ", ".join(SPECS)
    t = subparsers.add_parser(
        "train", help="train an HSMT4FT-family CNN (needs the hsmt4ft plugin's train extra)",
        description=f"Train one of: {models}. Resumable: checkpoints go to --work; rerun with --resume.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  markerbench train hsmt4ft --epochs 100 --threads 2\n"
               "  markerbench train hsmt4ft-wider --precision bf16 --curriculum flight-test --time-limit-minutes 60\n"
               "  markerbench train hsmt4ft --resume")
    t.add_argument("model", choices=list(SPECS), metavar="MODEL", help=f"one of: {models}")
    t.add_argument("--dataset", default=None, help="training dataset (default: the model's; synthetic-easy, "
                                                   "synthetic-bayer for mixed-centroid-bayer)")
    t.add_argument("--dataset-seed", type=int, default=None, help="dataset seed (default: the standard seed)")
    t.add_argument("--epochs", type=int, default=100, help="maximum epochs (default 100)")
    t.add_argument("--samples-per-epoch", type=int, default=64000,
                   help="fresh train samples per epoch, half positives (default 64,000)")
    t.add_argument("--batch-size", type=int, default=None,
                   help="mini-batch size (default 32, the authors'; on --resume the checkpoint's)")
    t.add_argument("--val-n", type=int, default=None,
                   help="validation samples: the first N of the tune split (default 16,000; on --resume the checkpoint's)")
    t.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (1e-3, the paper's)")
    t.add_argument("--lr-decay-start", type=int, default=None, metavar="EPOCH",
                   help="cosine-decay the learning rate from this epoch to --lr-final at --epochs (may be set on --resume)")
    t.add_argument("--lr-final", type=float, default=1e-5, help="learning rate at the last epoch of the decay (1e-5)")
    t.add_argument("--lr-peak", type=float, default=None,
                   help="learning rate where the decay starts (default --lr): a warm restart when resuming")
    t.add_argument("--ema", type=float, default=None, metavar="DECAY",
                   help="validate and save an exponential moving average of the weights (decay per step, e.g. 0.999)")
    t.add_argument("--grow", default=None, metavar="LAYER:EPOCH,...",
                   help="layer-by-layer insertion (paper Sec. III-D): hold each named convolution (index among the "
                        "model's convs, from 0) as an identity until EPOCH, then insert it, e.g. 2:10,3:20")
    t.add_argument("--grow-var", type=float, default=1.0,
                   help="noise of an inserted layer, as a multiple of 1/fan_in (1: the activations' variance "
                        "doubles, the paper's 'typically two-fold')")
    t.add_argument("--mix", default=None, metavar="DATASET",
                   help="a second patch dataset: half of every epoch and of the validation set come from it")
    t.add_argument("--mirror", action="store_true",
                   help="mirror training images left-right / top-bottom at random (targets mapped)")
    t.add_argument("--equivariant", default=None, choices=["d2"],
                   help="train the stack mirror-equivariant (d2: left-right, top-bottom, 180 deg; weight-tied "
                        "group convolutions); the export is the same plain network")
    t.add_argument("--precision", default="fp32", choices=["fp32", "bf16"],
                   help="bf16: the early convolutions' training forward in bfloat16 (several times faster on "
                        "CPUs with AMX / AVX-512 BF16); weights, validation and export stay fp32")
    t.add_argument("--patience", type=int, default=10, help="early-stopping patience in epochs (10)")
    t.add_argument("--seed", type=int, default=0, help="initialisation, shuffling and augmentation seed (0)")
    t.add_argument("--threads", type=int, default=1, help="torch threads (default 1: the machine is shared)")
    t.add_argument("--work", default=None, help="work folder (default .markerbench-cache/train/MODEL/)")
    t.add_argument("--resume", action="store_true", help="continue the checkpoint in --work exactly")
    t.add_argument("--fresh", action="store_true", help="start over even if --work holds a checkpoint")
    t.add_argument("--init-from", default=None, metavar="MODEL_OR_CKPT",
                   help="transfer weights from a trained (position-only) net: a model name or a .pt file")
    t.add_argument("--curriculum", default="auto", type=_curriculum_arg,
                   help="augmentation schedule: none, auto (none on synthetic-easy, else 5,10,15), E1,E2,E3 = "
                        "epochs at which blur, noise, bloom start, or a named curriculum: "
                        + "; ".join(f"{c.describe()}. Each stage's strength ramps linearly from its first epoch "
                                    "to full; the name and stages go into the checkpoint and the exported manifest"
                                    for c in NAMED.values()).replace("%", "%%"))  # argparse formats help with %
    t.add_argument("--checkpoint-minutes", type=float, default=5.0, help="checkpoint inside an epoch this often (5)")
    t.add_argument("--time-limit-minutes", type=float, default=None,
                   help="stop cleanly (checkpoint, resumable) after this much wall time")
    t.add_argument("--heatmap-weight", type=float, default=0.1, help="weight of the heatmap loss (hsmt4ft-heatmap)")
    t.add_argument("--position-loss-scale", type=float, default=None, metavar="PX",
                   help="Charbonnier position loss with this scale in px instead of Eq. 3's squared error: "
                        "squared below the scale, linear above it (default: the paper's squared error)")
    t.add_argument("--position-loss-on", choices=("all", "augmented"), default="all",
                   help="the samples --position-loss-scale covers: all (default), or only a named curriculum's "
                        "augmented ones, the clean share keeping the squared error")
    t.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    t.set_defaults(handler=cmd_train)

    e = subparsers.add_parser(
        "export", help="export a trained HSMT4FT-family CNN to ONNX (+ fp16/int8), verify, evaluate, write manifest",
        description="Writes markerbench_hsmt4ft/models/MODEL.onnx and MODEL.json (and -fp16 / -int8 variants).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  markerbench export hsmt4ft\n"
               "  markerbench export hsmt4ft-wider --fp16 --int8 --threads 2\n"
               "  markerbench export mixed-centroid --frame")
    e.add_argument("model", choices=list(SPECS), metavar="MODEL", help=f"one of: {models}")
    e.add_argument("--work", default=None, help="the training work folder (default .markerbench-cache/train/MODEL/)")
    e.add_argument("--models-dir", default=None, help="where to write the .onnx/.json (default: the plugin's models/)")
    e.add_argument("--fp16", action="store_true", help="also write MODEL-fp16.onnx (fp16 weights, fp32 I/O)")
    e.add_argument("--int8", action="store_true", help="also write MODEL-int8.onnx (static QDQ, calibrated on tune)")
    e.add_argument("--calib-n", type=int, default=2000, help="tune samples for int8 calibration (2000)")
    e.add_argument("--no-eval", dest="evaluate", action="store_false", help="skip the test-split evaluation")
    e.add_argument("--eval-n", type=int, default=32000, help="test samples for the manifest's metrics (32,000)")
    e.add_argument("--tune-n", type=int, default=4000, help="tune samples for the threshold (4000)")
    e.add_argument("--eval-dataset", default=None, help="evaluation dataset (default: the training dataset)")
    e.add_argument("--baseline", default="corner-subpix", help="detector timed in the same run (corner-subpix)")
    e.add_argument("--threads", type=int, default=None, help="ONNX Runtime / OpenCV threads for the evaluation")
    e.add_argument("--frame", action="store_true",
                   help="write the whole-frame network instead (paper Fig. 7): for mixed-centroid, "
                        "models/mixed-centroid-frame.onnx + .json from --work's best.pt; hsmt4ft and hsmt4ft-s2 need "
                        "none (their ONNX has dynamic H, W)")
    e.add_argument("--frame-stride", type=int, default=2, metavar="S",
                   help="--frame: the window stride of the whole-frame map in px (default 2)")
    e.set_defaults(handler=cmd_export)


def cmd_train(args: argparse.Namespace) -> int:
    if not _have_training_deps():
        print(f"markerbench train: {NEEDS_EXTRA}", file=sys.stderr)
        return EXIT_USAGE
    from .training.train import TrainConfig, train

    try:
        cfg = TrainConfig(model=args.model, dataset=args.dataset, dataset_seed=args.dataset_seed, epochs=args.epochs,
                          samples_per_epoch=args.samples_per_epoch, batch_size=args.batch_size, val_n=args.val_n,
                          lr=args.lr, patience=args.patience, seed=args.seed, threads=args.threads, work=args.work,
                          resume=args.resume, fresh=args.fresh, init_from=args.init_from, curriculum=args.curriculum,
                          checkpoint_minutes=args.checkpoint_minutes, time_limit_minutes=args.time_limit_minutes,
                          heatmap_weight=args.heatmap_weight, position_loss_scale=args.position_loss_scale,
                          position_loss_on=args.position_loss_on,
                          progress=args.progress,
                          lr_decay_start=args.lr_decay_start, lr_final=args.lr_final,
                          lr_peak=args.lr_peak, ema=args.ema, grow=args.grow, grow_var=args.grow_var,
                          mix=args.mix, mirror=args.mirror, equivariant=args.equivariant,
                          precision=args.precision)
        train(cfg)
    except (FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"markerbench train: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    if not _have_training_deps():
        print(f"markerbench export: {NEEDS_EXTRA}", file=sys.stderr)
        return EXIT_USAGE
    if getattr(args, "frame", False):
        return _export_frame(args)
    from .training.export import export

    try:
        manifests = export(args.model, work=args.work, models_dir=args.models_dir, fp16=args.fp16, int8=args.int8,
                           evaluate=args.evaluate, eval_n=args.eval_n, tune_n=args.tune_n, threads=args.threads,
                           baseline=args.baseline or None, calib_n=args.calib_n, eval_dataset=args.eval_dataset)
    except FileNotFoundError as exc:
        print(f"markerbench export: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    failed = [n for n, m in manifests.items() if (m.get("test_metrics") or {}).get("status") == "failed"]
    return 1 if failed else 0


def _export_frame(args: argparse.Namespace) -> int:
    from .catalog import FRAME_SPECS
    from .training.export import FRAME_EXPORTS, export_frame

    if args.model not in FRAME_EXPORTS:
        served = [s.name for s in FRAME_SPECS.values() if s.model == args.model]
        if served:
            print(f"markerbench export: {', '.join(served)} serves models/{args.model}.onnx directly (dynamic H, W); "
                  f"nothing to export: `markerbench export {args.model}` writes that file")
            return 0
        print(f"markerbench export: error: no whole-frame network for {args.model} "
              f"(have: {', '.join(FRAME_EXPORTS)})", file=sys.stderr)
        return EXIT_USAGE
    try:
        export_frame(args.model, work=args.work, models_dir=args.models_dir, stride=args.frame_stride,
                     threads=args.threads)
    except (FileNotFoundError, ValueError) as exc:
        print(f"markerbench export: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return 0
