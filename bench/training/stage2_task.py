"""Training task `volumefusion`: VolumeFusionNet end to end (stage 1 + stage 2) on GT TSDF
crops with 1.0 L_Z + 0.5 L_M + 2.0 L_TSDF (Sec. 3.4). Variants are config overrides, e.g.
`reconbench train --method volumefusion --set stage2.rotation=none` (the 3D Conv ablation)."""
from __future__ import annotations

import torch

from bench.training import DataArgs
from bench.training.data import training_scenes
from bench.training.frozen_cache import FrozenFrameCache, frozen
from bench.training.volume_data import VolumeDataset, bare_model, batch_grid, model_dtype, sample_parts, unbatch
from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.model import VolumeFusionNet, volumefusion_loss
from methods.volumefusion.volumefusion import VolumeFusion

SAMPLES_PER_SCENE = 4  # crops per scene and epoch
VAL_SEED_OFFSET = 7919  # validation crops differ from training crops


STAGE1_KEYS = ("features", "K_feat", "depth", "mask_prob", "masked_depth")  # what stage 2 and its loss read


def volume_datasets(cfg, data: DataArgs, cache: FrozenFrameCache | None = None):
    image, _, _ = sample_parts(cfg)
    hw = (image.image_height, image.image_width)
    train_scenes = training_scenes(data, "train", hw)
    if not train_scenes:
        raise ValueError(f"{data.dataset} split {data.split_train}: no scenes to train on")
    val_scenes = training_scenes(data, "val", hw)
    per_scene = int(data.extra.get("samples_per_scene", SAMPLES_PER_SCENE))
    datasets = (
        VolumeDataset(train_scenes, cfg, per_scene, new_crops_each_epoch=True),
        VolumeDataset(val_scenes, cfg, max(1, per_scene // 2), VAL_SEED_OFFSET),
    )
    for ds in datasets:
        ds.cached = cache.__contains__ if cache is not None else None
    return datasets


class Stage2Task:
    """With `train.freeze: [stage1]` the stage-1 outputs of each frame are computed once
    and cached (FrozenFrameCache), which halves a CPU step."""

    name = "volumefusion"
    config_cls = VolumeFusionConfig
    arch_fields = VolumeFusion.arch_fields  # what a checkpoint must match, one definition

    def __init__(self):
        self.cache = FrozenFrameCache()

    def build_model(self, cfg) -> torch.nn.Module:
        return VolumeFusionNet(cfg)

    def build_datasets(self, cfg, data: DataArgs):
        return volume_datasets(cfg, data, self.cache if "stage1" in cfg.train.freeze else None)

    def compute_loss(self, model, batch, cfg):
        b = unbatch(batch)
        dtype = model_dtype(model)
        images, K, poses = b["images"].to(dtype), b["K"].to(dtype), b["cam_to_world"]
        gt_depth = b["gt_depth"].to(dtype)
        stage1 = None
        if frozen(model, "stage1"):
            net = bare_model(model)

            def compute(i):
                out = net.run_stage1(images[i : i + 1], K[i : i + 1], poses[i : i + 1])
                return {**{k: out[k] for k in STAGE1_KEYS}, "gt_depth": gt_depth[i : i + 1]}

            stage1 = self.cache.gather(b["scene"], b["refs"].tolist(), compute, images.device)
            gt_depth = stage1.pop("gt_depth").to(dtype)
        out = model(images, K, poses, batch_grid(b), stage1=stage1)
        return volumefusion_loss(out, gt_depth, b["gt_tsdf"], cfg)
