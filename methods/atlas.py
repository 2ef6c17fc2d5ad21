"""`atlas`: the single-stage baseline as Atlas (Murez et al., ECCV 2020) builds it, in the
sizes of VolumeFusion so that the ablation "single stage" is a fair comparison.

2D features of every frame (methods.volumetric's extractor, as VolumeFusion's stage
1 has: C = image.feature_channels at 1/image.feature_stride resolution) are back-projected
into the voxel grid and averaged over the views whose frustum holds each voxel; a stacked
hourglass 3D CNN (the TSDF head of volume.hourglass_channels / hourglass_stacks, as
VolumeFusion's) regresses the TSDF through tanh. Trained with L_TSDF only (`reconbench train
--method atlas`). No stereo, no depth, no kernel rotation.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import torch
import torch.nn as nn

from geometry.camera import scale_intrinsics
from geometry.types import Scene
from methods.base import Reconstruction
from methods.config import ConfigError, from_dict
from methods.learned import LearnedMethod, default_checkpoint, finish, reconstruct_upright
from methods.precision import autocast, geometry_dtype
from methods.volumetric.bounds import frustum_grid
from methods.volumetric.chunks import scene_chunks
from methods.volumetric.config import FeatureConfig, TrainConfig, TSDFVolumeConfig, translate_train
from methods.volumetric.features import make_feature_extractor
from methods.volumetric.grid import VoxelGrid, backproject_features
from methods.volumetric.surface import keep_supported_surface
from methods.volumetric.tsdf_head import TSDFHead, infer_tsdf
from methods.volumetric.views import load_views

# Atlas's config until it held only what it reads was VolumeFusion's layout: its sections
# there -> (its section here, the part whose fields it keeps)
VOLUMEFUSION_SECTIONS = {"stage1": ("image", FeatureConfig), "stage2": ("volume", TSDFVolumeConfig)}


@dataclass
class AtlasConfig:
    """What Atlas reads, in VolumeFusion's sizes by default (its default_config is
    volumefusion/cpu.yaml, read through `upgrade`): `image` the input size and the 2D
    extractor, `volume` the grid, its bounds and chunks, the training crops, the TSDF head
    and L_TSDF, `train` the training."""

    image: FeatureConfig = field(default_factory=FeatureConfig)
    volume: TSDFVolumeConfig = field(default_factory=TSDFVolumeConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @staticmethod
    def upgrade(data: dict) -> dict:
        """A config dict in this layout from one in VolumeFusion's (stage1, stage2, train:
        the shipped checkpoint's and every Atlas checkpoint saved before, volumefusion/cpu.yaml,
        `stage2.*` overrides): image <- stage1's FeatureConfig fields, volume <- stage2's
        TSDFVolumeConfig fields, over what those sections already hold; the fields Atlas never
        read (stereo, PosedConv, the depth embedding) are dropped. A dict in this layout is
        returned as it is, but for train's old names (translate_train)."""
        data = dict(data)
        for old, (new, part) in VOLUMEFUSION_SECTIONS.items():
            if old not in data:
                continue
            section = data.pop(old)
            if not isinstance(section, dict):
                raise ConfigError(f"AtlasConfig: {old} (VolumeFusion's layout): expected a mapping, got {section!r}")
            keep = {f.name for f in fields(part)}
            data[new] = {**(data.get(new) or {}), **{k: v for k, v in section.items() if k in keep}}
        if isinstance(data.get("train"), dict):
            data["train"] = translate_train(data["train"])
        return data


ARCH_FIELDS = {
    "image": ("feature_stride", "feature_channels", "norm", "feature_backbone"),
    "volume": ("hourglass_channels", "hourglass_stacks", "norm"),
}


class AtlasNet(nn.Module):
    """forward(images V x 3 x H x W in [0, 1], K V x 3 x 3 at H x W, cam_to_world V x 4 x 4,
    grid) -> {'tsdf': X x Y x Z in [-1, 1], 'count': X x Y x Z views per voxel}. cfg: an
    AtlasConfig."""

    def __init__(self, cfg: AtlasConfig):
        super().__init__()
        self.cfg = cfg
        c = cfg.image.feature_channels
        self.features = make_feature_extractor(c, cfg.image.feature_stride, cfg.image.norm, cfg.image.feature_backbone)
        self.head = TSDFHead(c, cfg.volume)

    def image_features(self, images, K):
        """(features V x C x h x w, K_feat V x 3 x 3)."""
        f = self.features(images)
        return f, scale_intrinsics(K.to(geometry_dtype(f.dtype)), tuple(images.shape[-2:]), tuple(f.shape[-2:]))

    def volume(self, features, K_feat, cam_to_world, grid: VoxelGrid, views=None):
        """Mean back-projected features (C x X x Y x Z) and the view count."""
        dt = features.dtype
        acc = torch.zeros((features.shape[1],) + tuple(grid.shape), device=features.device, dtype=dt)
        count = torch.zeros(grid.shape, device=features.device, dtype=dt)
        for n in range(features.shape[0]) if views is None else views:
            vol, valid = backproject_features(features[n], K_feat[n], cam_to_world[n], grid, self.cfg.volume.frustum_max_depth)
            acc = acc + vol
            count = count + valid.to(dt)
        return acc / count.clamp(min=1), count

    def forward(self, images, K, cam_to_world, grid: VoxelGrid, image_features=None) -> dict:
        """`image_features`: (features, K_feat) when already known (a frozen extractor's cache)."""
        f, K_feat = self.image_features(images, K) if image_features is None else image_features
        vol, count = self.volume(f, K_feat, cam_to_world, grid)
        return {"tsdf": self.head(vol), "count": count}

    @torch.no_grad()
    def infer(self, features, K_feat, cam_to_world, grid: VoxelGrid, chunks, progress: bool = False) -> dict:
        """The whole scene's TSDF in chunks (methods.volumetric.tsdf_head.infer_tsdf)."""
        def volume_of(sub, views):
            return self.volume(features, K_feat, cam_to_world, sub, views)

        return infer_tsdf(self.head, volume_of, grid, chunks, K_feat, cam_to_world, tuple(features.shape[-2:]),
                          self.cfg.volume.frustum_max_depth, progress, desc="atlas chunks")


class Atlas(LearnedMethod):
    name = "atlas"
    description = "Atlas-style single stage: back-projected 2D features averaged over views, 3D CNN, TSDF (L_TSDF only)"
    task = "atlas"
    training_tasks = {"atlas": "bench.training.atlas_task:AtlasTask"}
    arch_fields = ARCH_FIELDS
    config_cls = AtlasConfig
    default_config = "volumefusion/cpu.yaml"  # VolumeFusion's CPU sizes (methods/configs/), read through AtlasConfig.upgrade

    @classmethod
    def default_checkpoint(cls, variant: str | None = None) -> Path:
        return default_checkpoint("atlas")

    def saved_config(self, saved: dict, where: str) -> AtlasConfig:
        return from_dict(AtlasConfig, AtlasConfig.upgrade(saved), where=where)

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        path = cls.default_checkpoint()
        if not path.is_file():
            return False, f"no checkpoint: train one (`reconbench train --config recipes/atlas_cpu.yaml`) and pass --checkpoint, or ship {path}"
        return True, ""

    def build(self) -> AtlasNet:
        from methods.checkpoint import load_model_state

        if self.state is None:
            raise ValueError(f"atlas: no checkpoint ({self.default_checkpoint()} is absent); pass one with --checkpoint")
        net = AtlasNet(self.config)
        load_model_state(net, self.state, self.checkpoint)
        return net.to(self.device).eval()

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        return reconstruct_upright(scene, lambda s: self._reconstruct(s, progress))  # trained z-up

    def _reconstruct(self, scene: Scene, progress: bool) -> Reconstruction:
        cfg = self.config
        net = self.build()
        views = load_views(scene, cfg.image, self.device, cfg.volume.frames_stride, method="atlas")
        with torch.no_grad(), autocast(self.device, self.precision):
            feats, K_feat = [], []
            for i in range(views.images.shape[0]):
                f, k = net.image_features(views.image(i), views.K[i : i + 1])
                feats.append(f)
                K_feat.append(k)
            feats, K_feat = torch.cat(feats).float(), torch.cat(K_feat).float()  # fp32 view means
        grid = frustum_grid(views.cam_to_world.cpu().numpy(), views.K_np, views.hw, cfg.volume)
        with autocast(self.device, self.precision):
            out = net.infer(feats, K_feat, views.cam_to_world.to(feats.dtype), grid, scene_chunks(grid.shape, cfg.volume), progress)
        out = keep_supported_surface(out, cfg.volume.min_views)
        return finish(grid, out, info={"frames": len(views.frame_ids)})
