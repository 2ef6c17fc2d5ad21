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
from methods.checkpoint import check_config, load_checkpoint, load_matching_state, load_model_state, save_checkpoint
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


def _to_device(batch, device):
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    if torch.is_tensor(batch):
        return batch.to(device, non_blocking=True)
    return batch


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
    def _save(self, name: str, model, ema, optimizer, scaler, epoch: int, batch_in_epoch: int, step: int,
              best: float):
        extra = {
            "optimizer": optimizer.state_dict(),
            "scaler": scaler.state_dict(),
            "epoch": epoch,
            "batch_in_epoch": batch_in_epoch,
            "step": step,
            "best_val": best,
            "rng_cpu": torch.get_rng_state(),
        }
        if self.device.type == "cuda":
            extra["rng_cuda"] = torch.cuda.get_rng_state(self.device)
        weights = model.state_dict()
        if ema is not None:  # `model` is what inference loads: the averaged weights
            extra["ema"] = ema.state_dict()
            extra["train_model"] = weights
            weights = ema.module.state_dict()
        save_checkpoint(self.out / name, task=self.task.name, config=plain_config(self.cfg), model=weights, **extra)

    def _check_fits(self, ckpt: dict, path: Path) -> None:
        fields = getattr(self.task, "arch_fields", None)
        current = plain_config(self.cfg)
        if fields is None:  # no declared architecture fields: every non-training field
            fields = {s: tuple(v) for s, v in current.items() if s != "train" and isinstance(v, dict)}
        check_config(path, ckpt["config"], current, fields)

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        cfg = self.cfg
        self._init_distributed()
        try:
            return self._run(cfg)
        finally:
            if self.world > 1 and dist.is_initialized():
                dist.destroy_process_group()

    def _run(self, cfg) -> dict:
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self.out / "config.yaml", yaml.safe_dump(plain_config(cfg), sort_keys=False).encode())
        torch.manual_seed(cfg.train.seed)  # same initial weights on every rank
        train_ds, val_ds = self.task.build_datasets(cfg, self.data)
        model = self.task.build_model(cfg)
        if cfg.train.init and not (self.resume and (self.out / "last.pt").exists()):
            for path in init_checkpoints(cfg.train.init):
                n, prefix = load_matching_state(model, load_checkpoint(path, map_location="cpu")["model"], path)
                if self.rank == 0:
                    print(f"initialised {n} of {len(model.state_dict())} tensors from {path}"
                          + (f" (as {prefix}*)" if prefix else ""))
        frozen = freeze_modules(model, cfg.train.freeze)
        model = model.to(self.device)
        optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.train.lr)
        scaler = torch.amp.GradScaler("cuda", enabled=self.precision == "fp16")
        ema = None
        if cfg.train.ema_decay > 0:
            from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

            ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.train.ema_decay), use_buffers=True)
        val_ds = even_subset(val_ds, cfg.train.val_samples)
        select = getattr(self.task, "select_metric", "loss")
        epoch, skip, step, best = 0, 0, 0, math.inf
        rows: list[dict] = []
        last = self.out / "last.pt"
        if self.resume and last.exists():
            ckpt = load_checkpoint(last, task=self.task.name, map_location=self.device)
            self._check_fits(ckpt, last)
            load_model_state(model, ckpt.get("train_model", ckpt["model"]), last)
            if ema is not None:
                if "ema" not in ckpt:
                    raise ValueError(f"{last} was trained without train.ema_decay: resume it with the same config")
                ema.load_state_dict(ckpt["ema"])
            optimizer.load_state_dict(ckpt["optimizer"])
            scaler.load_state_dict(ckpt["scaler"])
            epoch, skip, step = int(ckpt["epoch"]), int(ckpt["batch_in_epoch"]), int(ckpt["step"])
            best = float(ckpt["best_val"])
            torch.set_rng_state(ckpt["rng_cpu"].cpu())
            if self.device.type == "cuda" and "rng_cuda" in ckpt:
                torch.cuda.set_rng_state(ckpt["rng_cuda"].cpu(), self.device)
            rows = read_csv(self.out / "log.csv")
            if self.progress:
                print(f"resuming from {last}: epoch {epoch}, step {step}")
        elif self.resume and self.rank == 0:
            print(f"--resume: no {last} yet, starting from scratch")
        net = model
        if self.world > 1:
            net = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[self.device.index] if self.device.type == "cuda" else None
            )
        summary = {"steps": step, "epochs_done": epoch}
        stopped = False
        total_steps = cfg.train.epochs * self._loader(train_ds, 0, shuffle=True)[1]
        last_save = time.monotonic()
        while epoch < cfg.train.epochs and not stopped:
            loader, n_batches = self._loader(train_ds, epoch, shuffle=True, skip_batches=skip)
            net.train()
            for m in frozen:  # fixed weights behave as at test time (BatchNorm statistics too)
                m.eval()
            lr = lr_at_step(cfg, epoch, step, total_steps)
            sums: dict[str, float] = {}
            counts: dict[str, float] = {}
            count, seen = 0, 0
            t0 = time.perf_counter()
            bar = tqdm(loader, total=n_batches, initial=skip, desc=f"epoch {epoch + 1}/{cfg.train.epochs}",
                       unit="batch", disable=not self.progress, leave=False)
            b = skip
            for batch in bar:
                lr = lr_at_step(cfg, epoch, step, total_steps)
                for g in optimizer.param_groups:
                    g["lr"] = lr
                batch = _to_device(batch, self.device)
                with autocast(self.device, self.precision):
                    loss, parts = self.task.compute_loss(net, batch, cfg)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"non-finite training loss at step {step} (epoch {epoch + 1})")
                optimizer.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()
                if cfg.train.grad_clip > 0:
                    scaler.unscale_(optimizer)
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
                scaler.step(optimizer)
                scaler.update()
                if ema is not None:
                    ema.update_parameters(model)
                step += 1
                b += 1
                n = int(next(iter(batch.values())).shape[0])
                seen += n
                add_finite(sums, counts, {"loss": float(loss.detach()), **parts})
                count += 1
                bar.set_postfix(loss=f"{float(loss.detach()):.4f}", lr=f"{lr:.2e}")
                if self.max_steps and step >= self.max_steps:
                    stopped = True
                    break
                minutes = cfg.train.checkpoint_minutes
                if minutes and time.monotonic() - last_save > 60 * minutes and b < n_batches and self.rank == 0:
                    self._save("last.pt", model, ema, optimizer, scaler, epoch, b, step, best)
                    last_save = time.monotonic()
            bar.close()
            seconds = time.perf_counter() - t0
            train_means, _ = self._reduce_sums(sums, counts)
            _, total_seen = self._reduce_mean({"n": 1.0}, float(seen))  # samples of all ranks
            epoch_done = b >= n_batches
            val = self.validate(ema.module if ema is not None else net, val_ds, epoch)
            row = {"epoch": epoch + (1 if epoch_done else b / n_batches), "step": step, "lr": lr,
                   "train_loss": train_means.get("loss", math.nan)}
            row.update({f"train_{k}": v for k, v in train_means.items() if k != "loss"})
            row["val_loss"] = val.get("loss", math.nan)
            row.update({f"val_{k}": v for k, v in val.items() if k != "loss"})
            row["seconds"] = round(seconds, 3)
            row["samples_per_s"] = round(total_seen / seconds, 4) if seconds > 0 else math.nan
            rows.append(row)
            next_epoch, next_skip = (epoch + 1, 0) if epoch_done else (epoch, b)
            score = val.get(select, math.nan)
            improved = math.isfinite(score) and score < best
            if improved:
                best = score
            if self.rank == 0:
                self._save("last.pt", model, ema, optimizer, scaler, next_epoch, next_skip, step, best)
                last_save = time.monotonic()
                if improved:
                    self._save("best.pt", model, ema, optimizer, scaler, next_epoch, next_skip, step, best)
                write_csv(self.out / "log.csv", rows)
                plot_curves(self.out / "curves.png", rows)
                if self.progress:
                    print(f"epoch {row['epoch']:.2f}: train {row['train_loss']:.4f} val {row['val_loss']:.4f} "
                          f"({row['samples_per_s']:.2f} samples/s)")
            epoch, skip = next_epoch, next_skip
            summary.update(steps=step, epochs_done=epoch, train_loss=row["train_loss"], val_loss=row["val_loss"],
                           samples_per_s=row["samples_per_s"])
        if self.world > 1:
            digests = [None] * self.world
            dist.all_gather_object(digests, state_digest(model))
            if self.rank == 0:
                atomic_write_bytes(self.out / "ddp_replicas.json", json.dumps({"digests": digests}).encode())
                if len(set(digests)) != 1:
                    print(f"warning: DDP replicas disagree: {digests}")
            summary["replica_digests"] = digests
        summary["digest"] = state_digest(model)
        self.model = ema.module if ema is not None else model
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
