"""Surfaces only where the views agree: a head that puts a plane everywhere (the smooth sheet a
3D CNN spreads over space no view saw) keeps it only where enough views observe and, for
VolumeFusion, near stage 1's depth."""
import numpy as np
import torch

from methods.learned import finish
from methods.volumetric.grid import VoxelGrid
from methods.volumetric.surface import evidence_near, keep_supported_surface

VOXEL = 0.1
GRID = VoxelGrid(origin=(0.0, 0.0, 0.0), voxel_size=VOXEL, shape=(20, 20, 20))


def plane_everywhere(z: float = 1.0, trunc: float = 0.3) -> torch.Tensor:
    """The TSDF of the plane at height z over the whole grid (Atlas's sign: -1 in front, below)."""
    zs = GRID.centres()[..., 2]
    return ((zs - z) / trunc).clamp(-1, 1)


def test_a_region_fewer_views_observe_gets_no_surface():
    count = torch.ones(GRID.shape)
    count[:10] = 3  # x < 1 m: three views; the rest one view
    out = keep_supported_surface({"tsdf": plane_everywhere(), "count": count}, min_views=2)
    verts = np.asarray(finish(GRID, out, info={}).mesh.vertices)
    assert len(verts) > 100
    assert verts[:, 0].max() <= 10 * VOXEL  # nothing over the single-view half
    assert np.allclose(verts[:, 2], 1.0, atol=0.06)  # the plane itself where it is kept
    everywhere = np.asarray(finish(GRID, keep_supported_surface({"tsdf": plane_everywhere(), "count": count}, 1),
                                   info={}).mesh.vertices)
    assert everywhere[:, 0].max() > 1.5  # with min_views 1 the sheet covers the grid


def test_a_surface_only_near_the_depth_evidence():
    count = torch.full(GRID.shape, 5.0)
    hits = torch.zeros(GRID.shape)
    hits[2:8, 2:8, 10] = 1  # stage 1's depth saw the plane over a 0.6 m square only
    near = evidence_near(hits, 2)
    assert near[0:10, 0:10, 8:13].all() and not near[11:, :, :].any() and not near[:, :, 13:].any()
    out = keep_supported_surface({"tsdf": plane_everywhere(), "count": count}, min_views=2, near_evidence=near)
    verts = np.asarray(finish(GRID, out, info={}).mesh.vertices)
    assert len(verts) > 20
    assert verts[:, :2].min() >= 0.0 and verts[:, :2].max() <= 1.0  # within the square's 2-voxel margin
    # the voxels given up read as unobserved: TSDF 1, no view
    assert torch.all(out["tsdf"][15:] == 1) and torch.all(out["count"][15:] == 0)
