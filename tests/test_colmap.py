"""The colmap method: COLMAP's .bin dense maps, the workspace, known-pose triangulation,
fusion and meshing from given depth maps, and the failure path."""
import os
import signal

import numpy as np
import pytest
import torch

from geometry.camera import scale_intrinsics
from geometry.render import MeshRenderer, distance_to_mesh
from methods.colmap import Colmap, ColmapConfig
from methods.colmap.config import stereo_kind
from methods.colmap.dense import fusion_stage, load_mesh, poisson_stage
from methods.colmap.io import Workspace, import_pycolmap, read_dense_map, write_dense_map
from methods.colmap.sparse import K_from_colmap, colmap_camera_params, sparse_with_known_poses, write_images
from methods.stereo.zncc import depth_normals

pytest.importorskip("pycolmap")
pycolmap = import_pycolmap()  # quiet logging


def test_dense_map_bin_round_trip_is_exact(tmp_path, rng):
    depth = rng.uniform(0.3, 9.0, (7, 11)).astype(np.float32)
    depth[2, 3] = 0
    normals = rng.standard_normal((7, 11, 3)).astype(np.float32)
    write_dense_map(tmp_path / "d.bin", depth)
    write_dense_map(tmp_path / "n.bin", normals)
    back_d = read_dense_map(tmp_path / "d.bin")
    back_n = read_dense_map(tmp_path / "n.bin")
    assert back_d.dtype == np.float32 and np.array_equal(back_d, depth)
    assert np.array_equal(back_n, normals)


def test_dense_map_layout_is_colmaps_header_then_column_major_floats(tmp_path):
    a = np.arange(2 * 3 * 2, dtype=np.float32).reshape(2, 3, 2)  # H=2, W=3, C=2
    write_dense_map(tmp_path / "m.bin", a)
    raw = (tmp_path / "m.bin").read_bytes()
    assert raw.startswith(b"3&2&2&")
    values = np.frombuffer(raw[len(b"3&2&2&"):], "<f4")
    # COLMAP's Mat: index = c * W * H + row * W + col (read_write_dense.py's order="F" on (W, H, C))
    np.testing.assert_array_equal(values, a.reshape(-1, 3, 2).transpose(2, 0, 1).ravel())
    np.testing.assert_array_equal(values.reshape((3, 2, 2), order="F").transpose(1, 0, 2), a)


def test_a_broken_dense_map_names_the_file(tmp_path):
    p = tmp_path / "broken.geometric.bin"
    p.write_bytes(b"4&4&1&" + b"\0" * 12)
    with pytest.raises(ValueError, match="broken.geometric.bin.*4x4x1"):
        read_dense_map(p)
    p.write_bytes(b"not a map at all")
    with pytest.raises(ValueError, match="broken.geometric.bin.*header"):
        read_dense_map(p)


def test_camera_parameters_move_pixel_centres_to_colmaps_convention():
    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    assert colmap_camera_params(K) == [100.0, 100.0, 80.0, 60.0]
    np.testing.assert_allclose(K_from_colmap([100.0, 100.0, 80.0, 60.0], (120, 160), (120, 160)), K)
    np.testing.assert_allclose(K_from_colmap([100.0, 100.0, 80.0, 60.0], (120, 160), (60, 80)),
                               scale_intrinsics(K, (120, 160), (60, 80)))


def test_the_stereo_that_runs_is_named_and_never_silently_substituted():
    assert stereo_kind(ColmapConfig(), has_cuda=False) == "planesweep"
    assert stereo_kind(ColmapConfig(), has_cuda=True) == "patchmatch"
    assert stereo_kind(ColmapConfig(stereo="planesweep"), has_cuda=True) == "planesweep"
    with pytest.raises(RuntimeError, match="CUDA build of pycolmap"):
        stereo_kind(ColmapConfig(stereo="patchmatch"), has_cuda=False)
    assert Colmap().config == ColmapConfig()  # no default YAML: the dataclass is the default


@pytest.fixture(scope="module")
def sparse_scene(tmp_path_factory):
    """A rendered room (seed 0) at the paper's 480 x 640 input, 12 frames 10 cm apart,
    through SIFT, exhaustive matching and triangulation with the known poses."""
    from bench.synthetic import make_scene

    scene = make_scene(seed=0, n_frames=12, hw=(480, 640))
    ws = Workspace(tmp_path_factory.mktemp("colmap")).make()
    cfg = ColmapConfig(max_num_features=4096)
    names, K = write_images(scene, ws, (480, 640))
    sparse, facts = sparse_with_known_poses(pycolmap, ws, names, K, scene.poses, cfg, pycolmap.Device.cpu)
    return scene, ws, names, K, sparse, facts


def test_workspace_holds_images_database_and_the_known_pose_model(sparse_scene):
    scene, ws, names, K, sparse, facts = sparse_scene
    assert sorted(p.name for p in ws.images.iterdir()) == names == [f"{i:05d}.png" for i in range(12)]
    assert ws.database.is_file() and facts["matching"] == "exhaustive"
    assert {p.name for p in ws.sparse.iterdir()} >= {"cameras.bin", "images.bin", "points3D.bin"}
    # the model holds the dataset's poses, untouched
    for image in sparse.images.values():
        i = names.index(image.name)
        cam_from_world = image.cam_from_world().matrix() if callable(image.cam_from_world) else image.cam_from_world.matrix()
        np.testing.assert_allclose(cam_from_world, np.linalg.inv(scene.poses[i])[:3], atol=1e-9)
    cam = next(iter(sparse.cameras.values()))
    np.testing.assert_allclose(cam.params, colmap_camera_params(K))


def test_known_pose_triangulation_lies_within_1cm_of_the_mesh(sparse_scene):
    """Measured: 385 points, median 5.6 mm (at 240 x 320 SIFT localisation alone puts it
    near 2 cm: the depth error of a 0.5 px match grows as z^2 / (f b))."""
    scene, _, _, _, sparse, _ = sparse_scene
    pts = np.array([p.xyz for p in sparse.points3D.values()])
    assert len(pts) > 300
    assert np.median(distance_to_mesh(scene.mesh(), pts)) < 0.01


def test_fusion_and_meshing_of_given_depth_maps_rebuild_the_room(sparse_scene):
    """Exact (rendered) depth maps, written in COLMAP's format, through the stages the
    method runs (COLMAP's own stereo_fusion, then poisson_meshing, then the mesh read back):
    the mesh lies on the room, and fusion names the dense camera of every image."""
    scene, ws, names, K, _, _ = sparse_scene
    pycolmap.undistort_images(ws.dense, ws.sparse, ws.images)
    assert (ws.dense / "stereo" / "fusion.cfg").is_file()
    hw = (120, 160)
    Kd = scale_intrinsics(K, (480, 640), hw)
    renderer = MeshRenderer(scene.mesh())
    for i, name in enumerate(names):
        depth = renderer.depth(Kd, scene.poses[i], hw)
        write_dense_map(ws.depth_map(name), depth)
        write_dense_map(ws.normal_map(name), depth_normals(torch.from_numpy(depth), torch.from_numpy(Kd)).numpy())
    cfg = ColmapConfig()
    n_fused, cameras = fusion_stage(str(ws.root), cfg)
    assert n_fused > cfg.poisson_min_points and ws.fused.is_file()
    assert set(cameras) == set(names) and all(c[1:] == (480, 640) for c in cameras.values())
    poisson_stage(str(ws.root), cfg)
    mesh = load_mesh(ws)
    assert ws.meshed.is_file() and mesh is not None
    dist = distance_to_mesh(scene.mesh(), mesh.vertices)
    assert np.median(dist) < 0.01
    assert (dist < 0.05).mean() > 0.9


def _blank_scene(n=4, hw=(120, 160)):
    from geometry.types import Frame, Scene

    K = np.array([[144.0, 0, 79.5], [0, 144.0, 59.5], [0, 0, 1]])
    poses = np.stack([np.eye(4)] * n)
    poses[:, 0, 3] = 0.1 * np.arange(n)
    frames = {str(i): Frame(str(i), np.full((*hw, 3), 120, np.uint8), None, K, K, poses[i]) for i in range(n)}
    return Scene("blank", list(frames), frames.__getitem__, poses, hw, hw, K, K)


def test_a_scene_colmap_cannot_triangulate_gives_an_empty_reconstruction_with_the_reason():
    rec = Colmap().reconstruct(_blank_scene())
    assert rec.mesh is None and not rec.depths
    assert rec.label == "colmap (planesweep)"
    assert "too few matches" in rec.info["reason"] and rec.info["sparse_points"] == 0


def test_colmap_reconstructs_a_tiny_synthetic_room(tiny_synthetic_scene, tmp_path):
    scene = tiny_synthetic_scene
    rec = Colmap(config={"workspace": str(tmp_path)}).reconstruct(scene)
    assert rec.label == "colmap (planesweep)" and rec.info["stereo"] == "planesweep"
    assert rec.mesh is not None, rec.info
    dist = distance_to_mesh(scene.mesh(), rec.mesh.vertices)
    assert np.median(dist) < 0.03
    # the geometric depth maps fusion read feed the 2D metrics, beyond 5 m dropped
    assert set(rec.depths) == set(scene.frame_ids)
    pred = rec.depths[scene.frame_ids[5]]
    assert pred.depth_m.max() <= 5.0
    gt, _ = scene.frame(5).depth_at(pred.depth_m.shape)
    m = (gt > 0) & (pred.depth_m > 0)
    assert np.median(np.abs(pred.depth_m[m] - gt[m]) / gt[m]) < 0.03
    assert (tmp_path / scene.name / "dense" / "meshed-poisson.ply").is_file()


def _segfault_in_poisson(root, cfg):
    from methods.colmap.isolate import stage

    stage("poisson_meshing")
    os.kill(os.getpid(), signal.SIGSEGV)


def _sparse_ok(root, names, K, poses, cfg, use_cuda):
    return 500, {"matching": "exhaustive", "verified_pairs": 10}


def _fusion_5000(root, cfg):
    return 5000, {}


def _fusion_7(root, cfg):
    return 7, {}  # the 7 points of issue 13


def _no_stereo(*args, **kwargs):
    return {}


def test_a_segfault_in_poisson_meshing_is_the_scenes_failed_row_naming_stage_and_signal(tmp_path, monkeypatch):
    # the stages run in a spawned child: a signal there ends the child, not this process
    import methods.colmap.method as colmap
    from bench.evaluate import EvalConfig
    from bench.runner import run_scene

    monkeypatch.setattr(colmap, "sparse_stage", _sparse_ok)
    monkeypatch.setattr(colmap, "planesweep_into_workspace", _no_stereo)
    monkeypatch.setattr(colmap, "fusion_stage", _fusion_5000)
    monkeypatch.setattr(colmap, "poisson_stage", _segfault_in_poisson)
    row = run_scene(Colmap(), _blank_scene(), "synthetic", tmp_path, EvalConfig())
    assert row["status"] == "failed"
    assert "colmap: poisson_meshing died with SIGSEGV" in row["error"]


def test_a_cloud_too_small_to_mesh_is_refused_before_poisson(monkeypatch):
    import methods.colmap.method as colmap

    monkeypatch.setattr(colmap, "sparse_stage", _sparse_ok)
    monkeypatch.setattr(colmap, "planesweep_into_workspace", _no_stereo)
    monkeypatch.setattr(colmap, "fusion_stage", _fusion_7)
    monkeypatch.setattr(colmap, "poisson_stage", _segfault_in_poisson)  # would kill this process inline
    rec = Colmap(overrides=["isolate=false"]).reconstruct(_blank_scene())
    assert rec.mesh is None
    assert "kept 7 points (< poisson_min_points 1000)" in rec.info["reason"] and "Poisson not run" in rec.info["reason"]


def test_plane_sweep_normals_agree_within_colmaps_fusion_tolerance_despite_depth_noise():
    # COLMAP's fusion drops a pixel whose normal differs from the fused point's by more
    # than max_normal_error: normals of a plane seen with 1 % depth noise must be close
    from methods.colmap.dense import window_normals

    h, w = 120, 160
    K = np.array([[144.0, 0, 79.5], [0, 144.0, 59.5], [0, 0, 1]])
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)  # facing the camera
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    depth = (-2.0 / (rays @ n)).astype(np.float32)  # the plane n . X = -2 (2 m away)
    depth *= 1 + 0.01 * np.random.default_rng(0).standard_normal(depth.shape).astype(np.float32)

    def angle_deg(normals):
        inner = normals[5:-5, 5:-5].reshape(-1, 3)
        return np.degrees(np.arccos(np.clip(inner @ n, -1, 1)))

    ours = angle_deg(window_normals(depth, K, 7))
    central = angle_deg(depth_normals(torch.from_numpy(depth), torch.from_numpy(K)).numpy())
    assert np.percentile(ours, 90) < ColmapConfig().fusion_max_normal_error
    assert np.median(central) > 2 * np.median(ours)
