"""posedconv: PosedConv over N views against one Conv3d and against N separate Conv3d calls.

The views are real frusta: cameras of a synthetic room's trajectory (bench.synthetic)
looking into a volume of the given size at the given voxel size, features random inside
each frustum and zero outside (as stage 2 back-projects them). Reports, per N: seconds of
one Conv3d C -> C on the whole volume, of N full Conv3d calls with the rotated kernels (the
naive PosedConv), of PosedConv (per-view frustum box, one accumulator), their ratios, and
peak memory growth when views are produced one at a time (as Stage2Net does).
"""
from __future__ import annotations

import time

import numpy as np
import torch

from geometry.camera import look_at


def add_arguments(p) -> None:
    p.add_argument("--channels", type=int, default=32, help="C_in = C_out (paper: C = 32)")
    p.add_argument("--views", default="1,5,15", help="comma-separated N (paper: 15 references per volume)")
    p.add_argument("--volume", default="64,40,64", help="X,Y,Z voxels (default: the cpu config's training volume)")
    p.add_argument("--voxel-size", type=float, default=0.08)
    p.add_argument("--rotation", default="discrete", choices=["discrete", "interp", "none"])
    p.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    p.add_argument("--backward", action="store_true", help="time forward + backward")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--precision", default="fp32,auto",
                   help="comma-separated precisions, one table each (fp32, bf16, fp16, auto); default %(default)s")


def intrinsics(hw) -> np.ndarray:
    """A ScanNet-like field of view (about 58 degrees across) at resolution hw."""
    h, w = hw
    f = 0.9 * w
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


def cameras_into(shape, voxel_size: float, n: int, seed: int, hw=(24, 32)):
    """n cam_to_world poses looking into the volume as a training sample's references do:
    each 1.5 m from a point near the volume's centre, turned like a hand-held camera
    (any heading, pitch within +-0.3 rad), plus K at hw."""
    extent = np.asarray(shape) * voxel_size
    centre = extent / 2
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        yaw, pitch = rng.uniform(0, 2 * np.pi), rng.uniform(-0.3, 0.3)
        fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(pitch), np.sin(yaw) * np.cos(pitch)])
        target = centre + rng.uniform(-0.25, 0.25, 3) * extent
        poses.append(look_at(target - 1.5 * fwd, target, up=(0.0, -1.0, 0.0)))
    return np.stack(poses), intrinsics(hw), hw


def _timed(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(args) -> int:
    from methods.precision import autocast, resolve_precision
    from methods.volumefusion.posed_conv import PosedConv
    from methods.volumetric.grid import VoxelGrid, project_voxels

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    dev = torch.device(args.device)
    shape = tuple(int(s) for s in args.volume.split(","))
    ns = [int(n) for n in args.views.split(",")]
    C = args.channels
    grid = VoxelGrid((0.0, 0.0, 0.0), args.voxel_size, shape)
    poses, K, hw = cameras_into(shape, args.voxel_size, max(ns), args.seed)
    masks = [project_voxels(grid, torch.tensor(K, device=dev), torch.tensor(T, device=dev), hw)[1] for T in poses]
    layer = PosedConv(C, C, 3, args.rotation).to(dev)
    x_full = torch.randn(1, C, *shape, device=dev)

    def view(n):  # V_n: features inside the frustum, zero outside
        return torch.randn(C, *shape, device=dev) * masks[n]

    for requested in args.precision.split(","):
        table(args, resolve_precision(requested.strip(), dev), autocast, layer, x_full, poses, masks, view)
    return 0


def table(args, precision, autocast, layer, x_full, poses, masks, view) -> None:
    """One table: the timings with the forward pass in `precision`."""
    from bench.runner import PeakMemory
    from methods.volumetric.conv3d import conv3d

    shape, dev, C = tuple(x_full.shape[2:]), x_full.device, x_full.shape[1]
    ns = [int(n) for n in args.views.split(",")]

    def run(fn):
        if args.backward:
            def go():
                layer.zero_grad()
                with autocast(dev, precision):
                    out = fn()
                out.float().sum().backward()
            return go
        def go():
            with torch.no_grad(), autocast(dev, precision):
                fn()
        return go

    w = layer.weight
    if args.backward:
        x_full.requires_grad_(False)
    # the fastest single Conv3d here (a batch-of-one volume on CPU otherwise takes PyTorch's slow path)
    t_one = _timed(run(lambda: conv3d(x_full, w, padding=1)), args.repeats)
    mode = "fwd+bwd" if args.backward else "fwd"
    print(f"PosedConv benchmark ({mode}, {precision}): C = {C}, volume {shape} at {args.voxel_size} m, "
          f"rotation {args.rotation}, {args.threads} threads, device {args.device}")
    print(f"one Conv3d {C}->{C} on the whole volume: {t_one * 1000:.0f} ms")
    print("N  frustum%  N x Conv3d (ms, ratio)  PosedConv (ms, ratio)  PosedConv peak MB")
    for n in ns:
        vols = [view(i) for i in range(n)]
        R = torch.tensor(poses[:n, :3, :3])
        covered = float(torch.stack([m.float().mean() for m in masks[:n]]).mean())

        def naive():
            K_rot = layer.rotated_kernels(R)
            return sum(conv3d(v.unsqueeze(0), K_rot[i], padding=1) for i, v in enumerate(vols)) / n

        def posed():
            return layer.accumulate(vols, layer.rotated_kernels(R), supports=masks[:n]) / n

        t_naive = _timed(run(naive), args.repeats)
        t_posed = _timed(run(posed), args.repeats)
        vols.clear()  # free the views before the lazy pass

        def lazy():  # views produced one at a time, as Stage2Net.unified_volume does
            K_rot = layer.rotated_kernels(R)
            acc = None
            for i in range(n):
                acc = layer.accumulate([view(i)], K_rot[i : i + 1], acc, [masks[i]])
            return acc

        with PeakMemory(args.device) as pm:
            run(lazy)()
        print(f"{n:<2} {100 * covered:7.1f}   {t_naive * 1000:8.0f} ({t_naive / t_one:4.1f}x)        "
              f"{t_posed * 1000:8.0f} ({t_posed / t_one:4.1f}x)        {pm.peak_mb:8.1f}")
