"""inference: VolumeFusion / Atlas test-time speed and peak memory (chunked stage 2).

Two measurements:
- `scene`: the whole method (`reconstruct`) on a synthetic test room, with a checkpoint
  (--checkpoint) or freshly initialised weights (same cost; the surfaces are then noise).
- `volume`: stage 2 alone on a grid of --volume voxels (default: the paper's 416 x 128 x
  416 at 4 cm) seen by cameras spread over its floor, and again on a grid of twice its
  area (x and z scaled by sqrt 2), to show that peak memory stays flat: it is bounded by
  the chunk, not the scene. --max-chunks runs only that many chunks (central ones, which
  cameras see) and extrapolates the time to all of them, saying so.
"""
from __future__ import annotations

import math
import time

import numpy as np
import torch


def add_arguments(p) -> None:
    p.add_argument("what", nargs="?", default="both", choices=["scene", "volume", "both"])
    p.add_argument("--config", default="volumefusion/cpu.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--method", default="volumefusion", help="volumefusion[:variant] or atlas (scene measurement)")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--frames", type=int, default=50, help="key frames of the synthetic test room (the benchmark's 50)")
    p.add_argument("--seed", type=int, default=1000, help="synthetic room seed (test rooms start at 1000)")
    p.add_argument("--volume", default=None, help="X,Y,Z of the stage-2 grid (default: the config's test_volume)")
    p.add_argument("--views", type=int, default=60, help="cameras over the stage-2 grid")
    p.add_argument("--max-chunks", type=int, default=0, help="run at most this many chunks and extrapolate (0 = all)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")


def _fresh_checkpoint(method_name: str, cfg, path):
    """A checkpoint of freshly initialised weights (timing without a trained model)."""
    from dataclasses import asdict

    from bench.training import get_task
    from methods.checkpoint import save_checkpoint
    from methods.config import load_config

    task = "atlas" if method_name.startswith("atlas") else "volumefusion"
    cfg = load_config(get_task(task).config_cls, cfg)  # Atlas reads a VolumeFusion config in its own layout
    torch.manual_seed(0)
    model = get_task(task).build_model(cfg)
    save_checkpoint(path, task=task, config=asdict(cfg), model=model.state_dict())
    return path


def measure_scene(args, cfg) -> None:
    import tempfile

    from bench.runner import PeakMemory
    from bench.synthetic import make_scene
    from methods.base import load_method

    # as the built-in benchmark's scenes: colour 480 x 640, depth 240 x 320
    scene = make_scene(seed=args.seed, n_frames=args.frames, hw=(480, 640), depth_hw=(240, 320))
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = args.checkpoint or _fresh_checkpoint(args.method, cfg, f"{tmp}/fresh.pt")
        method = load_method(args.method, device=args.device, checkpoint=str(ckpt), config=cfg)
        with PeakMemory(args.device) as pm:
            t = time.perf_counter()
            rec = method.reconstruct(scene, progress=False)
            dt = time.perf_counter() - t
    trained = "checkpoint" if args.checkpoint else "fresh weights"
    print(f"scene: {args.method} ({trained}) on synthetic room {args.seed}, {len(scene)} frames: {dt:.1f} s, "
          f"peak +{pm.peak_mb:.0f} MB RSS, grid {rec.info.get('grid')} at {rec.info.get('voxel_size')} m, "
          f"{len(rec.mesh.faces) if rec.mesh is not None else 0} faces")


def stage2_on_grid(cfg, shape, n_views: int, max_chunks: int, device: str):
    """(seconds, extrapolated?, chunks run, chunks total, peak MB) of Stage2Net.infer-like
    chunked inference on a grid of `shape` with random features."""
    from bench.runner import PeakMemory
    from bench.perf.posedconv import intrinsics, look_at
    from methods.volumefusion.stage2 import Stage2Net
    from methods.volumetric.chunks import chunks
    from methods.volumetric.grid import VoxelGrid

    s1, s2 = cfg.stage1, cfg.stage2
    torch.manual_seed(0)
    net = Stage2Net(s2, s1.feature_channels).to(device).eval()
    h, w = s1.image_height // s1.feature_stride, s1.image_width // s1.feature_stride
    grid = VoxelGrid((0.0, 0.0, 0.0), s2.voxel_size, tuple(shape))
    extent = np.asarray(shape) * s2.voxel_size
    rng = np.random.default_rng(0)
    poses = []
    for _ in range(n_views):  # eye height 1.5 m above the floor (y down), looking around
        eye = np.array([rng.uniform(0.1, 0.9) * extent[0], extent[1] - 1.5, rng.uniform(0.1, 0.9) * extent[2]])
        yaw = rng.uniform(0, 2 * np.pi)
        poses.append(look_at(eye, eye + np.array([np.cos(yaw), 0.2, np.sin(yaw)])))
    T = torch.tensor(np.stack(poses), device=device, dtype=torch.float32)
    K = torch.tensor(intrinsics((h, w)), device=device, dtype=torch.float32).expand(n_views, 3, 3).contiguous()
    feats = torch.randn(n_views, s1.feature_channels, h, w, device=device)
    depths = torch.full((n_views, h, w), 2.0, device=device)
    all_chunks = chunks(grid.shape, s2.chunk_voxels, s2.chunk_overlap)
    mid = len(all_chunks) // 2  # central chunks: inside the cameras' area, never the empty border
    run = all_chunks[mid : mid + max_chunks] if max_chunks else all_chunks
    with PeakMemory(device) as pm:
        t = time.perf_counter()
        net.infer(feats, K, T, depths, grid, run)
        dt = time.perf_counter() - t
    scale = len(all_chunks) / len(run)
    return dt * scale, scale > 1, len(run), len(all_chunks), pm.peak_mb


def measure_volume(args, cfg) -> None:
    shape = tuple(int(s) for s in args.volume.split(",")) if args.volume else tuple(cfg.stage2.test_volume)
    s = math.sqrt(2)
    double = (int(round(shape[0] * s)), shape[1], int(round(shape[2] * s)))
    for label, sh in (("grid", shape), ("twice the area", double)):
        dt, extrap, k, total, peak = stage2_on_grid(cfg, sh, args.views, args.max_chunks, args.device)
        note = f" (extrapolated from {k} of {total} chunks)" if extrap else f" ({total} chunks)"
        print(f"volume: stage 2 on {label} {sh} at {cfg.stage2.voxel_size} m, {args.views} views, chunk "
              f"{cfg.stage2.chunk_voxels}/{cfg.stage2.chunk_overlap}: {dt:.1f} s{note}, peak +{peak:.0f} MB RSS")


def main(args) -> int:
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig

    torch.set_num_threads(args.threads)
    cfg = load_config(VolumeFusionConfig, args.config, args.overrides)
    if args.what in ("scene", "both"):
        measure_scene(args, cfg)
    if args.what in ("volume", "both"):
        measure_volume(args, cfg)
    return 0
