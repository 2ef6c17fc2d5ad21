"""Synthetic benchmark speed: generator frames per second and GT preparation seconds per scene.

Writes `--scenes` scenes of the test split (default config, --quick or --config) into a temporary
folder, as `reconbench synth` does, timing the generator per frame (rendering colour and
depth, writing JPEG/PNG/pose files, the GT mesh's tessellation and visibility included),
then runs GT preparation (TSDF fusion at 4, 8 and 16 cm) on each scene through the
ScanNet reader, as `reconbench prepare` does. Nothing is kept.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("--scenes", type=int, default=3, help="test scenes to generate (default 3: one of each kind)")
    p.add_argument("--frames", type=int, default=None, help="key frames per scene (default: the config's)")
    p.add_argument("--quick", action="store_true", help="the quick benchmark's config (small images)")
    p.add_argument("--config", default=None, help="a synthetic config file (a path or a shipped name: synthetic/wide.yaml)")
    p.add_argument("--threads", type=int, default=None, help="torch/numpy threads (default: as set in the environment)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="synthetic config overrides")
    p.add_argument("--device", default="cpu", help="GT fusion device")


def main(args) -> int:
    import os

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    from bench.datasets import open_dataset
    from bench.gt import GTConfig, prepare_scene
    from bench.synthetic.config import load_synthetic_config, scene_name, scene_seed
    from bench.synthetic.writer import write_scene

    overrides = list(args.set) + [f"test_scenes={args.scenes}"]
    if args.frames:
        overrides.append(f"frames={args.frames}")
    cfg = load_synthetic_config(quick=args.quick, path=args.config, overrides=overrides)
    print(f"config: {args.config or ('quick' if args.quick else 'default')}; colour {cfg.color_hw[0]}x{cfg.color_hw[1]}, "
          f"depth {cfg.depth_hw[0]}x{cfg.depth_hw[1]}, GT ray grid {cfg.gt_ray_hw[0]}x{cfg.gt_ray_hw[1]}, "
          f"{cfg.frames} frames/scene{'; cameras per scene: ' + ', '.join(c.name for c in cfg.cameras) if cfg.cameras else ''}; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="reconbench-perf-") as tmp:
        root = Path(tmp)
        gen = []
        for i in range(args.scenes):
            name, kind = scene_name("test", i), cfg.kinds[i % len(cfg.kinds)]
            start = time.perf_counter()
            write_scene(root / "scans", name, scene_seed(cfg.seed, "test", i), cfg, kind)
            gen.append(time.perf_counter() - start)
            print(f"  generate {name} ({kind}): {gen[-1]:.2f} s, {cfg.frames / gen[-1]:.1f} frames/s")
        (root / "splits").mkdir()
        (root / "splits" / "test.txt").write_text("".join(scene_name("test", i) + "\n" for i in range(args.scenes)))
        prep = []
        for scene in open_dataset("synthetic", root=root, split="test"):
            start = time.perf_counter()
            prepare_scene(scene, root / "gt", GTConfig(), device=args.device)
            prep.append(time.perf_counter() - start)
            print(f"  prepare {scene.name}: {prep[-1]:.2f} s")
    frames = cfg.frames * args.scenes
    print(f"generator: {frames / sum(gen):.1f} frames/s ({sum(gen) / args.scenes:.1f} s per scene of {cfg.frames} frames)")
    print(f"GT preparation: {sum(prep) / len(prep):.2f} s per scene (4, 8, 16 cm, {cfg.frames} frames)")
    return 0
