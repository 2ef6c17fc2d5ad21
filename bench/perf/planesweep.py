"""Plane-sweep stereo speed: seconds per reference frame (target under 0.5 s at 120 x 160, D = 48, two cores).

Times `sweep_reference` (warp, ZNCC, aggregation, WTA + refinement) on a rendered
synthetic room at the stereo config's resolution, each reference with its selected
neighbours, after one warm-up frame; then the geometric-consistency pass separately.
"""
from __future__ import annotations

import time

import numpy as np

TARGET_S = 0.5  # seconds per reference frame at 120 x 160, D = 48 (issue 5)


def add_arguments(p) -> None:
    p.add_argument("--frames", type=int, default=12, help="reference frames timed (default 12)")
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--planes", type=int, default=48, help="D (default 48, Sec. 3.1)")
    p.add_argument("--neighbours", type=int, default=None, help="neighbours per reference (default: the config's)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2: the target's two cores)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)


def main(args) -> int:
    import torch

    from bench.synthetic import make_scene
    from methods.stereo.zncc import StereoConfig, consistency_count, select_neighbours, sweep_reference, to_gray

    torch.set_num_threads(args.threads)
    cfg = StereoConfig(height=args.height, width=args.width, num_planes=args.planes)
    if args.neighbours is not None:
        cfg.num_neighbours = args.neighbours
    hw = (args.height, args.width)
    scene = make_scene(seed=args.seed, n_frames=args.frames + 1, hw=hw)
    imgs, K = {}, None
    for i in range(len(scene)):
        color, K = scene.frame(i).color_at(hw)
        imgs[i] = to_gray(color).to(args.device)
    Kt = torch.from_numpy(K)
    depths, times, cpu, counts = {}, [], [], []
    with torch.no_grad():
        for i in [0] + list(range(len(scene))):  # frame 0 twice: the first run warms up
            nb = select_neighbours(scene.poses, i, cfg)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            t, c = time.perf_counter(), time.process_time()
            depths[i], _ = sweep_reference(imgs[i], Kt, scene.poses[i], [imgs[j] for j in nb], [scene.poses[j] for j in nb], cfg)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            counts.append(len(nb))
        times, cpu, counts = times[1:], cpu[1:], counts[1:]
        t = time.perf_counter()
        for i in range(len(scene)):
            nb = select_neighbours(scene.poses, i, cfg)
            consistency_count(depths[i], Kt, scene.poses[i], [depths[j] for j in nb], [scene.poses[j] for j in nb], cfg)
        check = (time.perf_counter() - t) / len(scene)
    per = float(np.median(times))
    print(f"plane sweep {hw[0]}x{hw[1]}, D={cfg.num_planes}, window {cfg.window}, "
          f"{np.mean(counts):.1f} neighbours/ref, {args.threads} threads, device {args.device}")
    print(f"  sweep: {per:.3f} s per reference frame (median of {len(times)}; mean {np.mean(times):.3f}, max {np.max(times):.3f})")
    print(f"  sweep CPU time: {np.median(cpu):.3f} CPU-s per frame (wall on an idle machine ~ CPU-s / threads; "
          f"a wall time far above that means other processes share the cores)")
    print(f"  geometric check: {check:.3f} s per frame")
    print(f"  total {per + check:.3f} s per frame; target < {TARGET_S} s: {'met' if per + check < TARGET_S else 'NOT met'}")
    return 0
