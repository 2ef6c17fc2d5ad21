"""Stage 1's losses (Sec. 3.1, 3.4): L_Z and L_M with the ground-truth overlapping mask
(L_TSDF, which stage 2 shares with Atlas, is methods.volumetric.tsdf_head's).

GT mask (this project's reading of the paper, docs/paper-readings.md): a reference pixel
overlaps when it has valid GT depth and its back-projection lands inside BOTH neighbour
images (in front of their cameras); pixels without GT depth are unknown and excluded from
the mask loss. No occlusion test: the paper asks only for landing inside the image.

The paper writes both losses as sums over pixels; here each is normalised by its pixel
count (the mean over the pixels it sums over), so the weights alpha and beta keep their
balance at any resolution.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from geometry.camera import backproject_pixels, project_points, transform_points


def gt_overlap_mask(gt_depth: torch.Tensor, K: torch.Tensor, ref_to_src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """M from GT depth and GT poses.

    gt_depth: B x h x w metres (0 = invalid); K: B x 3 x 3 at h x w (shared by the
    neighbours, which have the same camera); ref_to_src: B x S x 4 x 4. Returns
    (mask B x h x w float 0/1, known B x h x w bool = has GT depth). A pixel centre lands
    inside an image of width w when -0.5 <= u < w - 0.5 (likewise v).
    """
    b, h, w = gt_depth.shape
    s = ref_to_src.shape[1]
    pts = backproject_pixels(gt_depth.double(), K.double())  # B x h x w x 3
    known = gt_depth > 0
    inside_all = known.clone()
    for i in range(s):
        p = transform_points(ref_to_src[:, i].double(), pts).reshape(b, -1, 3)
        uv, z = project_points(p, K.double())
        inside = (z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] < w - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < h - 0.5)
        inside_all &= inside.reshape(b, h, w)
    return inside_all.to(gt_depth.dtype), known


def depth_loss(depth: torch.Tensor, gt_depth: torch.Tensor, gt_mask: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """L_Z = sum M smoothL1(z - z~) / sum M (B x h x w inputs; 0 when M is empty)."""
    per_pixel = F.smooth_l1_loss(depth, gt_depth, reduction="none", beta=beta)
    m = gt_mask.to(per_pixel.dtype)
    return (m * per_pixel).sum() / m.sum().clamp(min=1.0)


def mask_loss(mask_prob: torch.Tensor, gt_mask: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """L_M = sum over known pixels |M~ - M| / number of known pixels (B x h x w inputs)."""
    k = known.to(mask_prob.dtype)
    return (k * (mask_prob - gt_mask.to(mask_prob.dtype)).abs()).sum() / k.sum().clamp(min=1.0)


def stage1_loss(out: dict, gt_depth: torch.Tensor, ref_to_src: torch.Tensor, cfg) -> tuple[torch.Tensor, dict[str, float]]:
    """alpha L_Z + beta L_M for a Stage1Net output `out` (uses out['K_feat']), GT depth at
    the feature resolution (B x h x w) and the poses; cfg is a Stage1Config. Returns
    (total, {'loss_depth', 'loss_mask', 'gt_overlap'})."""
    gt_mask, known = gt_overlap_mask(gt_depth, out["K_feat"], ref_to_src)
    lz = depth_loss(out["depth"], gt_depth, gt_mask, cfg.smooth_l1_beta)
    lm = mask_loss(out["mask_prob"], gt_mask, known)
    total = cfg.alpha_depth * lz + cfg.beta_mask * lm
    parts = {"loss_depth": float(lz.detach()), "loss_mask": float(lm.detach()), "gt_overlap": float(gt_mask.mean()),
             **depth_accuracy(out["depth"].detach(), gt_depth, gt_mask)}
    return total, parts


def depth_accuracy(depth: torch.Tensor, gt_depth: torch.Tensor, gt_mask: torch.Tensor) -> dict[str, float]:
    """AbsRel |z - z~| / z~ and the share of pixels within 5 % (max(z / z~, z~ / z) < 1.05)
    over the GT overlap mask (B x h x w inputs); NaN when the mask is empty."""
    m = (gt_mask > 0) & (gt_depth > 0) & (depth > 0)
    if not bool(m.any()):
        return {"abs_rel": float("nan"), "within_5pct": float("nan")}
    z, gt = depth[m].double(), gt_depth[m].double()
    ratio = torch.maximum(z / gt, gt / z)
    return {"abs_rel": float(((z - gt).abs() / gt).mean()), "within_5pct": float((ratio < 1.05).double().mean())}
