"""Voxel grids for stage 2: per-view feature back-projection, the depth embedding, scene
bounds from the cameras and predicted depth, and overlapping chunks.

A grid is `VoxelGrid(origin, voxel_size, shape)`: origin = world xyz (m) of voxel (0, 0, 0)'s
centre, index order x, y, z, as `geometry.types.TSDFVolume`. Torch functions take the
camera as K (3x3, at the feature / depth map's resolution, OpenCV pixel centres) and
cam_to_world (4x4), and work on any device.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from geometry.camera import camera_to_pixels, normalize_pixels, pixels_to_camera
from geometry.tsdf import bounds_from_depths


@dataclass(frozen=True)
class VoxelGrid:
    origin: tuple[float, float, float]
    voxel_size: float
    shape: tuple[int, int, int]

    def centres(self, device="cpu", dtype=torch.float32) -> torch.Tensor:
        """World xyz of every voxel centre: X x Y x Z x 3."""
        axes = [torch.arange(n, device=device, dtype=torch.float64) for n in self.shape]
        idx = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
        o = torch.tensor(self.origin, device=device, dtype=torch.float64)
        return (o + idx * self.voxel_size).to(dtype)

    def sub(self, box: tuple[slice, slice, slice]) -> "VoxelGrid":
        """The grid of an index box (slices with explicit start and stop)."""
        o = tuple(float(self.origin[a] + box[a].start * self.voxel_size) for a in range(3))
        return VoxelGrid(o, self.voxel_size, tuple(int(box[a].stop - box[a].start) for a in range(3)))


def project_voxels(grid: VoxelGrid, K: torch.Tensor, cam_to_world: torch.Tensor, hw: tuple[int, int], max_depth: float = 0.0):
    """Pixel coordinates (X x Y x Z x 2, OpenCV centres) of the voxel centres in one camera
    and the frustum mask (X x Y x Z bool): in front of the camera, inside the image
    (-0.5 <= u < w - 0.5, likewise v) and, when max_depth > 0, no deeper than it."""
    device = K.device
    pts = grid.centres(device, torch.float32 if K.dtype != torch.float64 else torch.float64)
    world_to_cam = torch.linalg.inv(cam_to_world.to(pts.dtype))
    pc = pts @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    z = pc[..., 2]
    zs = z.clamp(min=1e-6)
    u, v = camera_to_pixels(pc[..., 0], pc[..., 1], zs, K.to(pts.dtype))
    h, w = hw
    valid = (z > 1e-6) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
    if max_depth > 0:
        valid &= z <= max_depth
    return torch.stack([u, v], dim=-1), valid


def views_seeing(grid: VoxelGrid, K: torch.Tensor, cam_to_world: torch.Tensor, hw: tuple[int, int],
                 max_depth: float = 0.0) -> list[int]:
    """Indices of the views (K: V x 3 x 3, cam_to_world: V x 4 x 4) whose frustum holds
    some voxel of `grid`, tested on the grid at half resolution (cheap, and a chunk's
    corners are never all a view sees)."""
    coarse = VoxelGrid(grid.origin, 2 * grid.voxel_size, tuple(max((s + 1) // 2, 1) for s in grid.shape))
    return [n for n in range(K.shape[0]) if bool(project_voxels(coarse, K[n], cam_to_world[n], hw, max_depth)[1].any())]


def backproject_features(features: torch.Tensor, K: torch.Tensor, cam_to_world: torch.Tensor, grid: VoxelGrid, max_depth: float = 0.0):
    """Feature volume V^F_n of one view: each voxel samples the C x h x w feature map
    bilinearly at its projection; zero outside the frustum or behind the camera.

    Returns (volume C x X x Y x Z, frustum mask X x Y x Z bool). Differentiable in the
    features."""
    c, h, w = features.shape
    uv, valid = project_voxels(grid, K, cam_to_world, (h, w), max_depth)
    work = torch.promote_types(features.dtype, torch.float32)  # never a bf16 sample grid
    g = normalize_pixels(uv.reshape(1, 1, -1, 2), h, w).to(work)
    sampled = F.grid_sample(features.unsqueeze(0).to(work), g, mode="bilinear", padding_mode="border",
                            align_corners=False).to(features.dtype)
    vol = sampled.reshape(c, *grid.shape) * valid.to(features.dtype)
    return vol, valid


def depth_hits(depth_m: torch.Tensor, K: torch.Tensor, cam_to_world: torch.Tensor, grid: VoxelGrid, splat: str = "hard") -> torch.Tensor:
    """X x Y x Z hits of one view's depth map (h x w metres, 0 = invalid).

    `hard` (the paper): 1 in every voxel that contains a back-projected depth point, else
    0 (a voxel counts once per view however many pixels land in it). `trilinear` (option):
    each point spreads weight 1 over its 8 surrounding voxel centres, the view's sum
    clamped to at most 1 per voxel; differentiable in the depth."""
    h, w = depth_m.shape
    dtype = torch.float64 if depth_m.dtype == torch.float64 else torch.float32
    v, u = torch.meshgrid(
        torch.arange(h, device=depth_m.device, dtype=dtype), torch.arange(w, device=depth_m.device, dtype=dtype), indexing="ij"
    )
    ok = depth_m > 0
    z = depth_m[ok].to(dtype)
    Kd, T = K.to(dtype), cam_to_world.to(dtype)
    pc = torch.stack([*pixels_to_camera(u[ok], v[ok], z, Kd), z], dim=-1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    origin = torch.tensor(grid.origin, device=depth_m.device, dtype=dtype)
    f = (pw - origin) / grid.voxel_size  # continuous voxel index
    shape = torch.tensor(grid.shape, device=depth_m.device)
    X, Y, Z = grid.shape
    out = torch.zeros(X * Y * Z, device=depth_m.device, dtype=depth_m.dtype)
    if splat == "hard":
        idx = torch.round(f).long()
        inside = ((idx >= 0) & (idx < shape)).all(dim=-1)
        idx = idx[inside]
        out[(idx[:, 0] * Y + idx[:, 1]) * Z + idx[:, 2]] = 1.0
        return out.reshape(X, Y, Z)
    if splat != "trilinear":
        raise ValueError(f"depth_splat must be 'hard' or 'trilinear', got {splat!r}")
    lo = torch.floor(f.detach()).long()
    frac = f - lo.to(f.dtype)
    for corner in range(8):
        bits = torch.tensor([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1], device=f.device)
        idx = lo + bits
        wgt = torch.where(bits.bool(), frac, 1 - frac).prod(dim=-1)
        inside = ((idx >= 0) & (idx < shape)).all(dim=-1)
        i = idx[inside]
        out = out.index_add(0, (i[:, 0] * Y + i[:, 1]) * Z + i[:, 2], wgt[inside].to(out.dtype))
    return out.clamp(max=1.0).reshape(X, Y, Z)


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


@dataclass(frozen=True)
class Chunk:
    """One chunk: `box` (slices into the scene grid) of the chunk with its overlap, `core`
    (slices into the scene grid) that this chunk writes, and `core_in_chunk` (the same
    voxels as slices into the chunk)."""

    box: tuple[slice, slice, slice]
    core: tuple[slice, slice, slice]
    core_in_chunk: tuple[slice, slice, slice]


def chunks(shape: tuple[int, int, int], chunk_voxels: int, overlap: int, align: int = 4) -> list[Chunk]:
    """Cover a grid with chunks of at most chunk_voxels per axis whose cores tile it
    exactly once; each chunk extends its core by `overlap` voxels on each side (clipped to
    the grid), so that a network's output near a core's border sees context. An axis that
    fits in chunk_voxels is one span (a grid that fits is one chunk: nothing to stitch).
    Chunk starts fall on multiples of `align` (the hourglass's 2 stride-2 levels), so a
    chunk's coarse lattice is the whole grid's: with a normalisation that does not depend
    on the chunk (BatchNorm at test time) and overlap >= the receptive field, chunked
    output equals the whole grid's."""
    if chunk_voxels <= 2 * overlap:
        raise ValueError(f"chunk_voxels ({chunk_voxels}) must exceed twice chunk_overlap ({overlap})")
    overlap = -(-overlap // align) * align
    core = max((chunk_voxels - 2 * overlap) // align * align, align)
    per_axis = []
    for n in shape:
        if n <= chunk_voxels:
            per_axis.append([(slice(0, n), slice(0, n), slice(0, n))])
            continue
        spans = []
        for start in range(0, n, core):
            stop = min(start + core, n)
            lo, hi = max(start - overlap, 0), min(stop + overlap, n)
            spans.append((slice(lo, hi), slice(start, stop), slice(start - lo, stop - lo)))
        per_axis.append(spans)
    out = []
    for sx in per_axis[0]:
        for sy in per_axis[1]:
            for sz in per_axis[2]:
                out.append(Chunk((sx[0], sy[0], sz[0]), (sx[1], sy[1], sz[1]), (sx[2], sy[2], sz[2])))
    return out
