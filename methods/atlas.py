"""`atlas`: the single-stage baseline as Atlas (Murez et al., ECCV 2020) builds it, in the
sizes of VolumeFusion so that the ablation "single stage" is a fair comparison.

2D features of every frame (the same FeatureExtractor as VolumeFusion's stage 1, C =
stage1.feature_channels at 1/stage1.feature_stride resolution) are back-projected into the
voxel grid and averaged over the views whose frustum holds each voxel; a stacked
hourglass 3D CNN (stage2.hourglass_channels / hourglass_stacks, as VolumeFusion's TSDF
head) regresses the TSDF through tanh. Trained with L_TSDF only (`reconbench train
--method atlas`). No stereo, no depth, no kernel rotation.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from geometry.camera import scale_K_torch
from geometry.types import Scene
from methods.base import Reconstruction
from methods.learned import LearnedMethod, default_checkpoint, finish, load_views, reconstruct_upright, scene_chunks
from methods.precision import autocast, geometry_dtype
from methods.volumefusion.config import Stage1Config, Stage2Config, TrainConfig, saved_config
from methods.volumefusion.features import FeatureExtractor
from methods.volumefusion.hourglass import StackedHourglass3D
from methods.volumefusion.volume import VoxelGrid, backproject_features, scene_grid, views_seeing

@dataclass
class AtlasConfig:
    """Atlas's config, in VolumeFusion's sizes: it shares VolumeFusion's sub-configs by
    composition, under the same section names, so that the shared training samples
    (bench.training.volume_data) and the shipped checkpoint read them alike. Atlas reads of
    `stage1` the input size and the 2D extractor (image_height, image_width,
    feature_stride, feature_channels, norm; neighbours only shape the training samples),
    of `stage2` the grid, the chunks, the TSDF head and L_TSDF (no rotation, depth or mask
    field), and all of `train`."""

    stage1: Stage1Config = field(default_factory=Stage1Config)
    stage2: Stage2Config = field(default_factory=Stage2Config)
    train: TrainConfig = field(default_factory=TrainConfig)


ARCH_FIELDS = {
    "stage1": ("feature_stride", "feature_channels", "norm"),
    "stage2": ("hourglass_channels", "hourglass_stacks", "norm"),
}


class AtlasNet(nn.Module):
    """forward(images V x 3 x H x W in [0, 1], K V x 3 x 3 at H x W, cam_to_world V x 4 x 4,
    grid) -> {'tsdf': X x Y x Z in [-1, 1], 'count': X x Y x Z views per voxel}."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        c = cfg.stage1.feature_channels
        self.features = FeatureExtractor(c, cfg.stage1.feature_stride, cfg.stage1.norm)
        s2 = cfg.stage2
        self.head = StackedHourglass3D(c, s2.hourglass_channels, s2.hourglass_stacks, {"tsdf": 1}, s2.norm)

    def image_features(self, images, K):
        """(features V x C x h x w, K_feat V x 3 x 3)."""
        f = self.features(images)
        return f, scale_K_torch(K.to(geometry_dtype(f.dtype)), tuple(images.shape[-2:]), tuple(f.shape[-2:]))

    def volume(self, features, K_feat, cam_to_world, grid: VoxelGrid, views=None):
        """Mean back-projected features (C x X x Y x Z) and the view count."""
        dt = features.dtype
        acc = torch.zeros((features.shape[1],) + tuple(grid.shape), device=features.device, dtype=dt)
        count = torch.zeros(grid.shape, device=features.device, dtype=dt)
        for n in range(features.shape[0]) if views is None else views:
            vol, valid = backproject_features(features[n], K_feat[n], cam_to_world[n], grid, self.cfg.stage2.frustum_max_depth)
            acc = acc + vol
            count = count + valid.to(dt)
        return acc / count.clamp(min=1), count

    def forward(self, images, K, cam_to_world, grid: VoxelGrid, image_features=None) -> dict:
        """`image_features`: (features, K_feat) when already known (a frozen extractor's cache)."""
        f, K_feat = self.image_features(images, K) if image_features is None else image_features
        vol, count = self.volume(f, K_feat, cam_to_world, grid)
        return {"tsdf": torch.tanh(self.head(vol.unsqueeze(0))["tsdf"][0, 0].float()), "count": count}

    @torch.no_grad()
    def infer(self, features, K_feat, cam_to_world, grid: VoxelGrid, chunks, progress: bool = False) -> dict:
        """Chunked whole-scene TSDF, as Stage2Net.infer (peak memory bounded by the chunk)."""
        from tqdm import tqdm

        tsdf = torch.ones(grid.shape)
        count = torch.zeros(grid.shape)
        h, w = features.shape[-2:]
        for ch in tqdm(chunks, desc="atlas chunks", disable=not progress, leave=False):
            sub = grid.sub(ch.box)
            views = views_seeing(sub, K_feat, cam_to_world, (h, w), self.cfg.stage2.frustum_max_depth)
            if not views:
                continue
            vol, cnt = self.volume(features, K_feat, cam_to_world, sub, views)
            out = torch.tanh(self.head(vol.unsqueeze(0))["tsdf"][0, 0].float())
            tsdf[ch.core] = out[ch.core_in_chunk].float().cpu()
            count[ch.core] = cnt[ch.core_in_chunk].float().cpu()
        return {"tsdf": tsdf, "count": count}


def frustum_grid(cam_to_world: np.ndarray, K: np.ndarray, hw, s2) -> VoxelGrid:
    """A grid without depth: the cameras' frusta (V x 4 x 4 cam_to_world, V x 3 x 3 K at hw)
    to s2.depth_max, capped at s2.test_volume (a Stage2Config)."""
    h, w = hw
    depths = []
    for T, k in zip(cam_to_world, K):
        d = np.zeros((h, w), np.float32)
        d[:: max(h // 8, 1), :: max(w // 8, 1)] = s2.depth_max * 0.999
        depths.append((d, k, T))
    return scene_grid(cam_to_world, depths, s2.voxel_size, s2.bounds_margin, s2.depth_max, s2.test_volume)


class Atlas(LearnedMethod):
    name = "atlas"
    description = "Atlas-style single stage: back-projected 2D features averaged over views, 3D CNN, TSDF (L_TSDF only)"
    task = "atlas"
    training_tasks = {"atlas": "bench.training.atlas_task:AtlasTask"}
    arch_fields = ARCH_FIELDS
    config_cls = AtlasConfig
    default_config = "volumefusion/cpu.yaml"  # a shipped config (methods/configs/): VolumeFusion's CPU sizes

    @classmethod
    def default_checkpoint(cls, variant: str | None = None) -> Path:
        return default_checkpoint("atlas")

    def saved_config(self, saved: dict, where: str) -> AtlasConfig:
        return saved_config(saved, where=where, cls=AtlasConfig)

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        path = cls.default_checkpoint()
        if not path.is_file():
            return False, f"no checkpoint: train one (`reconbench train --config recipes/atlas_cpu.yaml`) and pass --checkpoint, or ship {path}"
        return True, ""

    def build(self) -> AtlasNet:
        from methods.checkpoint import load_model_state

        net = AtlasNet(self.config)
        load_model_state(net, self.state, self.checkpoint)
        return net.to(self.device).eval()

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        return reconstruct_upright(scene, lambda s: self._reconstruct(s, progress))  # trained z-up

    def _reconstruct(self, scene: Scene, progress: bool) -> Reconstruction:
        cfg = self.config
        net = self.build()
        views = load_views(scene, cfg, self.device)
        with torch.no_grad(), autocast(self.device, self.precision):
            feats, K_feat = [], []
            for i in range(views.images.shape[0]):
                f, k = net.image_features(views.images[i : i + 1], views.K[i : i + 1])
                feats.append(f)
                K_feat.append(k)
            feats, K_feat = torch.cat(feats).float(), torch.cat(K_feat).float()  # fp32 view means
        grid = frustum_grid(views.cam_to_world.cpu().numpy(), views.K_np, views.hw, cfg.stage2)
        with autocast(self.device, self.precision):
            out = net.infer(feats, K_feat, views.cam_to_world.to(feats.dtype), grid, scene_chunks(grid, cfg.stage2), progress)
        return finish(grid, out, info={"frames": len(views.frame_ids)})
