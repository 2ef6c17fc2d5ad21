"""`reconbench train`: train a learned method (a task of bench.training.TASKS).

    reconbench train --method volumefusion-stage1 --config volumefusion/cpu.yaml \\
        --dataset synthetic --out ckpt/stage1
    torchrun --nproc_per_node=2 -m bench train ...      # DDP: gloo on CPU, nccl on CUDA
"""
from __future__ import annotations

from pathlib import Path


def add_arguments(p) -> None:
    from bench.training import TASKS

    p.add_argument("--method", required=True, choices=sorted(TASKS), help="what to train")
    p.add_argument("--config", default="volumefusion/cpu.yaml",
                   help="YAML config (a path, or a shipped config's name, methods/configs/); default %(default)s")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set train.epochs=4 (repeatable)")
    p.add_argument("--dataset", default="synthetic",
                   help="dataset name (synthetic, scannet, 7scenes, ...; synthetic-memory renders rooms in memory)")
    p.add_argument("--root", default=None, help="dataset root (real datasets)")
    p.add_argument("--data-dir", default=None, help="where the synthetic data lives")
    p.add_argument("--split-train", default="train")
    p.add_argument("--split-val", default="val")
    p.add_argument("--quick", action="store_true", help="synthetic: the small quick benchmark (synthetic-quick)")
    p.add_argument("--scenes", type=int, default=0, help="scenes per split (0 = all)")
    p.add_argument("--max-frames", type=int, default=0, help="frames per scene (0 = all)")
    p.add_argument("--out", required=True, help="output folder: last.pt, best.pt, log.csv, config.yaml, curves.png")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many optimiser steps (0 = all epochs)")
    p.add_argument("--seed", type=int, default=None, help="overrides train.seed")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    p.add_argument("--precision", default=None, choices=("auto", "fp32", "bf16", "fp16"),
                   help="overrides train.precision: auto = bf16 where the CPU or GPU computes it fast, else fp32")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def main(args) -> int:
    import torch

    from methods.config import load_config
    from bench.training import DataArgs, get_task
    from bench.training.loop import Trainer
    from methods.volumefusion.config import VolumeFusionConfig

    from bench.commands.run import check_device
    from bench.results import check_writable_dir

    # before any work: `cuda` without CUDA, a typo, an OUT that cannot be written are refused here
    check_device(args.device)
    check_writable_dir(args.out)
    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"train.seed={args.seed}")
    if args.precision is not None:
        overrides.append(f"train.precision={args.precision}")
    cfg = load_config(VolumeFusionConfig, args.config, overrides)
    data = DataArgs(dataset=args.dataset, root=args.root, split_train=args.split_train, split_val=args.split_val,
                    data_dir=args.data_dir, scenes=args.scenes, max_frames=args.max_frames,
                    extra={"quick": True} if args.quick else {})
    trainer = Trainer(get_task(args.method), cfg, data, Path(args.out), device=args.device, resume=args.resume,
                      max_steps=args.max_steps, progress=not args.no_progress)
    summary = trainer.run()
    if trainer.rank == 0:
        print(f"done: {summary['steps']} steps, {summary['epochs_done']} epochs; checkpoints in {args.out}")
    return 0
