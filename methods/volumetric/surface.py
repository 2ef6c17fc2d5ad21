"""Surfaces only where the views agree (issue 31): a regressed TSDF is kept only in voxels that
enough views observe and, where the method has 2D evidence of where surfaces lie (VolumeFusion's
stage-1 depth), near that evidence. Elsewhere the voxel is reported unobserved (count 0, TSDF 1),
so marching cubes puts no surface there: a 3D CNN otherwise fills regions no view saw with a
smooth sheet (Atlas's and NeuralRecon's occupancy play the same part)."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def evidence_near(hits: torch.Tensor, voxels: int) -> torch.Tensor:
    """X x Y x Z bool: voxels within `voxels` (a cube's half-edge) of a voxel with hits > 0."""
    if voxels <= 0:
        return hits > 0
    k = 2 * voxels + 1
    return F.max_pool3d((hits > 0).float()[None, None], k, stride=1, padding=voxels)[0, 0] > 0


def keep_supported_surface(out: dict, min_views: int, near_evidence: torch.Tensor | None = None) -> dict:
    """`out` ({"tsdf", "count"}, X x Y x Z) with the voxels seen by fewer than `min_views` views,
    or outside `near_evidence` when given, reported unobserved."""
    keep = out["count"] >= min_views
    if near_evidence is not None:
        keep = keep & near_evidence.to(keep.device)
    tsdf = torch.where(keep, out["tsdf"], torch.ones_like(out["tsdf"]))
    count = torch.where(keep, out["count"], torch.zeros_like(out["count"]))
    return {**out, "tsdf": tsdf, "count": count}
