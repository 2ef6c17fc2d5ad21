"""VolumeFusion stage 1 (Sec. 3.1): local MVS with the overlapping mask.

Per reference frame n with two neighbours (the paper's n-1 and n+1 on ScanNet key frames;
here chosen by pose, `scene_neighbours`): 2D features at 1/4 resolution, the
plane-sweep cost volume (3C x D x h x w), a stacked hourglass 3D CNN giving the cost
aggregated volume (1 x D x h x w) and the overlapping volume (2 x D x h x w); depth by
soft-argmax over the planes, overlap probability by softmax over the 2 channels, mask =
max over the planes, masked depth where the mask exceeds the threshold.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from geometry.camera import scale_intrinsics
from geometry.depth_planes import plane_depths
from geometry.frame_selection import pose_neighbours
from methods.volumefusion.config import Stage1Config
from methods.precision import geometry_dtype
from methods.volumefusion.cost_volume import build_cost_volume
from methods.volumetric.features import make_feature_extractor
from methods.volumetric.hourglass import StackedHourglass3D

# the Stage1Config fields that shape the network's weights or their meaning: a checkpoint
# must agree with the config on all of them
ARCH_FIELDS = (
    "feature_stride",
    "feature_channels",
    "depth_planes",
    "z_min",
    "neighbours",
    "hourglass_channels",
    "hourglass_stacks",
    "norm",
    "feature_backbone",
)


def scene_neighbours(poses: np.ndarray, K: np.ndarray, hw: tuple[int, int], cfg) -> list[list[int]]:
    """Stage 1's neighbours of every frame of a sequence (poses: N x 4 x 4 cam_to_world; K:
    3 x 3 at hw = (H, W)), as a Stage1Config says: by pose (`pose_neighbours` under
    cfg.neighbour_rule, then in frame order, as n-1 before n+1) or by index offsets."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    count = len(cfg.neighbours)
    if cfg.neighbour_selection == "index":
        return [neighbour_indices(n, len(poses), tuple(cfg.neighbours)) for n in range(len(poses))]
    if len(poses) < count + 1:
        raise ValueError(f"stage 1 needs {count + 1} frames, the sequence has {len(poses)}")
    return [sorted(pose_neighbours(poses, n, count, cfg.neighbour_rule, np.asarray(K, np.float64), hw))
            for n in range(len(poses))]


def neighbour_indices(n: int, num_frames: int, offsets=(-1, 1)) -> list[int]:
    """The neighbours of frame n: n + offset for each offset when all exist; at the ends of
    a sequence (the first and last frames lack n-1 or n+1) the len(offsets) nearest other
    frames instead, nearest first (frame 0 -> [1, 2], the last frame N-1 -> [N-2, N-3])."""
    want = [n + o for o in offsets]
    if all(0 <= i < num_frames and i != n for i in want):
        return want
    others = sorted((i for i in range(num_frames) if i != n), key=lambda i: (abs(i - n), i))
    if len(others) < len(offsets):
        raise ValueError(f"stage 1 needs {len(offsets) + 1} frames, the sequence has {num_frames}")
    return others[: len(offsets)]


def soft_argmax_depth(logits: torch.Tensor, depths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """z(u, v) = sum_d depth_d softmax_d(a_d(u, v)). logits: B x D x h x w; depths: (D,).
    Returns (depth B x h x w, probability volume B x D x h x w)."""
    prob = torch.softmax(logits, dim=1)
    return (prob * depths.view(1, -1, 1, 1).to(prob.dtype)).sum(dim=1), prob


def overlap_mask(overlap_logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """M~(u, v) = max_d P[d, v, u], P the softmax over the 2 channels (channel 1 =
    overlap). overlap_logits: B x 2 x D x h x w. Returns (mask B x h x w, P B x D x h x w)."""
    p = torch.softmax(overlap_logits, dim=1)[:, 1]
    return p.max(dim=1).values, p


class Stage1Net(nn.Module):
    """forward(ref_img, src_imgs, K, ref_to_src) -> dict.

    Inputs: ref_img B x 3 x H x W and src_imgs B x S x 3 x H x W colour in [0, 1] (H, W
    multiples of cfg.feature_stride); K: B x 3 x 3 at the IMAGE resolution H x W (scaled
    to the features inside, pixel-centre aware); ref_to_src: B x S x 4 x 4 mapping
    reference-camera points to each neighbour's camera (world_to_src @ ref_to_world).

    Outputs (h = H / stride, w = W / stride): depth B x h x w (m, soft-argmax), mask_prob
    B x h x w, masked_depth B x h x w (0 where mask_prob <= threshold), features B x C x h
    x w (the reference features stage 2 back-projects), prob_volume B x D x h x w (depth
    softmax), overlap_volume B x D x h x w (overlap probability per plane), K_feat
    B x 3 x 3 (K at h x w), depths (D,) plane depths.
    """

    def __init__(self, cfg: Stage1Config):
        super().__init__()
        self.cfg = cfg
        c = cfg.feature_channels
        s = len(cfg.neighbours)
        self.features = make_feature_extractor(c, cfg.feature_stride, cfg.norm, cfg.feature_backbone)
        self.aggregate = StackedHourglass3D(
            (1 + s) * c, cfg.hourglass_channels, cfg.hourglass_stacks, {"cost": 1, "overlap": 2}, cfg.norm
        )
        self.register_buffer("depths", plane_depths(cfg.z_min, cfg.depth_planes), persistent=False)

    def forward(self, ref_img: torch.Tensor, src_imgs: torch.Tensor, K: torch.Tensor, ref_to_src: torch.Tensor) -> dict:
        b, _, H, W = ref_img.shape
        s = src_imgs.shape[1]
        feats = self.features(torch.cat([ref_img.unsqueeze(1), src_imgs], dim=1).flatten(0, 1))
        feats = feats.unflatten(0, (b, 1 + s))
        return self.from_features(feats[:, 0], feats[:, 1:], K, ref_to_src, (H, W))

    def from_features(self, ref_feat: torch.Tensor, src_feat: torch.Tensor, K: torch.Tensor, ref_to_src: torch.Tensor,
                      image_hw: tuple[int, int]) -> dict:
        """`forward` from the 2D features (B x C x h x w, B x S x C x h x w) of images of image_hw
        whose intrinsics are K: inference computes each frame's features once for all the
        references it serves."""
        if src_feat.shape[1] != len(self.cfg.neighbours):
            raise ValueError(f"Stage1Net expects {len(self.cfg.neighbours)} neighbours, got {src_feat.shape[1]}")
        H, W = image_hw
        h, w = ref_feat.shape[-2:]
        # geometry in fp32 (or the caller's fp64) whatever autocast does to the features:
        # in bf16 a pixel coordinate near 64 is off by up to 0.25 px, the parallax sought
        K_feat = scale_intrinsics(K.to(geometry_dtype(ref_feat.dtype)), (H, W), (h, w))
        volume = build_cost_volume(ref_feat, src_feat, K_feat, ref_to_src, self.depths)
        heads = self.aggregate(volume)
        depth, prob = soft_argmax_depth(heads["cost"][:, 0].float(), self.depths)
        mask_prob, overlap_p = overlap_mask(heads["overlap"].float())
        masked = torch.where(mask_prob > self.cfg.mask_threshold, depth, torch.zeros_like(depth))
        return {
            "depth": depth,
            "mask_prob": mask_prob,
            "masked_depth": masked,
            "features": ref_feat,
            "prob_volume": prob,
            "overlap_volume": overlap_p,
            "K_feat": K_feat,
            "depths": self.depths,
        }
