"""VolumeFusionNet: stage 1 (local MVS + overlap mask) and stage 2 (volumetric fusion),
trained end to end with 1.0 L_Z + 0.5 L_M + 2.0 L_TSDF (Sec. 3.4).

Variants come from Stage2Config: rotation discrete | interp | none (PosedConv, Rot-interp,
3D Conv), use_depth (the depth channel), use_mask (embed the masked depth Z^, or the
unmasked Z~ for the "without overlap mask" ablation).
"""
from __future__ import annotations

import torch
import torch.nn as nn

from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.losses import stage1_loss
from methods.volumefusion.stage1 import Stage1Net
from methods.volumefusion.stage2 import Stage2Net
from methods.volumetric.grid import VoxelGrid
from methods.volumetric.tsdf_head import tsdf_loss


class VolumeFusionNet(nn.Module):
    """forward(images, K, cam_to_world, grid) -> dict.

    images: V x (1 + S) x 3 x H x W in [0, 1], per reference view its image then its S
    neighbours; K: V x 3 x 3 at H x W; cam_to_world: V x (1 + S) x 4 x 4 (same order);
    grid: the VoxelGrid of the volume. Returns the Stage1Net outputs of the V references
    (batched: depth, mask_prob, masked_depth, features, K_feat, ...) plus ref_to_src
    (V x S x 4 x 4), tsdf and count (X x Y x Z).
    """

    def __init__(self, cfg: VolumeFusionConfig):
        super().__init__()
        self.cfg = cfg
        self.stage1 = Stage1Net(cfg.stage1)
        self.stage2 = Stage2Net(cfg.stage2, cfg.stage1.feature_channels)

    @staticmethod
    def ref_to_src(cam_to_world: torch.Tensor) -> torch.Tensor:
        """V x S x 4 x 4: world_to_src @ ref_to_world from V x (1 + S) x 4 x 4 poses."""
        ref = cam_to_world[:, :1]
        return torch.linalg.inv(cam_to_world[:, 1:]) @ ref

    def run_stage1(self, images, K, cam_to_world) -> dict:
        r2s = self.ref_to_src(cam_to_world.double()).to(images.dtype)
        out = self.stage1(images[:, 0], images[:, 1:], K, r2s)
        out["ref_to_src"] = r2s
        return out

    def run_stage1_from_features(self, ref_feat, src_feat, K, cam_to_world, image_hw) -> dict:
        """`run_stage1` from the views' 2D features (Stage1Net.from_features)."""
        r2s = self.ref_to_src(cam_to_world.double()).to(ref_feat.dtype)
        out = self.stage1.from_features(ref_feat, src_feat, K, r2s, image_hw)
        out["ref_to_src"] = r2s
        return out

    def embedded_depth(self, s1: dict) -> torch.Tensor:
        """Z^ (masked) or Z~ (the no-mask ablation); the hard count has no gradient, so the
        depth is detached unless the trilinear splat carries one."""
        d = s1["masked_depth"] if self.cfg.stage2.use_mask else s1["depth"]
        return d if self.cfg.stage2.depth_splat == "trilinear" else d.detach()

    def forward(self, images, K, cam_to_world, grid: VoxelGrid, stage1: dict | None = None) -> dict:
        """`stage1`: the references' stage-1 outputs when already known (a frozen stage 1's
        cached features, K_feat, depth, mask_prob, masked_depth): stage 1 is not run."""
        if stage1 is None:
            s1 = self.run_stage1(images, K, cam_to_world)
        else:
            s1 = {**stage1, "ref_to_src": self.ref_to_src(cam_to_world.double()).to(images.dtype)}
        s2 = self.stage2(s1["features"], s1["K_feat"], cam_to_world[:, 0], self.embedded_depth(s1), grid)
        return {**s1, **s2}


def volumefusion_loss(out: dict, gt_depth: torch.Tensor, gt_tsdf: torch.Tensor, cfg: VolumeFusionConfig):
    """alpha L_Z + beta L_M + gamma L_TSDF (1.0, 0.5, 2.0 in the paper). gt_depth: V x h x w
    at the feature resolution; gt_tsdf: X x Y x Z. Returns (total, parts)."""
    l1, parts = stage1_loss(out, gt_depth, out["ref_to_src"], cfg.stage1)
    lt = tsdf_loss(out["tsdf"], gt_tsdf, cfg.stage2.tsdf_loss_voxels)
    total = l1 + cfg.stage2.gamma_tsdf * lt
    return total, {**parts, "loss_tsdf": float(lt.detach())}
