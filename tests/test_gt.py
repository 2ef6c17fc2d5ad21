"""GT preparation as Atlas prepares ScanNet: fused GT TSDFs at 4/8/16 cm, cached."""
import dataclasses

import numpy as np
import pytest

import bench.gt as gt
from bench.gt import GTConfig, attach_gt, prepare_scene
from geometry.fusion import FusionConfig
from geometry.camera import backproject_depth
from geometry.render import distance_to_mesh
from geometry.tsdf import tsdf_to_mesh


@pytest.fixture(scope="module")
def prepared(tiny_synthetic_scene, tmp_path_factory):
    cache = tmp_path_factory.mktemp("gt")
    return tiny_synthetic_scene, cache, prepare_scene(tiny_synthetic_scene, cache)


def test_gt_tsdf_at_4cm_meshes_to_within_a_centimetre_of_the_gt_mesh(prepared):
    scene, _, volumes = prepared
    assert sorted(volumes) == [0.04, 0.08, 0.16]
    mesh = tsdf_to_mesh(volumes[0.04])
    assert len(mesh.vertices) > 1000
    d = distance_to_mesh(scene.mesh(), np.asarray(mesh.vertices))
    assert np.median(d) < 0.01


def test_gt_tsdf_is_minus_one_in_observed_free_space_and_positive_behind_surfaces(prepared):
    scene, _, volumes = prepared
    vol = volumes[0.04]
    trunc = 3 * 0.04
    for frame in list(scene)[::5]:
        h, w = frame.depth.shape
        v, u = np.mgrid[h // 4 : 3 * h // 4 : 8, w // 4 : 3 * w // 4 : 8].reshape(2, -1)
        z = frame.depth[v, u]
        ok = (z > 1.0) & (z < 2.8)
        K, T = frame.K_depth, frame.cam_to_world
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(z)], -1)[ok]

        def at(depths):
            pts = (rays * depths[:, None]) @ T[:3, :3].T + T[:3, 3]
            idx = np.rint((pts - vol.origin) / vol.voxel_size).astype(int)
            return vol.tsdf[idx[:, 0], idx[:, 1], idx[:, 2]], vol.weight[idx[:, 0], idx[:, 1], idx[:, 2]]

        free, wf = at(z[ok] * 0.5)  # half-way to the surface: observed free space
        assert np.all(wf > 0) and np.all(free == -1.0)
        behind, wb = at(z[ok] + trunc / 2)  # half a truncation behind the surface
        assert np.mean(behind[wb > 0] > 0) > 0.9


def test_the_three_grids_share_the_bounds_of_the_depth_points(prepared):
    scene, _, volumes = prepared
    lo = [v.origin for v in volumes.values()]
    hi = [v.origin + (np.array(v.shape) - 1) * v.voxel_size for v in volumes.values()]
    np.testing.assert_allclose(lo, [lo[0]] * 3, atol=0.16 + 1e-9)
    np.testing.assert_allclose(hi, [hi[0]] * 3, atol=0.16 + 1e-9)
    pts = np.concatenate([backproject_depth(np.where(f.depth <= 3.0, f.depth, 0), f.K_depth, f.cam_to_world) for f in scene])
    inside = np.all((pts > lo[0]) & (pts < hi[0]), axis=1)
    assert inside.mean() > 0.99  # 0.5 / 99.5 % quantiles plus a margin hold nearly every point


def test_prepare_reads_the_cache_on_a_second_call_and_refuses_it_for_another_config(prepared, monkeypatch):
    scene, cache, volumes = prepared
    assert (cache / scene.name / "tsdf_04cm.npz").exists() and (cache / scene.name / "tsdf_16cm.npz").exists()

    def no_fusion(*a, **k):
        raise AssertionError("fused again although the cache is valid")

    monkeypatch.setattr(gt, "fuse_tsdfs", no_fusion)
    again = prepare_scene(scene, cache)
    for v in volumes:
        np.testing.assert_array_equal(again[v].tsdf, volumes[v].tsdf)
        np.testing.assert_array_equal(again[v].origin, volumes[v].origin)
    with pytest.raises(AssertionError, match="fused again"):
        prepare_scene(scene, cache, GTConfig(fusion=FusionConfig(bounds_margin=0.25, trunc_voxels=4.0)))
    with pytest.raises(AssertionError, match="fused again"):
        prepare_scene(scene.subset(range(10)), cache)  # other frames, other GT


def test_attach_gt_meshes_the_tsdf_only_when_the_dataset_has_no_mesh(prepared):
    scene, cache, volumes = prepared
    no_mesh = dataclasses.replace(scene, gt_mesh=None, load_gt_mesh=None, gt_tsdf=None)
    attach_gt(no_mesh, cache)
    assert no_mesh.gt_tsdf.voxel_size == 0.04
    np.testing.assert_array_equal(no_mesh.gt_tsdf.tsdf, volumes[0.04].tsdf)
    assert len(no_mesh.gt_mesh.faces) == len(tsdf_to_mesh(volumes[0.04], extend=1).faces)
    assert (cache / scene.name / "mesh_04cm.ply").exists()
    # the oracle fuses the same depth into the same volume and meshes it the same way: its
    # mesh is the reference, so its precision is the protocol's own ceiling
    from methods.base import load_method

    oracle = load_method("gt-tsdf").reconstruct(no_mesh).mesh
    assert sorted(map(tuple, np.round(oracle.vertices, 6))) == sorted(map(tuple, np.round(no_mesh.gt_mesh.vertices, 6)))
    with_mesh = dataclasses.replace(scene, gt_mesh=None, gt_tsdf=None)
    attach_gt(with_mesh, cache, voxel_size=0.08)
    assert with_mesh.gt_tsdf.voxel_size == 0.08 and with_mesh.gt_mesh is None  # the dataset's mesh, loaded on use
    with pytest.raises(ValueError, match="not prepared"):
        attach_gt(with_mesh, cache, voxel_size=0.02)


def test_prepare_command_fills_the_cache_for_a_dataset(tmp_path):
    from bench.cli import main
    from bench.synthetic import generate_split
    from bench.synthetic.config import SyntheticConfig

    cfg = SyntheticConfig(test_scenes=1, frames=4, color_hw=(48, 64), depth_hw=(48, 64), gt_ray_hw=(48, 64))
    root = generate_split(tmp_path / "data", "test", cfg, progress=False)
    out = tmp_path / "out"
    assert main(["prepare", "--dataset", "synthetic", "--root", str(root), "--split", "test", "--out", str(out)]) == 0
    folder = out / "gt" / "synthetic" / "synth_test_0000"
    assert sorted(p.name for p in folder.glob("tsdf_*.npz")) == ["tsdf_04cm.npz", "tsdf_08cm.npz", "tsdf_16cm.npz"]


def test_the_gt_cache_is_refused_for_other_depth_with_the_same_frames_and_poses(prepared, monkeypatch):
    scene, cache, _ = prepared
    load = scene.load_frame

    def farther(fid):
        f = load(fid)
        return dataclasses.replace(f, depth=f.depth * np.float32(1.1))

    other_depth = dataclasses.replace(scene, load_frame=farther)  # same ids, same poses, other depth content

    def no_fusion(*a, **k):
        raise AssertionError("fused again")

    monkeypatch.setattr(gt, "fuse_tsdfs", no_fusion)
    prepare_scene(scene, cache)  # the same depth: cached
    with pytest.raises(AssertionError, match="fused again"):
        prepare_scene(other_depth, cache)
