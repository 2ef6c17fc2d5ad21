"""frames: CPU seconds per key frame of each method at real image sizes.

For each --sizes entry a synthetic room is rendered at that size (colour and depth, as a
TUM or ScanNet capture delivers them; --frames key frames), and each method reconstructs
it once: the CPU seconds of its `reconstruct` (every thread counted, so the figure does
not depend on what else shares the cores) and the wall seconds, both per key frame.
Each method gets its own copy of the scene, so no method reuses another's work.
"""
from __future__ import annotations

import dataclasses
import time

from bench.perf.capture import add_method_arguments, load_methods, method_names, parse_sizes, synthetic_scene


def add_arguments(p) -> None:
    p.add_argument("--sizes", default="480x640,360x540", help="HEIGHTxWIDTH list (default 480x640,360x540)")
    p.add_argument("--frames", type=int, default=20, help="key frames of the synthetic room (default 20)")
    add_method_arguments(p)


def time_reconstruct(method, scene) -> tuple[float, float, object]:
    """(CPU seconds, wall seconds, Reconstruction) of one `reconstruct`."""
    cpu, wall = time.process_time(), time.perf_counter()
    rec = method.reconstruct(scene, progress=False)
    return time.process_time() - cpu, time.perf_counter() - wall, rec


def main(args) -> int:
    import torch

    if args.frames < 2:
        raise ValueError(f"--frames must be at least 2 (a reference and a neighbour), got {args.frames}")
    torch.set_num_threads(args.threads)
    sizes = parse_sizes(args.sizes)
    methods = load_methods(method_names(args.methods), args.device, args.precision)
    print(f"CPU s per key frame ({args.frames} key frames, {args.threads} threads, device {args.device}; "
          "wall s in brackets)")
    print(f"{'method':<26}" + "".join(f"{f'{h}x{w}':>22}" for h, w in sizes))
    rows = {m.display_name: [] for m in methods}
    for hw in sizes:
        rendered = synthetic_scene(hw, args.frames, args.seed)
        for method in methods:
            scene = dataclasses.replace(rendered)  # the same frames in a scene object of its own
            cpu, wall, rec = time_reconstruct(method, scene)
            faces = 0 if rec.mesh is None else len(rec.mesh.faces)
            rows[method.display_name].append(f"{cpu / len(scene):.3f} ({wall / len(scene):.3f}){'' if faces else ' !'}")
    for name, cells in rows.items():
        print(f"{name:<26}" + "".join(f"{c:>22}" for c in cells))
    print("(! = no surface: a method without a trained checkpoint still costs what it would)")
    return 0
