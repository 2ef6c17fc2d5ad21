"""Stage 2's depth embedding (Sec. 3.2): the voxels a view's (masked) depth map hits."""
from __future__ import annotations

import torch

from geometry.camera import pixels_to_camera
from methods.volumetric.grid import VoxelGrid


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
