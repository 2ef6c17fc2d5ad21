"""Training task `atlas`: the single-stage baseline (back-projected 2D features averaged
over views, a 3D CNN, the TSDF) on the same GT TSDF crops as VolumeFusion, with L_TSDF only."""
from __future__ import annotations

import torch

from bench.training import DataArgs
from bench.training.stage2_task import volume_datasets
from bench.training.volume_data import batch_grid, model_dtype, unbatch
from methods.atlas import ARCH_FIELDS, AtlasNet
from methods.volumefusion.model import tsdf_loss


class AtlasTask:
    name = "atlas"
    arch_fields = ARCH_FIELDS

    def build_model(self, cfg) -> torch.nn.Module:
        return AtlasNet(cfg)

    def build_datasets(self, cfg, data: DataArgs):
        return volume_datasets(cfg, data)

    def compute_loss(self, model, batch, cfg):
        b = unbatch(batch)
        dtype = model_dtype(model)
        # Atlas sees the reference images only (no neighbours, no stereo)
        out = model(b["images"][:, 0].to(dtype), b["K"].to(dtype), b["cam_to_world"][:, 0], batch_grid(b))
        lt = tsdf_loss(out["tsdf"], b["gt_tsdf"], cfg.stage2.tsdf_loss_voxels)
        return cfg.stage2.gamma_tsdf * lt, {"loss_tsdf": float(lt.detach())}
