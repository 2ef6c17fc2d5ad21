"""What the per-frame perf targets share: `--sizes` and `--methods`, synthetic scenes at a
size, and synthetic captures written in TUM's layout (rgb.txt, depth.txt,
groundtruth.txt, rgb/, depth/) that `--dataset tum` reads as it reads a real sequence.

A long capture renders `unique` views of a synthetic room and walks back and forth over
them at 30 Hz (0, 1, ..., u-1, u-2, ..., 1, 0, 1, ..., each for `dwell` frames, as a camera
stays near a key frame for several frames): every frame is a real TUM frame
(its own timestamp, pose and lines in the lists) whose PNGs are shared with the frames at
the same pose, so 3000 frames cost the disk and the time of `unique`.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

FRAME_RATE_HZ = 30.0  # TUM's Kinect streams
DEPTH_UNITS_PER_M = 5000.0  # TUM's depth PNGs (bench.datasets.tum)
SEQUENCE = "rgbd_dataset_synthetic_perf"  # no freiburg camera in the name: the calibration file gives K


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """'480x640,360x540' (height x width) -> [(480, 640), (360, 540)]."""
    sizes = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        try:
            h, w = (int(x) for x in part.lower().split("x"))
        except ValueError:
            raise ValueError(f"--sizes {text!r}: each size is HEIGHTxWIDTH, e.g. 480x640") from None
        if h < 16 or w < 16:
            raise ValueError(f"--sizes {text!r}: {part} is smaller than 16 x 16")
        sizes.append((h, w))
    if not sizes:
        raise ValueError("--sizes is empty")
    return sizes


def add_method_arguments(p, threads: int = 1) -> None:
    from methods.precision import PRECISIONS

    p.add_argument("--methods", default=None, help="comma-separated methods (default: every one that runs here)")
    p.add_argument("--threads", type=int, default=threads, help=f"torch threads (default {threads})")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="auto", choices=PRECISIONS,
                   help="learned methods' precision, as run's (default auto)")
    p.add_argument("--seed", type=int, default=1000, help="synthetic room seed (test rooms start at 1000)")


def method_names(text: str | None) -> list[str] | None:
    return [n.strip() for n in text.split(",") if n.strip()] if text else None


def load_methods(names: list[str] | None, device: str, precision: str = "auto") -> list:
    """The methods as `reconbench run` loads them (default checkpoints, `precision`);
    the ones that cannot run here are named on one line each."""
    import sys

    from bench.commands.run import select_methods

    methods, skipped, _ = select_methods(names, device, {}, precision, {}, {})
    for line in skipped:
        print(f"skipped {line}", file=sys.stderr)
    if not methods:
        raise ValueError("no method can run here" + (" (why: the lines above)" if skipped else ""))
    return methods


def synthetic_scene(hw: tuple[int, int], frames: int, seed: int):
    """A rendered synthetic room: `frames` frames, colour and depth at hw (as a TUM capture)."""
    from bench.synthetic import make_scene

    return make_scene(seed=seed, n_frames=frames, hw=hw, depth_hw=hw)


def walk(frames: int, unique: int, dwell: int = 1) -> list[int]:
    """The view of each frame when `frames` frames walk back and forth over `unique` views,
    `dwell` frames at each (the views are key frames apart: a 30 Hz camera moving 0.3 m/s
    spends about 10 frames between two)."""
    if unique < 2:
        return [0] * frames
    period = 2 * (unique - 1)
    steps = [k // dwell % period for k in range(frames)]
    return [s if s < unique else period - s for s in steps]


def write_tum_capture(root: str | Path, hw: tuple[int, int], frames: int, seed: int, unique: int = 60, views=None,
                      dwell: int = 1):
    """A synthetic capture of `frames` frames at hw in TUM's layout under root/SEQUENCE;
    returns (root, the calibration file for `--calibration`, the synthetic scene of its
    `unique` views, whose GT mesh is the capture's). `views`: those views already
    rendered (synthetic_scene at hw), the first `unique` of them used; `dwell`: frames
    at each view (`walk`)."""
    from PIL import Image
    from scipy.spatial.transform import Rotation

    root = Path(root)
    d = root / SEQUENCE
    (d / "rgb").mkdir(parents=True, exist_ok=True)
    (d / "depth").mkdir(exist_ok=True)
    n_views = min(unique, frames)
    if views is None or len(views) < n_views:
        views = synthetic_scene(hw, n_views, seed)
    views = views.subset(range(n_views))
    for i in range(len(views)):
        f = views.frame(i)
        Image.fromarray(f.color).save(d / "rgb" / f"{i:05d}.png")
        depth = np.round(np.nan_to_num(f.depth) * DEPTH_UNITS_PER_M).clip(0, 65535).astype(np.uint16)
        Image.fromarray(depth).save(d / "depth" / f"{i:05d}.png")
    rgb, dep, gt = ["# color images"], ["# depth maps"], ["# timestamp tx ty tz qx qy qz qw"]
    t0 = time.time() // 1
    for k, i in enumerate(walk(frames, len(views), dwell)):
        t = t0 + k / FRAME_RATE_HZ
        rgb.append(f"{t:.6f} rgb/{i:05d}.png")
        dep.append(f"{t:.6f} depth/{i:05d}.png")
        pose = views.poses[i]
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()
        gt.append(f"{t:.6f} " + " ".join(f"{v:.9f}" for v in (*pose[:3, 3], *q)))
    for name, lines in (("rgb.txt", rgb), ("depth.txt", dep), ("groundtruth.txt", gt)):
        (d / name).write_text("\n".join(lines) + "\n")
    K = views.K_color
    calibration = root / "calibration.txt"
    calibration.write_text(" ".join(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])) + "\n")
    return root, calibration, views


def read_capture(root: str | Path, calibration: str | Path, key_frames: str = "default"):
    """The capture's scene as `reconbench run --dataset tum` reads it (its key frames)."""
    from bench.datasets import open_dataset

    dataset = open_dataset("tum", root, calibration=calibration, key_frames=key_frames)
    return dataset.load_scene(SEQUENCE)
