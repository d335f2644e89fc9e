"""``markerbench train MODEL``: Eq. 3, Adam, early stopping on a held-out split, resumable.

Work folder (default ``.markerbench-cache/train/MODEL/``):
    last.pt       checkpoint (model, optimiser, epoch, step in epoch, early-stopping
                  state, loss log, elapsed time); written every epoch, every
                  ``--checkpoint-minutes`` inside an epoch, and on SIGTERM / SIGINT
    best.pt       the weights with the lowest validation loss (what export uses)
    loss_log.csv  one row per epoch: train and validation loss, validation RMSE, ...
    loss.png      train and validation loss per epoch (as the paper's Fig. 8)
    summary.json  written when the run ends (early stop or last epoch)

``--resume`` continues exactly where the checkpoint left off (same batches, same
augmentations: data and augmentation randomness are functions of (seed, epoch, step)).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from ..catalog import PATCH, SPECS, ModelSpec
from . import data as D
from .augment import Augmenter, parse_curriculum, random_mirrors
from .flight import FlightTestAugmenter, NamedCurriculum
from .loss import eq3_loss, heatmap_loss
from .grow import convs_of, identity_, insert_, parse_grow, set_held
from .precision import cpu_has_bf16, set_precision
from .models import LINEAR_XY, HeatmapNet, build, macs, transfer
from .checkpoints import read_checkpoint

DEFAULT_WORK = Path(".markerbench-cache") / "train"
# Settings a resumed run must share with the checkpoint (the rest may change, e.g. epochs).
FIXED_ON_RESUME = ("model", "dataset", "dataset_seed", "samples_per_epoch", "batch_size", "seed", "lr",
                   "curriculum", "heatmap_weight", "position_loss_scale", "position_loss_on", "val_n", "grow", "grow_var", "mix", "mirror", "equivariant")

# Mini-batch size when none is given: 32, the authors' notebook's for SimpleConv. On a CPU
# it costs about what 256 does per sample (forward + backward, 1 thread: 4,040 vs 4,426
# samples/s) and takes 8x the Adam steps, which is what these small nets were short of
# (README, "Batch size"). A resumed run keeps its checkpoint's; runs before this default
# existed used 256.
DEFAULT_BATCH_SIZE = 32
LEGACY_BATCH_SIZE = 256
# Validation samples when none are given. The first 4,000 of the tune split read about 5 %
# low: the same hsmt4ft weights score 0.0880 px on them, 0.0922 on the first 16,000 (and
# 0.0923 on 32,000 test samples), so a 4,000-sample validation flattered every figure. A resumed
# run keeps its checkpoint's; runs before this default existed used 4,000.
DEFAULT_VAL_N = 16000
LEGACY_VAL_N = 4000


@dataclass
class TrainConfig:
    model: str
    dataset: str | None = None
    dataset_seed: int | None = None
    epochs: int = 100
    samples_per_epoch: int = 64000
    batch_size: int | None = None  # None: the checkpoint's on --resume, else DEFAULT_BATCH_SIZE
    val_n: int | None = None  # None: the checkpoint's on --resume, else DEFAULT_VAL_N
    lr: float = 1e-3
    patience: int = 10
    seed: int = 0
    threads: int = 1
    work: str | None = None
    resume: bool = False
    fresh: bool = False
    init_from: str | None = None
    curriculum: str = "auto"
    checkpoint_minutes: float = 5.0
    time_limit_minutes: float | None = None
    heatmap_weight: float = 0.1
    # Charbonnier scale of the position term in px (loss.py); None = the paper's squared error.
    position_loss_scale: float | None = None
    # Which samples that Charbonnier covers: "all", or "augmented" (a named curriculum's samples
    # outside its clean share; the clean ones keep Eq. 3's squared error).
    position_loss_on: str = "all"
    # Cosine decay of the learning rate from ``lr`` at epoch ``lr_decay_start`` down to
    # ``lr_final`` at ``epochs``; may be switched on when resuming a run (a constant 1e-3,
    # the paper's, leaves the validation RMSE bouncing by +-30 % from epoch to epoch).
    lr_decay_start: int | None = None
    lr_final: float = 1e-5
    # The decay's starting rate (default ``lr``): a second, lower cycle on resume
    # (a warm restart after the first decay has converged).
    lr_peak: float | None = None
    # Exponential moving average of the weights (decay per step, e.g. 0.999): validation,
    # early stopping and best.pt use the averaged weights, which bounce far less than the
    # raw ones; may be switched on when resuming (the average starts from the current weights).
    ema: float | None = None
    # Layer-by-layer insertion (paper Sec. III-D, ``grow.py``): "LAYER:EPOCH,..." holds each
    # named convolution as a frozen identity until its epoch, then inserts it with the
    # paper's initialisation (identity centre taps + N(0, grow_var / fan_in) noise).
    grow: str | None = None
    grow_var: float = 1.0
    # A second patch dataset: half of every epoch (and of the validation set) comes from it,
    # so a model learns a harder domain without forgetting the main one.
    mix: str | None = None
    # Random left-right / top-bottom mirrors of the training images (targets mapped).
    mirror: bool = False
    # "d2": train the stack in its mirror-equivariant weight-tied form (``equivariant.py``);
    # export writes the same plain architecture.
    equivariant: str | None = None
    # "bf16": the early convolutions' training forward in bfloat16 (``precision.py``); may
    # change on resume (e.g. a last fp32 polish). Validation and export are always fp32.
    precision: str = "fp32"
    progress: bool = True
    stop_after_steps: int | None = None  # for tests: behave as if killed after this many steps

    def __post_init__(self) -> None:
        if self.model not in SPECS:
            raise ValueError(f"unknown model {self.model!r}; models: {', '.join(SPECS)}")
        if self.dataset is None:
            self.dataset = SPECS[self.model].dataset
        if self.work is None:
            self.work = str(DEFAULT_WORK / self.model)


@dataclass
class State:
    epoch: int = 0
    step: int = 0
    train_loss_sum: float = 0.0
    train_batches: int = 0
    best_val: float = math.inf
    best_epoch: int = -1
    bad_epochs: int = 0
    samples_seen: int = 0
    elapsed_s: float = 0.0
    finished: str | None = None
    grown: list[int] = field(default_factory=list)  # convolutions inserted so far (--grow)
    log: list[dict[str, Any]] = field(default_factory=list)


def git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10)
        if out.returncode != 0:
            return None
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _save(obj: Any, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def ema_avg_fn(decay: float):
    """EMA update with the usual warm-up: decay min(decay, (1 + n) / (10 + n)) at update n,
    so an average started from poor (e.g. transferred) weights does not lag for thousands
    of steps behind the model it averages."""

    def avg(averaged: torch.Tensor, current: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
        k = float(n)
        d = min(decay, (1.0 + k) / (10.0 + k))
        return averaged * d + current * (1.0 - d)

    return avg


def transfer_tied(model: torch.nn.Module, ck: dict[str, Any], src: Path, equivariant: str | None) -> list[str]:
    """--init-from between weight-tied nets: only a checkpoint of the same form and shapes."""
    theirs = ck.get("config", {}).get("equivariant")
    if theirs != equivariant:
        raise ValueError(f"--init-from {src}: it was trained with equivariant={theirs!r}, this run has "
                         f"{equivariant!r}; tied and plain weights do not transfer")
    own = model.state_dict()
    if {k: tuple(v.shape) for k, v in own.items()} != {k: tuple(v.shape) for k, v in ck["model"].items()}:
        raise ValueError(f"--init-from {src}: its weight-tied shapes differ from this model's")
    model.load_state_dict(ck["model"])
    return list(own)


def resolve_init(ref: str, work_root: Path) -> Path:
    """``--init-from``: a checkpoint file, or a model name.

    A model name means that model's ``best.pt`` under the work root (a model trained here),
    else the checkpoint behind the SHIPPED model (its manifest's ``training.work``/best.pt,
    the weights its ONNX file was exported from).
    """
    p = Path(ref)
    if p.is_file():
        return p
    if ref in SPECS:
        cand = work_root / ref / "best.pt"
        if cand.is_file():
            return cand
        shipped = _shipped_checkpoint(ref)
        if shipped is not None:
            return shipped
        raise FileNotFoundError(f"--init-from {ref}: {cand} not found and no shipped checkpoint; train {ref} first")
    raise FileNotFoundError(f"--init-from {ref}: not a checkpoint file nor a model name")


def _shipped_checkpoint(model: str) -> Path | None:
    import json

    from ..catalog import MODELS_DIR

    manifest = MODELS_DIR / f"{model}.json"
    if not manifest.is_file():
        return None
    work = (json.loads(manifest.read_text()).get("training") or {}).get("work")
    if not work:
        return None
    repo = MODELS_DIR.parents[3]  # models/ -> package -> plugin -> plugins -> repository root
    cand = repo / work / "best.pt"
    return cand if cand.is_file() else None


class Trainer:
    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.spec: ModelSpec = SPECS[cfg.model]
        self.work = Path(cfg.work)  # type: ignore[arg-type]
        self.positives_only = self.spec.position_only
        self.ds = D.dataset(cfg.dataset, cfg.dataset_seed)  # type: ignore[arg-type]
        self.curriculum = parse_curriculum(cfg.curriculum, cfg.dataset, bool(self.ds.raw_input))  # type: ignore[arg-type]
        # a named curriculum augments whole batches (targets and labels too), see flight.py
        self.flight = FlightTestAugmenter(self.curriculum) if isinstance(self.curriculum, NamedCurriculum) else None
        if self.flight is not None and self.spec.raw_input:
            raise ValueError(f"curriculum {cfg.curriculum!r} is for grey-input models; {cfg.model} takes raw Bayer input")
        if getattr(self.ds, "mode", "patch") != "patch":
            raise ValueError(f"dataset {cfg.dataset} is a {self.ds.mode}-mode dataset; these are patch models")
        if cfg.position_loss_on not in ("all", "augmented"):
            raise ValueError(f"position_loss_on {cfg.position_loss_on!r}: expected 'all' or 'augmented'")
        if cfg.position_loss_on == "augmented" and (cfg.position_loss_scale is None or self.flight is None):
            raise ValueError("--position-loss-on augmented needs --position-loss-scale and a named --curriculum "
                             "(it picks the curriculum's augmented samples for the Charbonnier term)")
        self.mix = D.dataset(cfg.mix) if cfg.mix else None
        if self.mix is not None:
            if getattr(self.mix, "mode", "patch") != "patch" or bool(self.mix.raw_input) != bool(self.ds.raw_input):
                raise ValueError(f"--mix {cfg.mix}: must be a patch dataset with the same raw_input as {cfg.dataset}")
            if self.mix.image_shape != self.ds.image_shape:
                raise ValueError(f"--mix {cfg.mix}: {self.mix.image_shape} images, {cfg.dataset} has {self.ds.image_shape}")
        # Raw-input models trained on a grey dataset see synthetic mosaics.
        self.augment = Augmenter(bayer=self.spec.raw_input and not self.ds.raw_input)
        self.linear_xy = self.spec.arch in LINEAR_XY
        self._stop = False

    # -- set-up ---------------------------------------------------------------------
    def setup(self) -> None:
        cfg = self.cfg
        torch.set_num_threads(max(1, int(cfg.threads)))
        self.work.mkdir(parents=True, exist_ok=True)
        last = self.work / "last.pt"
        torch.manual_seed(cfg.seed)
        if cfg.equivariant and cfg.grow:
            raise ValueError("--grow and --equivariant cannot be combined (a held identity layer is not weight-tied)")
        self.model = build(cfg.model, cfg.equivariant)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.state = State()
        self.transfer_note: dict[str, Any] | None = None
        if last.exists() and not cfg.fresh:
            if not cfg.resume:
                raise FileExistsError(f"{last} exists: pass --resume to continue it, or --fresh to start over")
            ck = read_checkpoint(last)
            if cfg.batch_size is None:
                cfg.batch_size = ck["config"].get("batch_size", LEGACY_BATCH_SIZE)
            if cfg.val_n is None:
                cfg.val_n = ck["config"].get("val_n", LEGACY_VAL_N)
            for key in FIXED_ON_RESUME:
                # a key older checkpoints lack had its default then
                if ck["config"].get(key, getattr(TrainConfig, key, None)) != asdict(cfg).get(key):
                    raise ValueError(f"--resume: {key}={asdict(cfg).get(key)!r} differs from the checkpoint's "
                                     f"{ck['config'].get(key)!r}")
            if ck.get("curriculum") is not None and ck["curriculum"] != self.curriculum.record():
                raise ValueError(f"--resume: curriculum {cfg.curriculum!r} is defined differently from the one the "
                                 "checkpoint was trained with (its stages are in last.pt's 'curriculum')")
            self.model.load_state_dict(ck["model"])
            self.opt.load_state_dict(ck["optimizer"])
            self.state = State(**ck["state"])
            self.transfer_note = ck.get("transfer")
            torch.set_rng_state(ck["torch_rng"])
            if self.state.finished and self.state.epoch < cfg.epochs and self.state.finished.startswith("epochs"):
                self.state.finished = None  # more epochs were asked for
        elif cfg.init_from:
            src = resolve_init(cfg.init_from, self.work.parent)
            ck = read_checkpoint(src)
            if cfg.equivariant or ck.get("config", {}).get("equivariant"):
                copied = transfer_tied(self.model, ck, src, cfg.equivariant)
            else:
                copied = transfer(self.model, ck["model"])
            if not copied:
                raise ValueError(f"--init-from {src}: no weights matched {cfg.model}")
            self.transfer_note = {"from": str(src), "model": ck.get("config", {}).get("model"), "copied": copied}
        if cfg.batch_size is None:
            cfg.batch_size = DEFAULT_BATCH_SIZE
        if cfg.val_n is None:
            cfg.val_n = DEFAULT_VAL_N
        if cfg.val_n < 1:
            raise ValueError(f"--val-n {cfg.val_n}: must be at least 1")
        if cfg.batch_size < 1:
            raise ValueError(f"--batch-size {cfg.batch_size}: must be at least 1")
        set_precision(self.model, cfg.precision)
        if cfg.precision == "bf16" and not cpu_has_bf16():
            print(f"{cfg.model}: warning: this CPU reports no AMX / AVX-512 BF16; --precision bf16 "
                  "will be emulated and slower than fp32", file=sys.stderr, flush=True)
        self.grow_plan = parse_grow(cfg.grow, self.model)
        resumed = last.exists() and not cfg.fresh
        if not resumed:
            for layer, _ in self.grow_plan:
                identity_(convs_of(self.model)[layer])  # not inserted yet: held as an identity
        self.ema = None
        if cfg.ema:
            if not 0.0 < cfg.ema < 1.0:
                raise ValueError(f"--ema {cfg.ema}: the decay must lie in (0, 1), e.g. 0.999")
            from torch.optim.swa_utils import AveragedModel

            self.ema = AveragedModel(self.model, avg_fn=ema_avg_fn(cfg.ema))
            if last.exists() and not cfg.fresh and ck.get("ema") is not None:
                self.ema.load_state_dict(ck["ema"])
        self.grow_layers(insert=False)
        self.val = D.validation_set(self.ds, cfg.val_n, self.positives_only, self.mix)
        # The same validation samples at the curriculum's full strength (a fixed draw, the same
        # on every resume): the clean tune split alone says nothing about robustness.
        self.val_aug = None if self.flight is None else self.flight.fixed(self.val, D.hash_seed(cfg.seed, 0x5EED, 1))
        if tuple(self.val.x.shape[-2:]) != (PATCH, PATCH):
            raise ValueError(f"dataset {cfg.dataset} has {tuple(self.val.x.shape[-2:])} images; the HSMT4FT models "
                             f"take {PATCH}x{PATCH} patches (train on a {PATCH}x{PATCH} patch dataset)")

    def grow_layers(self, insert: bool = True) -> list[int]:
        """Insert the layers whose epoch has come (once each; recorded in the state, so a
        resumed run neither repeats nor skips one) and freeze those still held."""
        st, convs = self.state, convs_of(self.model)
        inserted = []
        for layer, epoch in self.grow_plan:
            if insert and layer not in st.grown and st.epoch >= epoch:
                gen = torch.Generator().manual_seed(D.hash_seed(self.cfg.seed, epoch, layer, 7))
                insert_(convs[layer], gen, self.cfg.grow_var)
                if self.ema is not None:  # the average restarts from the inserted layer
                    ema_conv = convs_of(self.ema.module)[layer]
                    with torch.no_grad():
                        for p_ema, p in zip(ema_conv.parameters(), convs[layer].parameters()):
                            p_ema.copy_(p)
                st.grown.append(layer)
                st.bad_epochs = 0  # a grown network gets a fresh patience
                inserted.append(layer)
        for layer, _ in self.grow_plan:
            set_held(convs[layer], layer not in st.grown)
        return inserted

    # -- one step / one epoch ---------------------------------------------------------
    def loss(self, b: D.Batch, train: bool) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        area = b.x.shape[-1] * b.x.shape[-2]
        if train and isinstance(self.model, HeatmapNet):
            logits, heat = self.model.logits_and_heatmap(b.x)
            loss, parts = eq3_loss(logits, b.xy, b.p, area, self.linear_xy, self.cfg.position_loss_scale,
                                   self.robust_mask(b))
            hl = heatmap_loss(heat, D.gaussian_heatmap(b.xy_px, tuple(b.x.shape[-2:])))
            parts["heatmap"] = hl.detach()
            return loss + self.cfg.heatmap_weight * hl, parts
        return eq3_loss(self.model.logits(b.x), b.xy, b.p, area, self.linear_xy, self.cfg.position_loss_scale,
                        self.robust_mask(b))

    def robust_mask(self, b: D.Batch) -> torch.Tensor | None:
        """(B,) bool: the samples the Charbonnier position loss covers; None for all of them."""
        if self.cfg.position_loss_on == "all":
            return None
        if b.augmented is None:  # samples no curriculum touched: all clean
            return torch.zeros(len(b.x), dtype=torch.bool)
        return b.augmented

    @property
    def eval_model(self) -> torch.nn.Module:
        """The weights validated and saved as best: the moving average when --ema is on."""
        return self.model if self.ema is None else self.ema.module

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Validation figures: ``val_*`` on the clean tune samples; with a named curriculum also
        ``val_aug_*`` on the same samples augmented at full strength, and ``val_select``, the
        mean of the two losses, which early stopping and best.pt then use."""
        out = self._validate(self.val)
        if self.val_aug is not None:
            aug = self._validate(self.val_aug)
            out.update({k.replace("val_", "val_aug_", 1): v for k, v in aug.items()})
            out["val_select"] = 0.5 * (out["val_loss"] + out["val_aug_loss"])
        return out

    @property
    def select_key(self) -> str:
        """The validation figure early stopping and best.pt minimise."""
        return "val_loss" if self.val_aug is None else "val_select"

    @torch.no_grad()
    def _validate(self, val: D.Batch) -> dict[str, float]:
        model = self.eval_model
        model.eval()
        tot, pos, bce, sq, npos, correct = 0.0, 0.0, 0.0, 0.0, 0, 0
        n = len(val.x)
        for s in range(0, n, 2048):
            b = D.Batch(*(getattr(val, f)[s : s + 2048] for f in ("x", "xy", "p", "xy_px")),
                        None if val.augmented is None else val.augmented[s : s + 2048])
            logits = model.logits(b.x)
            loss, parts = eq3_loss(logits, b.xy, b.p, b.x.shape[-1] * b.x.shape[-2], self.linear_xy,
                                   self.cfg.position_loss_scale, self.robust_mask(b))
            k = len(b.x)
            weight = int(parts["n_pos"]) if self.positives_only else k
            tot += float(loss) * weight
            pos += float(parts["pos"]) * weight
            bce += float(parts["bce"]) * k
            sq += float(parts["sq_err_px"])
            npos += int(parts["n_pos"])
            if logits.shape[1] >= 3:
                correct += int(((logits[:, 2] > 0) == (b.p > 0.5)).sum())
        denom = max(npos, 1) if self.positives_only else n
        model.train()
        return {"val_loss": tot / denom, "val_pos": pos / denom, "val_bce": bce / n,
                "val_rmse_axis_px": math.sqrt(sq / max(npos, 1) / 2.0),
                "val_acc": (correct / n) if not self.positives_only else float("nan")}

    def lr_at(self, epoch: int) -> float:
        """The learning rate of ``epoch``: constant, then cosine decay when asked for."""
        cfg = self.cfg
        start = cfg.lr_decay_start
        if start is None or epoch < start or cfg.epochs <= start:
            return cfg.lr
        t = min(1.0, (epoch - start) / max(cfg.epochs - 1 - start, 1))
        peak = cfg.lr if cfg.lr_peak is None else cfg.lr_peak
        return cfg.lr_final + 0.5 * (peak - cfg.lr_final) * (1.0 + math.cos(math.pi * t))

    def checkpoint(self) -> None:
        _save({"config": asdict(self.cfg), "curriculum": self.curriculum.record(),
               "model": self.model.state_dict(), "optimizer": self.opt.state_dict(),
               "state": asdict(self.state), "torch_rng": torch.get_rng_state(), "transfer": self.transfer_note,
               "ema": None if self.ema is None else self.ema.state_dict(),
               "dataset_version": self.ds.version, "torch_version": torch.__version__},
              self.work / "last.pt")

    def save_best(self, val: dict[str, float]) -> None:
        _save({"config": asdict(self.cfg), "curriculum": self.curriculum.record(),
               "model": self.eval_model.state_dict(), "epoch": self.state.epoch,
               "val": val, "samples_seen": self.state.samples_seen, "elapsed_s": self.state.elapsed_s,
               "dataset": self.cfg.dataset, "dataset_version": self.ds.version, "transfer": self.transfer_note,
               "git_commit": git_commit(), "torch_version": torch.__version__}, self.work / "best.pt")

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._stop = True

    def run(self) -> dict[str, Any]:
        self.setup()
        cfg, st = self.cfg, self.state
        handlers = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                handlers[sig] = signal.signal(sig, self._on_signal)
            except ValueError:  # not the main thread
                pass
        try:
            return self._loop()
        finally:
            for sig, h in handlers.items():
                signal.signal(sig, h)

    def _loop(self) -> dict[str, Any]:
        cfg, st = self.cfg, self.state
        from tqdm import tqdm

        t_session = time.perf_counter()
        elapsed0 = st.elapsed_s
        last_ck = time.perf_counter()
        steps_this_session = 0
        self.model.train()
        if st.finished:
            print(f"{cfg.model}: already finished ({st.finished}); nothing to do", flush=True)
            return self.summary()
        print(f"{cfg.model}: {sum(p.numel() for p in self.model.parameters()):,} parameters, "
              f"{macs(self.model):,} MACs/patch; dataset {cfg.dataset} v{self.ds.version}"
              + (f" + {cfg.mix} v{self.mix.version} (half)" if self.mix is not None else "") + "; "
              f"{cfg.samples_per_epoch:,} samples/epoch, batch {cfg.batch_size}, threads {cfg.threads}, "
              f"precision {cfg.precision}; "
              f"curriculum {self.curriculum.describe()}; work {self.work}"
              + (f"; resuming at epoch {st.epoch} step {st.step}" if st.epoch or st.step else ""), flush=True)
        while st.epoch < cfg.epochs:
            for layer in self.grow_layers():
                print(f"{cfg.model}: epoch {st.epoch}: convolution {layer} inserted "
                      f"(identity centre taps + N(0, {cfg.grow_var:g}/fan_in))", flush=True)
            stage = self.curriculum.stage(st.epoch)
            strengths = self.curriculum.strengths(st.epoch) if self.flight is not None else {}
            lr = self.lr_at(st.epoch)
            for group in self.opt.param_groups:
                group["lr"] = lr
            if cfg.lr_decay_start is not None and st.epoch == cfg.lr_decay_start and st.step == 0:
                st.bad_epochs = 0  # the decay phase gets a fresh patience
            stream = D.TrainStream(self.ds, st.epoch, cfg.samples_per_epoch, cfg.batch_size, cfg.seed,
                                   self.positives_only, mix=self.mix)
            total = stream.batches_per_epoch()
            bar = tqdm(total=total, initial=st.step, desc=f"{cfg.model} epoch {st.epoch} [{stage}]",
                       disable=not cfg.progress, leave=False, file=sys.stderr, mininterval=2.0)
            t_epoch = time.perf_counter()
            n_epoch = 0
            for b in stream.iterate(st.step):
                torch.manual_seed(D.hash_seed(cfg.seed, st.epoch, st.step, 1))
                if self.flight is not None:
                    b = self.flight(b, strengths)
                    x = b.x
                else:
                    x = self.augment(b.x, stage) if (stage != "easy" or self.augment.bayer) else b.x
                xy, xy_px = b.xy, b.xy_px
                if cfg.mirror:
                    x, xy, xy_px = random_mirrors(x, xy, xy_px)
                loss, _ = self.loss(D.Batch(x, xy, b.p, xy_px, b.augmented), train=True)
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                if self.ema is not None:
                    self.ema.update_parameters(self.model)
                st.step += 1
                st.train_loss_sum += float(loss.detach())
                st.train_batches += 1
                st.samples_seen += len(b.x)
                n_epoch += len(b.x)
                steps_this_session += 1
                bar.update(1)
                if st.step % 50 == 0:
                    bar.set_postfix(loss=f"{st.train_loss_sum / max(st.train_batches, 1):.4f}")
                killed = cfg.stop_after_steps is not None and steps_this_session >= cfg.stop_after_steps
                over = (cfg.time_limit_minutes is not None
                        and time.perf_counter() - t_session > cfg.time_limit_minutes * 60)
                if self._stop or killed or over:
                    st.elapsed_s = elapsed0 + time.perf_counter() - t_session
                    self.checkpoint()
                    bar.close()
                    why = "signal" if self._stop else "time limit" if over else "stop_after_steps"
                    print(f"{cfg.model}: stopped ({why}) at epoch {st.epoch} step {st.step}; "
                          f"checkpoint {self.work / 'last.pt'}; continue with --resume", flush=True)
                    return {"stopped": why, "epoch": st.epoch, "step": st.step}
                if time.perf_counter() - last_ck > cfg.checkpoint_minutes * 60:
                    st.elapsed_s = elapsed0 + time.perf_counter() - t_session
                    self.checkpoint()
                    last_ck = time.perf_counter()
            bar.close()
            rate = n_epoch / max(time.perf_counter() - t_epoch, 1e-9)
            val = self.validate()
            train_loss = st.train_loss_sum / max(st.train_batches, 1)
            prev_stage = self.curriculum.stage(st.epoch - 1) if st.epoch > 0 else stage
            if stage != prev_stage:
                st.bad_epochs = 0  # a new curriculum stage gets a fresh patience
            improved = val[self.select_key] < st.best_val
            st.elapsed_s = elapsed0 + time.perf_counter() - t_session
            if improved:
                st.best_val, st.best_epoch, st.bad_epochs = val[self.select_key], st.epoch, 0
            else:
                st.bad_epochs += 1
            row = {"epoch": st.epoch, "stage": stage, "train_loss": train_loss, **val,
                   "samples_seen": st.samples_seen, "elapsed_s": round(st.elapsed_s, 1),
                   "samples_per_s": round(rate, 1), "best": improved, "lr": lr}
            st.log.append(row)
            print(f"{cfg.model} epoch {st.epoch:3d} [{stage}] train {train_loss:.5f} val {val['val_loss']:.5f} "
                  f"val_rmse_axis {val['val_rmse_axis_px']:.4f} px"
                  + (f" val_acc {val['val_acc']:.4f}" if not self.positives_only else "")
                  + (f" | augmented val {val['val_aug_loss']:.5f} rmse_axis {val['val_aug_rmse_axis_px']:.4f} px"
                     + (f" acc {val['val_aug_acc']:.4f}" if not self.positives_only else "")
                     if "val_aug_loss" in val else "")
                  + f"  {rate:,.0f} samples/s{'  *best' if improved else ''}", flush=True)
            if improved:
                self.save_best(val)
            st.epoch += 1
            st.step, st.train_loss_sum, st.train_batches = 0, 0.0, 0
            if st.bad_epochs >= cfg.patience:
                st.finished = f"early stop: no improvement for {cfg.patience} epochs (best epoch {st.best_epoch})"
            elif st.epoch >= cfg.epochs:
                st.finished = f"epochs: reached {cfg.epochs}"
            self.checkpoint()
            last_ck = time.perf_counter()
            self.write_log()
            if st.finished:
                break
        if not st.finished:
            st.finished = f"epochs: reached {cfg.epochs}"
            self.checkpoint()
        print(f"{cfg.model}: {st.finished}; best {self.select_key} {st.best_val:.5f} at epoch {st.best_epoch}; "
              f"{st.elapsed_s / 60:.1f} min", flush=True)
        return self.summary()

    def summary(self) -> dict[str, Any]:
        st = self.state
        out = {"model": self.cfg.model, "dataset": self.cfg.dataset, "dataset_version": self.ds.version,
               "finished": st.finished, "epochs_run": st.epoch, "best_epoch": st.best_epoch, "best_val_loss": st.best_val,
               "best_by": self.select_key, "curriculum": self.curriculum.describe(),
               "samples_seen": st.samples_seen, "elapsed_s": st.elapsed_s, "work": str(self.work)}
        (self.work / "summary.json").write_text(json.dumps(out, indent=2) + "\n")
        return out

    def write_log(self) -> None:
        rows = self.state.log
        if not rows:
            return
        path = self.work / "loss_log.csv"
        with path.open("w", newline="") as f:
            fields = list(dict.fromkeys(k for r in rows for k in r))  # later runs may log more columns
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)
        plot_log(rows, self.work / "loss.png", self.cfg.model)


def plot_log(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Train and validation loss per epoch (log scale), as the paper's Fig. 8."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    ep = [r["epoch"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    ax.plot(ep, [r["train_loss"] for r in rows], label="train")
    ax.plot(ep, [r["val_loss"] for r in rows], label="validation (tune split)")
    if any("val_aug_loss" in r for r in rows):
        ax.plot(ep, [r.get("val_aug_loss", math.nan) for r in rows], label="validation, augmented (full strength)")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (Eq. 3)")
    ax.set_title(f"{title}: loss per epoch")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def train(cfg: TrainConfig) -> dict[str, Any]:
    return Trainer(cfg).run()
