"""VolumeFusion stage 2 (Sec. 3.2): volumetric depth fusion into one TSDF.

Per view n: the reference features F_n (C x h x w) are back-projected into the grid
(V^F_n, zero outside the frustum), convolved with PosedConv's kernel rotated for camera n,
and averaged over views; the masked stage-1 depth Z^_n is embedded as +1 per voxel hit,
averaged over views. The unified volume V^U (C + 1 channels, or C without the depth
embedding) goes through a stacked hourglass 3D CNN whose 1-channel head is squashed by
tanh into Atlas's TSDF range [-1, 1] (-1 observed free space, 0 surface, 1 unobserved /
behind): tanh keeps gradients everywhere, where a clamp would stop them at the bounds.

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

from geometry.camera import scale_K_torch
from methods.volumefusion.config import Stage2Config
from methods.volumefusion.hourglass import StackedHourglass3D
from methods.volumefusion.posed_conv import PosedConv
from methods.volumefusion.volume import VoxelGrid, backproject_features, depth_hits, views_seeing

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
        self.head = StackedHourglass3D(in_ch, cfg.hourglass_channels, cfg.hourglass_stacks, {"tsdf": 1}, cfg.norm)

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
                    Kd = scale_K_torch(K_feat[n], tuple(features.shape[-2:]), tuple(d.shape))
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
        tsdf = torch.tanh(self.head(vu.unsqueeze(0))["tsdf"][0, 0].float())
        return {"tsdf": tsdf, "count": count}

    @torch.no_grad()
    def infer(self, features, K_feat, cam_to_world, depths, grid: VoxelGrid, chunks, progress: bool = False) -> dict:
        """The whole scene's TSDF through overlapping chunks (volume.chunks): each chunk is
        built and run on its own, and only its core is kept, so peak memory depends on the
        chunk size, not on the scene. A view enters a chunk when any voxel of the chunk
        sampled at stride 2 lies in its frustum."""
        from tqdm import tqdm

        kernels = self.posed_conv.rotated_kernels(cam_to_world[:, :3, :3])
        tsdf = torch.ones(grid.shape, dtype=torch.float32)
        count = torch.zeros(grid.shape, dtype=torch.float32)
        h, w = features.shape[-2:]
        for ch in tqdm(chunks, desc="stage 2 chunks", disable=not progress, leave=False):
            sub = grid.sub(ch.box)
            views = views_seeing(sub, K_feat, cam_to_world, (h, w), self.cfg.frustum_max_depth)
            if not views:
                continue
            vu, cnt = self.unified_volume(features, K_feat, cam_to_world, depths, sub, kernels, views)
            out = torch.tanh(self.head(vu.unsqueeze(0))["tsdf"][0, 0].float())
            tsdf[ch.core] = out[ch.core_in_chunk].float().cpu()
            count[ch.core] = cnt[ch.core_in_chunk].float().cpu()
        return {"tsdf": tsdf, "count": count}

