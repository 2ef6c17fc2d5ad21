"""Stage-1 plane-sweep cost volume (Sec. 3.1): the reference features concatenated with
each neighbour's features warped onto the reference camera's depth planes.

The planes and the homography warp are `geometry.plane_sweep`'s (one formula in one
place): plane d = 1..D at depth z_min * D / d, index 0 the farthest.
"""
from __future__ import annotations

import torch

from geometry.plane_sweep import warp_to_planes


def scale_K_torch(K: torch.Tensor, src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> torch.Tensor:
    """B x 3 x 3 intrinsics of images of size src_hw rescaled to dst_hw, pixel-centre aware
    (as geometry.camera.scale_intrinsics): u_dst + 0.5 = s (u_src + 0.5)."""
    sy = dst_hw[0] / src_hw[0]
    sx = dst_hw[1] / src_hw[1]
    K2 = K.clone()
    K2[..., 0, 0] = K[..., 0, 0] * sx
    K2[..., 1, 1] = K[..., 1, 1] * sy
    K2[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K2[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K2


def build_cost_volume(
    ref_feat: torch.Tensor, src_feat: torch.Tensor, K_feat: torch.Tensor, ref_to_src: torch.Tensor, depths: torch.Tensor
) -> torch.Tensor:
    """The initial cost volume V^I_n.

    ref_feat: B x C x h x w; src_feat: B x S x C x h x w (the neighbours, same camera);
    K_feat: B x 3 x 3 at the feature resolution (shared by all views); ref_to_src:
    B x S x 4 x 4; depths: (D,) metres. Returns B x (1 + S) C x D x h x w: channels
    [reference, neighbour 1, ..., neighbour S], the reference repeated on every plane;
    warped features are zero where a plane point falls outside the neighbour.
    """
    b, c, h, w = ref_feat.shape
    s = src_feat.shape[1]
    d = depths.shape[0]
    parts = [ref_feat.unsqueeze(2).expand(b, c, d, h, w)]
    for i in range(s):
        parts.append(warp_to_planes(src_feat[:, i], K_feat, K_feat, ref_to_src[:, i], depths))
    return torch.cat(parts, dim=1)
