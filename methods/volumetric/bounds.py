"""The test-time grid of a scene: the box of its cameras and its predicted depth (never
GT), or of the cameras' frusta where there is no depth (Atlas), capped at the test volume."""
from __future__ import annotations

import numpy as np

from geometry.tsdf import bounds_from_depths
from methods.volumetric.grid import VoxelGrid


def scene_grid(
    cam_to_world: np.ndarray,
    depths: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    voxel_size: float,
    margin_m: float,
    depth_max: float,
    max_shape: tuple[int, int, int] | None = None,
) -> VoxelGrid:
    """The test-time grid from the cameras (N x 4 x 4) and the PREDICTED depths
    ((depth_m, K, cam_to_world) triples), never from GT: the box of the depth points
    (0.5 / 99.5 % quantiles, as geometry.tsdf.bounds_from_depths) and the camera centres,
    grown by margin_m, snapped to the voxel lattice. max_shape, when given, caps the
    voxel count per axis around the box centre (the paper's fixed test volume)."""
    centres = np.asarray(cam_to_world)[:, :3, 3]
    try:
        b = bounds_from_depths(depths, depth_max, margin=margin_m)
        lo, hi = np.minimum(b[0], centres.min(0) - margin_m), np.maximum(b[1], centres.max(0) + margin_m)
    except ValueError:  # no valid predicted depth at all: the cameras' box only
        lo, hi = centres.min(0) - margin_m, centres.max(0) + margin_m
    lo = np.floor(lo / voxel_size) * voxel_size
    shape = np.maximum(np.ceil((hi - lo) / voxel_size).astype(np.int64) + 1, 1)
    if max_shape is not None and max(max_shape) > 0:
        cap = np.asarray(max_shape, dtype=np.int64)
        extra = np.maximum(shape - cap, 0)
        lo = lo + (extra // 2) * voxel_size
        shape = np.minimum(shape, cap)
    return VoxelGrid(tuple(float(x) for x in lo), float(voxel_size), tuple(int(s) for s in shape))


def frustum_grid(cam_to_world: np.ndarray, K: np.ndarray, hw: tuple[int, int], volume) -> VoxelGrid:
    """A grid without depth: the cameras' frusta (V x 4 x 4 cam_to_world, V x 3 x 3 K at
    hw) to volume.depth_max, capped at volume.test_volume (a VolumeConfig)."""
    h, w = hw
    depths = []
    for T, k in zip(cam_to_world, K):
        d = np.zeros((h, w), np.float32)
        d[:: max(h // 8, 1), :: max(w // 8, 1)] = volume.depth_max * 0.999
        depths.append((d, k, T))
    return scene_grid(cam_to_world, depths, volume.voxel_size, volume.bounds_margin, volume.depth_max, volume.test_volume)
