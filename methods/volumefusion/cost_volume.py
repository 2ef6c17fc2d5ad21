"""Stage-1 plane-sweep cost volume (Sec. 3.1): the reference features concatenated with
each neighbour's features warped onto the reference camera's depth planes.

The planes and the homography warp are `geometry.depth_planes`'s (one formula in one
place): plane d = 1..D at depth z_min * D / d, index 0 the farthest.
"""
from __future__ import annotations

import torch

from geometry.depth_planes import warp_to_planes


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
