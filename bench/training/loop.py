"""The generic training loop shared by every learned method (see bench/training/__init__.py).

Seeded (same seed: same initial weights, same batches, same loss at step k); Adam at
cfg.train.lr, either halved from epoch round(epochs * lr_halve_at) on (the paper: 1e-4,
halved after 50 of 100 epochs) or on a per-step cosine down to lr_min; the forward pass
in cfg.train.precision (bf16 autocast where the hardware has it, `methods.precision`);
an optional EMA of the weights (`torch.optim.swa_utils.AveragedModel`), which is what is
validated and what `model` of a checkpoint holds; validation every epoch; `log.csv` (one
row per epoch), `curves.png`, `config.yaml`, `last.pt` (every epoch, every
checkpoint_minutes and at a --max-steps stop) and `best.pt` (the lowest validation value
of the task's `select_metric`, default the loss) under the output folder; exact resume
from `last.pt`, also mid-epoch. `train.freeze` keeps child modules as initialised.

Distributed data parallel when launched by torchrun (WORLD_SIZE > 1): gloo on CPU, nccl
on CUDA (device cuda:LOCAL_RANK), a DistributedSampler per split; rank 0 writes the files.
At the end each rank's weight digest is gathered into `ddp_replicas.json`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path

import torch
import torch.distributed as dist
import yaml
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from bench.training import DataArgs, TrainTask
from bench.training.curves import plot_curves, read_csv, write_csv
from bench.training.data import sample_sources
from geometry.files import atomic_write_bytes
from methods.checkpoint import (check_config, load_checkpoint, load_matching_state, load_model_state, save_checkpoint,
                                with_defaults)
from methods.config import upgraded
from methods.precision import autocast, resolve_precision


def plain_config(cfg) -> dict:
    """The config as plain YAML/weights_only-safe containers (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def state_digest(model: torch.nn.Module) -> str:
    """SHA-256 (16 hex) of a model's parameters and buffers, in state_dict order."""
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def lr_at_epoch(cfg, epoch: int) -> float:
    """Adam's learning rate in epoch `epoch` (0-based) under the `halve` schedule: halved
    once the first round(epochs * lr_halve_at) epochs are done (paper: after 50 of 100)."""
    halve = int(round(cfg.train.epochs * cfg.train.lr_halve_at))
    return cfg.train.lr * (0.5 if epoch >= halve else 1.0)


def lr_at_step(cfg, epoch: int, step: int, total_steps: int) -> float:
    """The learning rate of optimiser step `step` (0-based) in epoch `epoch`: the `halve`
    schedule by epoch, or `cosine`: a linear warm-up over warmup_steps, then a cosine
    from lr to lr_min at the last of total_steps."""
    t = cfg.train
    if t.lr_schedule == "halve":
        return lr_at_epoch(cfg, epoch)
    if step < t.warmup_steps:
        return t.lr * (step + 1) / t.warmup_steps
    span = max(total_steps - t.warmup_steps - 1, 1)
    progress = min(max(step - t.warmup_steps, 0) / span, 1.0)
    return t.lr_min + (t.lr - t.lr_min) * 0.5 * (1.0 + math.cos(math.pi * progress))


def init_checkpoints(init: str | tuple[str, ...]) -> tuple[str, ...]:
    """train.init as the checkpoints to load, in order (one path or a list)."""
    return (init,) if isinstance(init, str) else tuple(init)


def freeze_modules(model: torch.nn.Module, names) -> list[torch.nn.Module]:
    """Stop training the child modules `names` (their parameters keep their initial
    values: no gradient, not in the optimiser; autograd then skips their backward)."""
    children = dict(model.named_children())
    unknown = [n for n in names if n not in children]
    if unknown:
        raise ValueError(f"train.freeze: {unknown} are not modules of {type(model).__name__} "
                         f"(it has {', '.join(children)})")
    for n in names:
        children[n].requires_grad_(False)
    return [children[n] for n in names]


def parameter_groups(model: torch.nn.Module, encoder_lr_scale: float) -> list[dict]:
    """The trainable parameters in optimiser groups: a pretrained 2D encoder's (any module with
    `encoder_parameters()`, methods.volumetric.pretrained) at lr x encoder_lr_scale, the rest at lr."""
    encoder = {id(p) for m in model.modules() if hasattr(m, "encoder_parameters") for p in m.encoder_parameters()}
    trainable = [p for p in model.parameters() if p.requires_grad]
    groups = [{"params": [p for p in trainable if id(p) not in encoder], "lr_scale": 1.0}]
    pretrained = [p for p in trainable if id(p) in encoder]
    if pretrained:
        groups.append({"params": pretrained, "lr_scale": encoder_lr_scale})
    return groups


def even_subset(dataset, n: int):
    """n evenly spaced items of `dataset` (all of it when n is 0 or >= its length)."""
    if n <= 0 or n >= len(dataset):
        return dataset
    idx = sorted({int(round(i * (len(dataset) - 1) / max(n - 1, 1))) for i in range(n)})
    return torch.utils.data.Subset(dataset, idx)


def add_finite(sums: dict[str, float], counts: dict[str, float], values: dict[str, float]) -> None:
    """Add one batch's values to running sums, each key counting only its finite values
    (a depth metric is NaN for a sample with no valid GT pixel: a far open-plan view, a
    time-of-flight frame with no return); every key is created either way, so that ranks
    reduce the same keys."""
    for k, v in values.items():
        ok = math.isfinite(v)
        sums[k] = sums.get(k, 0.0) + (v if ok else 0.0)
        counts[k] = counts.get(k, 0.0) + (1.0 if ok else 0.0)


def epoch_row(epoch: float, step: int, lr: float, train: dict[str, float], val: dict[str, float],
              seconds: float, samples: float) -> dict:
    """log.csv's row of an epoch (`epoch` counts a part up to a --max-steps stop as a
    fraction): the train and validation means of all ranks and the samples per second."""
    row = {"epoch": epoch, "step": step, "lr": lr, "train_loss": train.get("loss", math.nan)}
    row.update({f"train_{k}": v for k, v in train.items() if k != "loss"})
    row["val_loss"] = val.get("loss", math.nan)
    row.update({f"val_{k}": v for k, v in val.items() if k != "loss"})
    row["seconds"] = round(seconds, 3)
    row["samples_per_s"] = round(samples / seconds, 4) if seconds > 0 else math.nan
    return row


def _to_device(batch, device):
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    if torch.is_tensor(batch):
        return batch.to(device, non_blocking=True)
    return batch


@dataclasses.dataclass
class _Run:
    """One training run's state between its parts: the model and what trains it, and
    where the run is (the position a checkpoint records)."""

    model: torch.nn.Module
    net: torch.nn.Module  # what the steps call: the model, or its DDP wrapper under torchrun
    ema: object | None  # torch.optim.swa_utils.AveragedModel of the model, or None
    optimizer: torch.optim.Optimizer
    scaler: torch.amp.GradScaler
    frozen: list[torch.nn.Module]
    train_ds: object
    val_ds: object
    epoch: int = 0
    skip: int = 0  # batches of `epoch` already trained (a mid-epoch resume)
    step: int = 0
    best: float = math.inf  # the lowest validation value of the task's select_metric so far
    rows: list[dict] = dataclasses.field(default_factory=list)  # log.csv
    total_steps: int = 0
    last_save: float = 0.0  # time.monotonic() of the last last.pt
    stopped: bool = False  # by --max-steps
    summary: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class _EpochTally:
    """Running sums of one epoch's training steps."""

    batch: int  # batches of the epoch done, those of a resumed checkpoint included
    lr: float  # the last step's
    seen: int = 0  # samples trained on this rank
    sums: dict[str, float] = dataclasses.field(default_factory=dict)
    counts: dict[str, float] = dataclasses.field(default_factory=dict)


class Trainer:
    """Train `task` with config `cfg` on `data`, writing into `out`.

    device: 'cpu', 'cuda' or 'cuda:N' (under torchrun each rank takes cuda:LOCAL_RANK);
    resume: continue from out/last.pt when it exists; max_steps: stop after this many
    optimiser steps in total (0 = run every epoch); progress: tqdm bars (rank 0).
    """

    def __init__(self, task: TrainTask, cfg, data: DataArgs, out: str | Path, device: str = "cpu",
                 resume: bool = False, max_steps: int = 0, progress: bool = True):
        self.task, self.cfg, self.data = task, cfg, data
        self.out = Path(out)
        self.resume = resume
        self.max_steps = int(max_steps)
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local = int(os.environ.get("LOCAL_RANK", "0"))
        if device.startswith("cuda"):
            if not torch.cuda.is_available():
                raise ValueError("--device cuda: no CUDA device is available here")
            if self.world > 1:
                device = f"cuda:{local}"
            torch.cuda.set_device(torch.device(device))
        self.device = torch.device(device)
        self.progress = progress and self.rank == 0
        self.precision = resolve_precision(cfg.train.precision, self.device)

    # ------------------------------------------------------------------ set-up
    def _init_distributed(self) -> None:
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group(backend="nccl" if self.device.type == "cuda" else "gloo")

    def _reduce_mean(self, values: dict[str, float], count: float) -> tuple[dict[str, float], float]:
        """Sum of value*count and count over ranks -> global means."""
        means, counts = self._reduce_sums({k: v * count for k, v in values.items()}, {k: count for k in values})
        return means, (next(iter(counts.values())) if counts else 0.0)

    def _reduce_sums(self, sums: dict[str, float], counts: dict[str, float]) -> tuple[dict[str, float], dict[str, float]]:
        """Per-key sums and counts over ranks -> global means (NaN for a key nothing counted) and counts."""
        keys = sorted(sums)
        t = torch.tensor([sums[k] for k in keys] + [counts[k] for k in keys], dtype=torch.float64, device=self.device)
        if self.world > 1:
            dist.all_reduce(t)
        n = {k: float(t[len(keys) + i]) for i, k in enumerate(keys)}
        return {k: float(t[i]) / n[k] if n[k] > 0 else math.nan for i, k in enumerate(keys)}, n

    def _loader(self, dataset, epoch: int, shuffle: bool, skip_batches: int = 0) -> tuple[DataLoader, int]:
        sampler = DistributedSampler(
            dataset, num_replicas=self.world, rank=self.rank, shuffle=shuffle, seed=self.cfg.train.seed, drop_last=False
        )
        sampler.set_epoch(epoch)
        if hasattr(dataset, "set_epoch"):  # per-epoch augmentation draws
            dataset.set_epoch(epoch)
        bs = self.cfg.train.batch_size
        indices = list(sampler)
        n_batches = math.ceil(len(indices) / bs)
        indices = indices[skip_batches * bs:]
        loader = DataLoader(dataset, batch_size=bs, sampler=indices, num_workers=self.cfg.train.num_workers,
                            pin_memory=self.device.type == "cuda")
        return loader, n_batches

    # ------------------------------------------------------------------ checkpoints
    def _save(self, name: str, run: _Run, epoch: int, batch_in_epoch: int):
        """Write `name` under the output folder: the weights (the averaged ones as `model`
        under EMA), the optimiser, scaler and RNG states, and where the next step starts."""
        extra = {
            "optimizer": run.optimizer.state_dict(),
            "scaler": run.scaler.state_dict(),
            "epoch": epoch,
            "batch_in_epoch": batch_in_epoch,
            "step": run.step,
            "best_val": run.best,
            "rng_cpu": torch.get_rng_state(),
        }
        if self.device.type == "cuda":
            extra["rng_cuda"] = torch.cuda.get_rng_state(self.device)
        weights = run.model.state_dict()
        if run.ema is not None:  # `model` is what inference loads: the averaged weights
            extra["ema"] = run.ema.state_dict()
            extra["train_model"] = weights
            weights = run.ema.module.state_dict()
        save_checkpoint(self.out / name, task=self.task.name, config=plain_config(self.cfg), model=weights, **extra)
        if name == "last.pt":
            run.last_save = time.monotonic()

    def _check_fits(self, ckpt: dict, path: Path) -> None:
        fields = getattr(self.task, "arch_fields", None)
        current = plain_config(self.cfg)
        if fields is None:  # no declared architecture fields: every non-training field
            fields = {s: tuple(v) for s, v in current.items() if s != "train" and isinstance(v, dict)}
        # a run saved in an older config layout (Atlas's VolumeFusion-layout dicts) resumes in the current one
        saved = with_defaults(upgraded(self.task.config_cls, ckpt["config"]), plain_config(self.task.config_cls()))
        check_config(path, saved, current, fields)

    @property
    def _last(self) -> Path:
        return self.out / "last.pt"

    def _resuming(self) -> bool:
        return self.resume and self._last.exists()

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        self._init_distributed()
        try:
            return self._run()
        finally:
            if self.world > 1 and dist.is_initialized():
                dist.destroy_process_group()

    def _run(self) -> dict:
        run = self._setup()
        self._restore(run)
        self._distribute(run)
        while run.epoch < self.cfg.train.epochs and not run.stopped:
            self._epoch(run)
        return self._finish(run)

    def _setup(self) -> _Run:
        """config.yaml, the seeded model (warm-started from train.init unless resuming,
        train.freeze applied), its optimiser, scaler and EMA, and the two splits."""
        cfg = self.cfg
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self.out / "config.yaml", yaml.safe_dump(plain_config(cfg), sort_keys=False).encode())
        torch.manual_seed(cfg.train.seed)  # same initial weights on every rank
        train_ds, val_ds = self.task.build_datasets(cfg, self.data)
        model = self.task.build_model(cfg)
        if cfg.train.init and not self._resuming():
            self._warm_start(model, init_checkpoints(cfg.train.init))
        frozen = freeze_modules(model, cfg.train.freeze)
        model = model.to(self.device)
        optimizer = torch.optim.Adam(parameter_groups(model, cfg.train.encoder_lr_scale), lr=cfg.train.lr)
        scaler = torch.amp.GradScaler("cuda", enabled=self.precision == "fp16")
        ema = None
        if cfg.train.ema_decay > 0:
            from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

            ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.train.ema_decay), use_buffers=True)
        return _Run(model=model, net=model, ema=ema, optimizer=optimizer, scaler=scaler, frozen=frozen,
                    train_ds=train_ds, val_ds=even_subset(val_ds, cfg.train.val_samples))

    def _warm_start(self, model: torch.nn.Module, paths: tuple[str, ...]) -> None:
        for path in paths:
            n, prefix = load_matching_state(model, load_checkpoint(path, map_location="cpu")["model"], path)
            if self.rank == 0:
                print(f"initialised {n} of {len(model.state_dict())} tensors from {path}"
                      + (f" (as {prefix}*)" if prefix else ""))

    def _restore(self, run: _Run) -> None:
        """With --resume and an out/last.pt: its weights, EMA, optimiser, scaler, RNG states,
        position (epoch, batch in epoch, step), best value and log rows."""
        last = self._last
        if not self._resuming():
            if self.resume and self.rank == 0:
                print(f"--resume: no {last} yet, starting from scratch")
            return
        ckpt = load_checkpoint(last, task=self.task.name, map_location=self.device)
        self._check_fits(ckpt, last)
        load_model_state(run.model, ckpt.get("train_model", ckpt["model"]), last)
        if run.ema is not None:
            if "ema" not in ckpt:
                raise ValueError(f"{last} was trained without train.ema_decay: resume it with the same config")
            run.ema.load_state_dict(ckpt["ema"])
        run.optimizer.load_state_dict(ckpt["optimizer"])
        run.scaler.load_state_dict(ckpt["scaler"])
        run.epoch, run.skip, run.step = int(ckpt["epoch"]), int(ckpt["batch_in_epoch"]), int(ckpt["step"])
        run.best = float(ckpt["best_val"])
        torch.set_rng_state(ckpt["rng_cpu"].cpu())
        if self.device.type == "cuda" and "rng_cuda" in ckpt:
            torch.cuda.set_rng_state(ckpt["rng_cuda"].cpu(), self.device)
        run.rows = read_csv(self.out / "log.csv")
        if self.progress:
            print(f"resuming from {last}: epoch {run.epoch}, step {run.step}")

    def _distribute(self, run: _Run) -> None:
        """The DDP wrapper under torchrun (after the restore: every rank holds the same
        weights), the run's total steps (the cosine schedule's length) and first summary."""
        if self.world > 1:
            run.net = torch.nn.parallel.DistributedDataParallel(
                run.model, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )
        run.summary = {"steps": run.step, "epochs_done": run.epoch}
        run.total_steps = self.cfg.train.epochs * self._loader(run.train_ds, 0, shuffle=True)[1]
        run.last_save = time.monotonic()

    def _epoch(self, run: _Run) -> None:
        """One epoch (the rest of it after a mid-epoch resume), to a --max-steps stop or its end."""
        cfg = self.cfg
        loader, n_batches = self._loader(run.train_ds, run.epoch, shuffle=True, skip_batches=run.skip)
        run.net.train()
        for m in run.frozen:  # fixed weights behave as at test time (BatchNorm statistics too)
            m.eval()
        tally = _EpochTally(batch=run.skip, lr=lr_at_step(cfg, run.epoch, run.step, run.total_steps))
        t0 = time.perf_counter()
        bar = tqdm(loader, total=n_batches, initial=run.skip, desc=f"epoch {run.epoch + 1}/{cfg.train.epochs}",
                   unit="batch", disable=not self.progress, leave=False)
        for batch in bar:
            loss = self._step(run, batch, tally)
            bar.set_postfix(loss=f"{loss:.4f}", lr=f"{tally.lr:.2e}")
            if self.max_steps and run.step >= self.max_steps:
                run.stopped = True
                break
            minutes = cfg.train.checkpoint_minutes
            if (minutes and time.monotonic() - run.last_save > 60 * minutes and tally.batch < n_batches
                    and self.rank == 0):
                self._save("last.pt", run, run.epoch, tally.batch)
        bar.close()
        self._end_epoch(run, tally, n_batches, time.perf_counter() - t0)

    def _step(self, run: _Run, batch, tally: _EpochTally) -> float:
        """One optimiser step on `batch` at the schedule's lr; returns its loss."""
        cfg = self.cfg
        tally.lr = lr_at_step(cfg, run.epoch, run.step, run.total_steps)
        for g in run.optimizer.param_groups:
            g["lr"] = tally.lr * g.get("lr_scale", 1.0)  # an optimiser saved before lr_scale existed: 1
        batch = _to_device(batch, self.device)
        with autocast(self.device, self.precision):
            loss, parts = self.task.compute_loss(run.net, batch, cfg)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"non-finite training loss at step {run.step} (epoch {run.epoch + 1})")
        run.optimizer.zero_grad(set_to_none=True)
        run.scaler.scale(loss).backward()
        if cfg.train.grad_clip > 0:
            run.scaler.unscale_(run.optimizer)
            torch.nn.utils.clip_grad_norm_(run.model.parameters(), cfg.train.grad_clip)
        run.scaler.step(run.optimizer)
        run.scaler.update()
        if run.ema is not None:
            run.ema.update_parameters(run.model)
        run.step += 1
        value = float(loss.detach())
        tally.batch += 1
        tally.seen += int(next(iter(batch.values())).shape[0])
        add_finite(tally.sums, tally.counts, {"loss": value, **parts})
        return value

    def _end_epoch(self, run: _Run, tally: _EpochTally, n_batches: int, seconds: float) -> None:
        """Validate, log the epoch's row, write last.pt (and best.pt when the task's
        select_metric improved), log.csv and curves.png, and move the run on."""
        train_means, _ = self._reduce_sums(tally.sums, tally.counts)
        _, total_seen = self._reduce_mean({"n": 1.0}, float(tally.seen))  # samples of all ranks
        val = self.validate(run.ema.module if run.ema is not None else run.net, run.val_ds, run.epoch)
        epoch_done = tally.batch >= n_batches
        row = epoch_row(run.epoch + (1 if epoch_done else tally.batch / n_batches), run.step, tally.lr,
                        train_means, val, seconds, total_seen)
        run.rows.append(row)
        next_epoch, next_skip = (run.epoch + 1, 0) if epoch_done else (run.epoch, tally.batch)
        score = val.get(getattr(self.task, "select_metric", "loss"), math.nan)
        improved = math.isfinite(score) and score < run.best
        if improved:
            run.best = score
        if self.rank == 0:
            self._save("last.pt", run, next_epoch, next_skip)
            if improved:
                self._save("best.pt", run, next_epoch, next_skip)
            write_csv(self.out / "log.csv", run.rows)
            plot_curves(self.out / "curves.png", run.rows)
            if self.progress:
                print(f"epoch {row['epoch']:.2f}: train {row['train_loss']:.4f} val {row['val_loss']:.4f} "
                      f"({row['samples_per_s']:.2f} samples/s)")
        run.epoch, run.skip = next_epoch, next_skip
        run.summary.update(steps=run.step, epochs_done=run.epoch, train_loss=row["train_loss"],
                           val_loss=row["val_loss"], samples_per_s=row["samples_per_s"])

    def _finish(self, run: _Run) -> dict:
        """The summary with the weight digest (each rank's, gathered into ddp_replicas.json,
        under DDP); `self.model` is then what inference would load."""
        summary = run.summary
        if self.world > 1:
            digests = [None] * self.world
            dist.all_gather_object(digests, state_digest(run.model))
            if self.rank == 0:
                atomic_write_bytes(self.out / "ddp_replicas.json", json.dumps({"digests": digests}).encode())
                if len(set(digests)) != 1:
                    print(f"warning: DDP replicas disagree: {digests}")
            summary["replica_digests"] = digests
        summary["digest"] = state_digest(run.model)
        self.model = run.ema.module if run.ema is not None else run.model
        return summary

    @torch.no_grad()
    def validate(self, net, dataset, epoch: int) -> dict[str, float]:
        """Mean validation loss (and parts) over the whole split, all ranks together; a
        split mixed from several sources (`DataArgs.mix`: synthetic rooms and a real
        sequence) also gives each source's means, as `<source>_<key>` (`sample_sources`),
        validated apart so that no batch mixes two."""
        if len(dataset) == 0:
            return {}
        net.eval()
        labels = sample_sources(dataset)
        parts_of = [("", dataset)]
        if labels is not None and len(set(labels)) > 1:
            parts_of = [(lab, torch.utils.data.Subset(dataset, [i for i, x in enumerate(labels) if x == lab]))
                        for lab in dict.fromkeys(labels)]
        module = net.module if hasattr(net, "module") else net
        sums: dict[str, float] = {}
        counts: dict[str, float] = {}
        for label, part in parts_of:
            loader, n_batches = self._loader(part, epoch, shuffle=False)
            for batch in tqdm(loader, total=n_batches, desc=f"validation {label}".strip(), unit="batch",
                              disable=not self.progress, leave=False):
                batch = _to_device(batch, self.device)
                with autocast(self.device, self.precision):
                    loss, parts = self.task.compute_loss(module, batch, self.cfg)
                values = {"loss": float(loss), **parts}
                add_finite(sums, counts, values)
                if label:
                    add_finite(sums, counts, {f"{label}_{k}": v for k, v in values.items()})
        return self._reduce_sums(sums, counts)[0]
