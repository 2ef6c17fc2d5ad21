"""Voxel grids and the back-projection of per-view 2D features into them (VolumeFusion's
stage 2 and Atlas).

A grid is `VoxelGrid(origin, voxel_size, shape)`: origin = world xyz (m) of voxel (0, 0, 0)'s
centre, index order x, y, z, as `geometry.types.TSDFVolume`. Torch functions take the
camera as K (3x3, at the feature / depth map's resolution, OpenCV pixel centres) and
cam_to_world (4x4), and work on any device.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from geometry.camera import camera_to_pixels, normalize_pixels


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
