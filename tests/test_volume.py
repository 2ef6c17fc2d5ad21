"""Stage-2 volumes: feature back-projection, depth embedding, scene bounds, chunks."""
import numpy as np
import pytest
import torch

from methods.volumefusion.depth_embedding import depth_hits
from methods.volumetric.bounds import scene_grid
from methods.volumetric.chunks import chunks
from methods.volumetric.grid import VoxelGrid, backproject_features

torch.set_num_threads(1)

# an 8 x 8 image with f = 4, principal point at the image centre (3.5, 3.5): at depth 1 m
# the voxel centres x = -0.875 + 0.25 i project exactly onto pixel column u = i
K = torch.tensor([[4.0, 0, 3.5], [0, 4.0, 3.5], [0, 0, 1]], dtype=torch.float64)
GRID = VoxelGrid(origin=(-0.875, -0.875, -1.0), voxel_size=0.25, shape=(10, 8, 9))  # z index 8 is z = 1 m


def pattern() -> torch.Tensor:
    """2 x 8 x 8 features: channel 0 holds the column u, channel 1 the row v, both + 1."""
    v, u = torch.meshgrid(torch.arange(8.0), torch.arange(8.0), indexing="ij")
    return torch.stack([u + 1, v + 1]).double()


def test_feature_image_lands_in_the_voxels_that_project_onto_its_pixels():
    vol, valid = backproject_features(pattern(), K, torch.eye(4, dtype=torch.float64), GRID)
    assert vol.shape == (2, 10, 8, 9)
    for i in range(8):
        for j in range(8):
            assert vol[0, i, j, 8].item() == pytest.approx(i + 1)
            assert vol[1, i, j, 8].item() == pytest.approx(j + 1)
    # columns u = 8, 9 fall outside the image: zero, outside the frustum
    assert torch.all(vol[:, 8:, :, 8] == 0) and not valid[8:, :, 8].any()
    # voxels at z <= 0 are behind the camera: zero
    assert torch.all(vol[:, :, :, :5] == 0) and not valid[..., :5].any()


def test_a_camera_moved_back_by_half_a_metre_sees_the_pattern_half_a_metre_nearer_the_grid_start():
    T = torch.eye(4, dtype=torch.float64)
    T[2, 3] = -0.5  # camera at z = -0.5: depth 1 m is world z = 0.5, grid z index 6
    vol, _ = backproject_features(pattern(), K, T, GRID)
    assert vol[0, 3, 5, 6].item() == pytest.approx(4.0) and vol[1, 3, 5, 6].item() == pytest.approx(6.0)


def test_a_camera_turned_to_look_along_world_x_fills_a_yz_slice():
    # cam_to_world: camera z (forward) -> world +x, camera x -> world -z, camera y -> world y
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.tensor([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=torch.float64)
    grid = VoxelGrid(origin=(1.0, -0.875, -0.875), voxel_size=0.25, shape=(1, 8, 8))  # the plane x = 1 m
    vol, valid = backproject_features(pattern(), K, T, grid)
    assert valid.all()
    # world z = -0.875 + 0.25 k is camera x = +0.875 - 0.25 k: column u = 7 - k
    for k in range(8):
        assert torch.allclose(vol[0, 0, :, k], torch.full((8,), 8.0 - k, dtype=torch.float64))
    assert torch.allclose(vol[1, 0, :, 0], torch.arange(1.0, 9.0, dtype=torch.float64))


def test_hard_depth_embedding_of_a_plane_hits_one_slice_once_per_voxel():
    h = w = 32
    Kp = torch.tensor([[16.0, 0, 15.5], [0, 16.0, 15.5], [0, 0, 1]], dtype=torch.float64)
    depth = torch.full((h, w), 1.0, dtype=torch.float64)  # a fronto-parallel plane at 1 m
    grid = VoxelGrid(origin=(-1.0, -1.0, 0.5), voxel_size=0.1, shape=(21, 21, 11))  # z = 1.0 is index 5
    hits = depth_hits(depth, Kp, torch.eye(4, dtype=torch.float64), grid, "hard")
    assert set(torch.unique(hits).tolist()) == {0.0, 1.0}  # +1 per voxel hit, not per pixel
    assert hits[..., 5].sum() == hits.sum()
    # the plane spans x = (u - 15.5) / 16 for u = 0..31, i.e. -0.97 .. 0.97: voxels
    # round((x + 1) / 0.1) = 0 .. 20 on both axes
    xs = (np.arange(w) - 15.5) / 16.0
    expect = np.unique(np.rint((xs + 1.0) / 0.1).astype(int))
    got_i = torch.nonzero(hits[..., 5].sum(1)).flatten().numpy()
    got_j = torch.nonzero(hits[..., 5].sum(0)).flatten().numpy()
    assert np.array_equal(got_i, expect) and np.array_equal(got_j, expect)


def test_trilinear_depth_splat_shares_a_point_between_the_two_nearest_slices():
    Kp = torch.tensor([[16.0, 0, 15.5], [0, 16.0, 15.5], [0, 0, 1]], dtype=torch.float64)
    depth = torch.zeros(32, 32, dtype=torch.float64)
    depth[0, 0] = 1.05  # one point between the slices z = 1.0 and z = 1.1
    z = 1.05
    x0 = (0 - 15.5) / 16.0 * z
    grid = VoxelGrid(origin=(x0, x0, 0.5), voxel_size=0.1, shape=(3, 3, 11))
    hits = depth_hits(depth, Kp, torch.eye(4, dtype=torch.float64), grid, "trilinear")
    assert hits[0, 0, 5].item() == pytest.approx(0.5) and hits[0, 0, 6].item() == pytest.approx(0.5)
    assert hits.sum().item() == pytest.approx(1.0)


def test_scene_grid_covers_the_predicted_depth_and_the_cameras():
    Kp = np.array([[16.0, 0, 15.5], [0, 16.0, 15.5], [0, 0, 1]])
    T = np.eye(4)
    depth = np.full((32, 32), 2.0, np.float32)
    g = scene_grid(T[None], [(depth, Kp, T)], voxel_size=0.1, margin_m=0.2, depth_max=5.0)
    lo = np.asarray(g.origin)
    hi = lo + (np.asarray(g.shape) - 1) * 0.1
    assert lo[2] <= -0.2 + 1e-9 and hi[2] >= 2.2 - 0.1  # camera at z = 0, plane at 2 m
    assert lo[0] <= -(15.5 / 16) * 2 - 0.1 and hi[0] >= (15.5 / 16) * 2


def test_chunk_cores_tile_the_grid_exactly_once():
    shape = (37, 20, 9)
    cover = np.zeros(shape, int)
    for ch in chunks(shape, chunk_voxels=16, overlap=3):
        cover[ch.core] += 1
        for a in range(3):
            assert ch.box[a].stop - ch.box[a].start <= 16
            assert ch.box[a].start <= ch.core[a].start and ch.core[a].stop <= ch.box[a].stop
            assert ch.core_in_chunk[a].start == ch.core[a].start - ch.box[a].start
    assert np.all(cover == 1)
    with pytest.raises(ValueError, match="chunk_voxels"):
        chunks(shape, 6, 3)
