"""Training task `volumefusion`: VolumeFusionNet end to end (stage 1 + stage 2) on GT TSDF
crops with 1.0 L_Z + 0.5 L_M + 2.0 L_TSDF (Sec. 3.4). Variants are config overrides, e.g.
`reconbench train --method volumefusion --set stage2.rotation=none` (the 3D Conv ablation)."""
from __future__ import annotations

import torch

from bench.training import DataArgs
from bench.training.data import open_scenes
from bench.training.volume_data import VolumeDataset, batch_grid, model_dtype, unbatch
from methods.volumefusion.model import VolumeFusionNet, volumefusion_loss
from methods.volumefusion.vf_method import VolumeFusion

SAMPLES_PER_SCENE = 4  # crops per scene and epoch
VAL_SEED_OFFSET = 7919  # validation crops differ from training crops


def volume_datasets(cfg, data: DataArgs):
    hw = (cfg.stage1.image_height, cfg.stage1.image_width)
    train_scenes = open_scenes(data, data.split_train, hw)
    if not train_scenes:
        raise ValueError(f"{data.dataset} split {data.split_train}: no scenes to train on")
    val_scenes = open_scenes(data, data.split_val, hw)
    per_scene = int(data.extra.get("samples_per_scene", SAMPLES_PER_SCENE))
    return (
        VolumeDataset(train_scenes, cfg, per_scene),
        VolumeDataset(val_scenes, cfg, max(1, per_scene // 2), VAL_SEED_OFFSET),
    )


class Stage2Task:
    name = "volumefusion"
    arch_fields = VolumeFusion.arch_fields  # what a checkpoint must match, one definition

    def build_model(self, cfg) -> torch.nn.Module:
        return VolumeFusionNet(cfg)

    def build_datasets(self, cfg, data: DataArgs):
        return volume_datasets(cfg, data)

    def compute_loss(self, model, batch, cfg):
        b = unbatch(batch)
        dtype = model_dtype(model)
        out = model(b["images"].to(dtype), b["K"].to(dtype), b["cam_to_world"], batch_grid(b))
        return volumefusion_loss(out, b["gt_depth"].to(dtype), b["gt_tsdf"], cfg)
