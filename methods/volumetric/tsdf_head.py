"""The TSDF head both volumetric methods end in: a stacked hourglass 3D CNN over a feature
volume whose 1-channel output is squashed by tanh into Atlas's TSDF range [-1, 1] (-1
observed free space, 0 surface, 1 unobserved / behind; tanh keeps gradients everywhere,
where a clamp would stop them at the bounds), its chunked whole-scene inference, and
L_TSDF (Sec. 3.4)."""
from __future__ import annotations

from typing import Callable, Sequence

import torch

from methods.volumetric.chunks import Chunk
from methods.volumetric.config import TSDF_LOSS_VOXELS, TSDFHeadConfig
from methods.volumetric.grid import VoxelGrid, views_seeing
from methods.volumetric.hourglass import StackedHourglass3D


class TSDFHead(StackedHourglass3D):
    """forward(volume C x X x Y x Z) -> TSDF X x Y x Z in [-1, 1] (float32). Its weights
    are a StackedHourglass3D's with one head, `tsdf`."""

    def __init__(self, in_channels: int, cfg: TSDFHeadConfig):
        super().__init__(in_channels, cfg.hourglass_channels, cfg.hourglass_stacks, {"tsdf": 1}, cfg.norm)

    def forward(self, volume: torch.Tensor) -> torch.Tensor:
        return torch.tanh(super().forward(volume.unsqueeze(0))["tsdf"][0, 0].float())


# volume_of(sub-grid, the views that see it) -> (feature volume C x X x Y x Z, views per voxel X x Y x Z)
VolumeOf = Callable[[VoxelGrid, Sequence[int]], tuple[torch.Tensor, torch.Tensor]]


@torch.no_grad()
def infer_tsdf(head: TSDFHead, volume_of: VolumeOf, grid: VoxelGrid, chunks: Sequence[Chunk], K_feat: torch.Tensor,
               cam_to_world: torch.Tensor, hw: tuple[int, int], max_depth: float = 0.0, progress: bool = False,
               desc: str = "chunks") -> dict:
    """The whole scene's TSDF through overlapping chunks (methods.volumetric.chunks): each
    chunk's volume is built from the views whose frustum holds some voxel of it (sampled at
    stride 2; K_feat V x 3 x 3 at the feature maps' hw, cam_to_world V x 4 x 4) and run on
    its own, and only its core is kept, so peak memory depends on the chunk size, not on the
    scene. Returns {'tsdf': X x Y x Z (1 where no view looks), 'count': X x Y x Z views per
    voxel}, float32 on the CPU."""
    from tqdm import tqdm

    tsdf = torch.ones(grid.shape, dtype=torch.float32)
    count = torch.zeros(grid.shape, dtype=torch.float32)
    for ch in tqdm(chunks, desc=desc, disable=not progress, leave=False):
        sub = grid.sub(ch.box)
        views = views_seeing(sub, K_feat, cam_to_world, hw, max_depth)
        if not views:
            continue
        volume, seen = volume_of(sub, views)
        out = head(volume)
        tsdf[ch.core] = out[ch.core_in_chunk].float().cpu()
        count[ch.core] = seen[ch.core_in_chunk].float().cpu()
    return {"tsdf": tsdf, "count": count}


def tsdf_loss(pred: torch.Tensor, gt: torch.Tensor, voxels: str = "atlas") -> torch.Tensor:
    """L_TSDF = mean |TSDF~ - TSDF| over the chosen voxels of an X x Y x Z crop (a mean, so
    that gamma keeps its balance at any crop size). GT in Atlas's convention (1 unobserved).

    all: every voxel. atlas: observed voxels (GT < 1) and the columns along z (vertical)
    that no camera observed at all, i.e. outside the room, as Atlas's TSDFHead; voxels
    behind surfaces that nothing saw are left out. balanced: the mean over the observed
    voxels plus the mean over those outside columns, so that a crop that is mostly outside
    (a crop at a wall) does not teach "everything is empty"."""
    if pred.dtype in (torch.bfloat16, torch.float16):
        pred = pred.float()  # a mean over 10^5 voxels: never in 8 bits of mantissa
    err = (pred - gt.to(pred.dtype)).abs()
    if voxels == "all":
        return err.mean()
    if voxels not in TSDF_LOSS_VOXELS:
        raise ValueError(f"tsdf_loss_voxels must be one of {TSDF_LOSS_VOXELS}, got {voxels!r}")
    observed = gt < 1
    outside = (gt >= 1).all(dim=-1, keepdim=True).expand_as(gt)
    if voxels == "atlas":
        mask = observed | outside
        return err[mask].mean() if bool(mask.any()) else err.sum() * 0
    parts = [err[m].mean() for m in (observed, outside) if bool(m.any())]
    return sum(parts) if parts else err.sum() * 0
