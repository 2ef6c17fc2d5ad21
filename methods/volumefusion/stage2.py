"""VolumeFusion stage 2 (Sec. 3.2): volumetric depth fusion into one TSDF.

Per view n: the reference features F_n (C x h x w) are back-projected into the grid
(V^F_n, zero outside the frustum), convolved with PosedConv's kernel rotated for camera n,
and averaged over views; the masked stage-1 depth Z^_n is embedded as +1 per voxel hit,
averaged over views. The unified volume V^U (C + 1 channels, or C without the depth
embedding) goes through the TSDF head Atlas has too (methods.volumetric.tsdf_head: a
stacked hourglass 3D CNN, tanh into Atlas's TSDF range [-1, 1]).

The view mean (docs/paper-readings.md: the paper averages V^R_n and the hits over views)
divides by `Stage2Config.view_mean`: `all` = N, the paper's literal text; `observed`
(default) = the number of views whose frustum contains the voxel (as Atlas averages its
back-projected features), so that a test scene seen by hundreds of frames, each voxel by a
few, gets the same scale as a 15-view training crop.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn

from geometry.camera import scale_intrinsics
from methods.volumefusion.config import Stage2Config
from methods.volumefusion.depth_embedding import depth_hits
from methods.volumefusion.posed_conv import PosedConv
from methods.volumetric.grid import VoxelGrid, backproject_features
from methods.volumetric.tsdf_head import TSDFHead, infer_tsdf

# Stage2Config fields that shape the weights or their meaning (checked against checkpoints)
ARCH_FIELDS = ("kernel_size", "rotation", "use_depth", "hourglass_channels", "hourglass_stacks", "norm", "view_mean", "depth_splat")


class Stage2Net(nn.Module):
    """forward(features, K_feat, cam_to_world, depths, grid) -> dict.

    features: N x C x h x w reference features; K_feat: N x 3 x 3 at h x w; cam_to_world:
    N x 4 x 4; depths: N x h' x w' depth maps to embed (masked Z^, or Z~ for the no-mask
    ablation; metres, 0 = invalid) with K scaled from K_feat when h' x w' differs; grid: the
    VoxelGrid. Returns tsdf X x Y x Z (in [-1, 1]) and count X x Y x Z (views whose
    frustum holds the voxel).
    """

    def __init__(self, cfg: Stage2Config, feature_channels: int):
        super().__init__()
        self.cfg = cfg
        self.posed_conv = PosedConv(feature_channels, feature_channels, cfg.kernel_size, cfg.rotation)
        in_ch = feature_channels + (1 if cfg.use_depth else 0)
        self.head = TSDFHead(in_ch, cfg)

    def unified_volume(self, features, K_feat, cam_to_world, depths, grid: VoxelGrid, kernels=None, views: Sequence[int] | None = None):
        """V^U (C(+1) x X x Y x Z) and the per-voxel view count, built view by view so that
        memory holds one feature volume at a time. `kernels` (N x ...) are the rotated
        PosedConv kernels when precomputed for the whole scene; `views` restricts the
        views used (those known to see the grid)."""
        cfg = self.cfg
        if kernels is None:
            kernels = self.posed_conv.rotated_kernels(cam_to_world[:, :3, :3])
        views = range(features.shape[0]) if views is None else views
        dev, dt = features.device, features.dtype
        count = torch.zeros(grid.shape, device=dev, dtype=dt)
        hits = torch.zeros(grid.shape, device=dev, dtype=dt)
        acc = None
        for n in views:
            vol, valid = backproject_features(features[n], K_feat[n], cam_to_world[n], grid, cfg.frustum_max_depth)
            if not bool(valid.any()):
                continue
            count = count + valid.to(dt)
            acc = self.posed_conv.accumulate([vol], kernels[n : n + 1], acc, [valid])
            if cfg.use_depth:
                d = depths[n]
                Kd = K_feat[n]
                if tuple(d.shape) != tuple(features.shape[-2:]):
                    Kd = scale_intrinsics(K_feat[n], tuple(features.shape[-2:]), tuple(d.shape))
                hits = hits + depth_hits(d, Kd, cam_to_world[n], grid, cfg.depth_splat).to(dt)
        if acc is None:
            acc = torch.zeros((self.posed_conv.out_channels,) + tuple(grid.shape), device=dev, dtype=dt)
        norm = count.clamp(min=1) if cfg.view_mean == "observed" else torch.full_like(count, float(features.shape[0]))
        feat = acc / norm + self.posed_conv.bias.view(-1, 1, 1, 1)
        parts = [feat]
        if cfg.use_depth:
            parts.append((hits / norm).unsqueeze(0))
        return torch.cat(parts, dim=0), count

    def forward(self, features, K_feat, cam_to_world, depths, grid: VoxelGrid) -> dict:
        vu, count = self.unified_volume(features, K_feat, cam_to_world, depths, grid)
        return {"tsdf": self.head(vu), "count": count}

    @torch.no_grad()
    def infer(self, features, K_feat, cam_to_world, depths, grid: VoxelGrid, chunks, progress: bool = False) -> dict:
        """The whole scene's TSDF in chunks (methods.volumetric.tsdf_head.infer_tsdf), the
        rotated PosedConv kernels computed once for all of them."""
        kernels = self.posed_conv.rotated_kernels(cam_to_world[:, :3, :3])

        def volume_of(sub, views):
            return self.unified_volume(features, K_feat, cam_to_world, depths, sub, kernels, views)

        return infer_tsdf(self.head, volume_of, grid, chunks, K_feat, cam_to_world, tuple(features.shape[-2:]),
                          self.cfg.frustum_max_depth, progress, desc="stage 2 chunks")
