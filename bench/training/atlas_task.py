"""Training task `atlas`: the single-stage baseline (back-projected 2D features averaged
over views, a 3D CNN, the TSDF) on the same GT TSDF crops as VolumeFusion, with L_TSDF only."""
from __future__ import annotations

import torch

from bench.training import DataArgs
from bench.training.frozen_cache import FrozenFrameCache, frozen
from bench.training.stage2_task import volume_datasets
from bench.training.volume_data import bare_model, batch_grid, model_dtype, unbatch
from methods.atlas import ARCH_FIELDS, AtlasConfig, AtlasNet
from methods.volumetric.tsdf_head import tsdf_loss


class AtlasTask:
    """With `train.freeze: [features]` (the extractor initialised from stage 1 and kept)
    each frame's features are computed once and cached."""

    name = "atlas"
    config_cls = AtlasConfig
    arch_fields = ARCH_FIELDS

    def __init__(self):
        self.cache = FrozenFrameCache()

    def build_model(self, cfg) -> torch.nn.Module:
        return AtlasNet(cfg)

    def build_datasets(self, cfg, data: DataArgs):
        return volume_datasets(cfg, data, self.cache if "features" in cfg.train.freeze else None)

    def compute_loss(self, model, batch, cfg):
        b = unbatch(batch)
        dtype = model_dtype(model)
        # Atlas sees the reference images only (no neighbours, no stereo)
        images, K = b["images"][:, 0].to(dtype), b["K"].to(dtype)
        known = None
        if frozen(model, "features"):
            net = bare_model(model)

            def compute(i):
                f, K_feat = net.image_features(images[i : i + 1], K[i : i + 1])
                return {"features": f, "K_feat": K_feat}

            cached = self.cache.gather(b["scene"], b["refs"].tolist(), compute, images.device)
            known = (cached["features"].to(dtype), cached["K_feat"].to(dtype))
        out = model(images, K, b["cam_to_world"][:, 0], batch_grid(b), image_features=known)
        lt = tsdf_loss(out["tsdf"], b["gt_tsdf"], cfg.volume.tsdf_loss_voxels)
        return cfg.volume.gamma_tsdf * lt, {"loss_tsdf": float(lt.detach())}
