"""The oracle `gt-tsdf`: TSDF fusion of the GT depth at 4 cm, marching cubes."""
import numpy as np
import pytest
import trimesh

from geometry.render import MeshRenderer
from geometry.types import Frame, Scene
from methods.base import load_method
from geometry.fusion import FusionConfig
from methods.gt_tsdf import GTTSDF, GTTSDFConfig

K = np.array([[80.0, 0, 39.5], [0, 80.0, 29.5], [0, 0, 1]])
HW = (60, 80)


def plane_scene(z=2.0, n=5, with_depth=True):
    """Cameras at the origin region looking down +z at the plane z = `z` (world metres)."""
    plane = trimesh.Trimesh([[-5, -5, z], [5, -5, z], [5, 5, z], [-5, 5, z]], [[0, 1, 2], [0, 2, 3]])
    r = MeshRenderer(plane)
    frames, poses = {}, []
    for i in range(n):
        T = np.eye(4)
        T[:3, 3] = [0.1 * i, 0.0, 0.0]
        d = r.depth(K, T, HW) if with_depth else None
        frames[str(i)] = Frame(str(i), np.zeros(HW + (3,), np.uint8), d, K, K, T)
        poses.append(T)
    return Scene(f"plane_{z}", list(frames), frames.__getitem__, np.stack(poses), HW, HW, K, K, gt_mesh=plane)


def test_oracle_mesh_lies_on_the_plane_at_known_depth():
    rec = GTTSDF().reconstruct(plane_scene(z=2.0))
    v = np.asarray(rec.mesh.vertices)
    assert len(rec.mesh.faces) > 100
    assert np.abs(v[:, 2] - 2.0).max() < 0.01
    assert rec.depths == {}  # an oracle: no depth maps of its own


def test_oracle_tsdf_follows_atlas_signs_and_the_4cm_grid():
    rec = GTTSDF().reconstruct(plane_scene(z=2.0))
    vol = rec.tsdf
    assert vol.voxel_size == pytest.approx(0.04)  # 4 cm, Sec. 4.1
    centres = vol.voxel_centres()
    x = np.argmin(np.abs(centres[:, 0, 0, 0] - 0.1))
    y = np.argmin(np.abs(centres[0, :, 0, 1]))
    zs = centres[0, 0, :, 2]
    front = 0  # the grid's front layer: bounds are the depth points plus a 25 cm margin
    assert zs[front] < 2.0 - 0.12  # in observed free space, beyond the truncation band
    near = np.argmin(np.abs(zs - 2.04))  # one voxel behind the surface: 1/3 of the 3-voxel truncation
    assert vol.tsdf[x, y, front] == pytest.approx(-1.0)
    assert vol.tsdf[x, y, near] == pytest.approx((zs[near] - 2.0) / 0.12, abs=0.05)


def test_oracle_ignores_depth_beyond_depth_max():
    rec = GTTSDF(config=GTTSDFConfig(fusion=FusionConfig(depth_max=3.0))).reconstruct(plane_scene(z=2.0))
    assert len(rec.mesh.faces) > 0
    with pytest.raises(ValueError, match="no valid depth"):
        GTTSDF(config=GTTSDFConfig(fusion=FusionConfig(depth_max=1.5))).reconstruct(plane_scene(z=2.0))


def test_oracle_names_the_frame_without_depth():
    with pytest.raises(ValueError, match="frame 0 has no depth"):
        GTTSDF().reconstruct(plane_scene(with_depth=False))


def test_oracle_is_registered_and_says_it_reads_gt_depth():
    m = load_method("gt-tsdf")
    assert isinstance(m, GTTSDF) and "oracle" in m.description and "GT depth" in m.description
    assert m.config_hash() != GTTSDF(config=GTTSDFConfig(fusion=FusionConfig(voxel_size=0.08))).config_hash()


def test_oracle_recall_under_the_atlas_protocol_is_above_097(tiny_synthetic_scene):
    # The atlas protocol meshes twice (the oracle's TSDF, then the trim's re-fusion of the
    # rendered mesh): rims cut a cell short at each meshing cost the oracle 0.896 recall on
    # the quick benchmark; a room seen by 20 frames must come back whole.
    from metrics.mesh import mesh_metrics

    scene = tiny_synthetic_scene
    rec = GTTSDF().reconstruct(scene)
    cameras = [(f.K_depth, f.cam_to_world, f.depth.shape) for f in scene]
    m = mesh_metrics(rec.mesh, scene.mesh(), protocol="atlas", cameras=cameras)
    assert m["recall"] >= 0.97 and m["prec"] >= 0.98, m


def test_the_oracle_fuses_the_very_volume_the_gt_preparation_fuses():
    # one declaration (geometry.fusion.reference_fusion): the oracle meshes the GT's own TSDF
    from bench.gt import GTConfig, fuse_gt_tsdf

    assert GTTSDFConfig().fusion == GTConfig().fusion
    scene = plane_scene(z=2.0)
    oracle = GTTSDF().reconstruct(scene).tsdf
    gt = fuse_gt_tsdf(scene, GTConfig(voxel_sizes=(0.04,)))[0.04]
    assert np.array_equal(oracle.origin, gt.origin) and oracle.voxel_size == gt.voxel_size
    assert np.array_equal(oracle.tsdf, gt.tsdf) and np.array_equal(oracle.weight, gt.weight)
