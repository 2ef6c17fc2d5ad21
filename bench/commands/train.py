"""`reconbench train`: train a learned method (a training task a registered method
declares, bench.training.training_tasks), from a config or from a recipe.

    reconbench train --method volumefusion-stage1 --config volumefusion/cpu.yaml \\
        --dataset synthetic --out ckpt/stage1
    reconbench train --config recipes/atlas_cpu.yaml --out runs/atlas   # a shipped checkpoint's recipe, every stage
    torchrun --nproc_per_node=2 -m bench train ...      # DDP: gloo on CPU, nccl on CUDA
"""
from __future__ import annotations

from pathlib import Path


def add_arguments(p) -> None:
    from methods.precision import PRECISIONS

    p.add_argument("--method", default=None,
                   help="the training task (volumefusion-stage1, volumefusion, atlas or a plug-in's); a recipe names its own")
    p.add_argument("--config", default="volumefusion/cpu.yaml",
                   help="YAML config or recipe (a path, or a shipped config's name, methods/configs/, e.g. "
                        "recipes/atlas_cpu.yaml); default %(default)s")
    p.add_argument("--stage", default=None, help="a recipe: run only this stage (default: every stage, in order)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set train.epochs=4 (repeatable)")
    p.add_argument("--dataset", default="synthetic",
                   help="dataset name (synthetic, scannet, 7scenes, ...; synthetic-memory renders rooms in memory)")
    p.add_argument("--root", default=None, help="dataset root (real datasets)")
    p.add_argument("--data-dir", default=None, help="where the synthetic data lives")
    p.add_argument("--split-train", default="train")
    p.add_argument("--split-val", default="val")
    p.add_argument("--quick", action="store_true", help="synthetic: the small quick benchmark (synthetic-quick)")
    p.add_argument("--synthetic-config", default=None, metavar="PATH",
                   help="synthetic: the benchmark of this config (a path or a shipped name: synthetic/wide.yaml), "
                        "generated into <data-dir>/synthetic-<name>")
    p.add_argument("--scenes", type=int, default=0, help="scenes per split (0 = all)")
    p.add_argument("--max-frames", type=int, default=0, help="frames per scene (0 = all)")
    p.add_argument("--out", required=True, help="output folder: last.pt, best.pt, log.csv, config.yaml, curves.png")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many optimiser steps (0 = all epochs)")
    p.add_argument("--seed", type=int, default=None, help="overrides train.seed")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    p.add_argument("--precision", default=None, choices=PRECISIONS,
                   help="overrides train.precision: auto = bf16 where the CPU or GPU computes it fast, else fp32")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def _data_args(args, recipe_data: dict):
    """DataArgs from the command line; a recipe stage's `data` fills what the command line
    leaves at DataArgs's default (the options' defaults are DataArgs's)."""
    from bench.training import DataArgs

    given = {"dataset": args.dataset, "root": args.root, "split_train": args.split_train, "split_val": args.split_val,
             "scenes": args.scenes, "max_frames": args.max_frames, "synthetic_config": args.synthetic_config,
             "data_dir": args.data_dir}
    default = DataArgs()
    values = {k: (recipe_data.get(k, v) if v == getattr(default, k) else v) for k, v in given.items()}
    only_recipe = {k: v for k, v in recipe_data.items() if k not in given}  # mix, repeat, key_frames
    data = DataArgs.from_mapping({**only_recipe, **values})
    data.extra = {"quick": True} if args.quick else {}
    return data


def main(args) -> int:
    import torch

    from bench.commands.run import check_device
    from bench.results import check_writable_dir
    from bench.training import get_task
    from bench.training.loop import Trainer
    from bench.training.recipes import is_recipe, load_recipe, stage_config
    from methods.config import ConfigError, load_config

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
    recipe = load_recipe(args.config) if is_recipe(args.config) else None
    if recipe is not None:
        if args.method is not None and args.method != recipe.task:
            raise ConfigError(f"{recipe.path} trains {recipe.task!r}, not --method {args.method!r}")
        task_name = recipe.task
        stages = [recipe.stage(args.stage)] if args.stage else recipe.stages
    else:
        if args.method is None:
            raise ConfigError(f"--method is needed with {args.config} (a config, not a recipe)")
        if args.stage:
            raise ConfigError(f"--stage {args.stage}: {args.config} is a config, not a recipe")
        task_name, stages = args.method, [None]
    for stage in stages:
        task = get_task(task_name)
        if stage is None:
            cfg, out, data = load_config(task.config_cls, args.config, overrides), Path(args.out), _data_args(args, {})
        else:
            out = recipe.stage_out(args.out, stage)
            cfg, data = stage_config(recipe, stage, task.config_cls, args.out, overrides), _data_args(args, stage.data)
            if stage.init_from and not Path(cfg.train.init).is_file():
                raise FileNotFoundError(f"{recipe.path}: stage {stage.name} starts from {cfg.train.init}, which is "
                                        f"absent: run stage {stage.init_from} first (same --out)")
            print(f"{recipe.path}: stage {stage.name} -> {out}")
        trainer = Trainer(task, cfg, data, out, device=args.device, resume=args.resume, max_steps=args.max_steps,
                          progress=not args.no_progress)
        summary = trainer.run()
        if trainer.rank == 0:
            print(f"done: {summary['steps']} steps, {summary['epochs_done']} epochs; checkpoints in {out}")
    return 0
