"""ScanNet exported-frames reader, splits, the synthetic path and `reconbench info`,
on small scenes written in the exact SensReader export layout."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from bench.datasets import DatasetError, DatasetWarning, open_dataset
from bench.datasets.splits import read_scene_list, shipped_split_path
from geometry.camera import backproject_depth
from helpers import (BAD_FRAME, COLOR_HW, DEPTH_HW, K_COLOR, K_DEPTH, N_FRAMES, PLANE_Z_MM, scannet_color,
                     scannet_pose, write_matrix, write_scannet_scene)

@pytest.fixture
def scannet_root(tmp_path):
    write_scannet_scene(tmp_path / "scans", "scene0000_00")
    write_scannet_scene(tmp_path / "scans", "scene0000_01", n=3, bad=None, mesh=False)
    write_scannet_scene(tmp_path / "scans_test", "scene0707_00", n=2, bad=None, mesh=False)  # in scannetv2_test.txt
    return tmp_path


def test_frames_with_a_minus_inf_pose_are_dropped_with_one_warning(scannet_root):
    ds = open_dataset("scannet", scannet_root, scenes=["scene0000_00"])
    with pytest.warns(DatasetWarning) as rec:
        scene = ds.load_scene("scene0000_00")
    assert len([w for w in rec if issubclass(w.category, DatasetWarning)]) == 1
    assert "scene0000_00" in str(rec[0].message) and str(BAD_FRAME) in str(rec[0].message)
    assert scene.frame_ids == [str(i) for i in range(N_FRAMES) if i != BAD_FRAME]
    assert np.isfinite(scene.poses).all() and scene.poses.shape == (N_FRAMES - 1, 4, 4)
    assert scene.meta["dropped_frames"] == 1 and scene.meta["dataset"] == "scannet"


def test_colour_and_depth_keep_their_own_sizes_and_intrinsics(scannet_root):
    scene = open_dataset("scannet", scannet_root).load_scene("scene0000_01")
    assert scene.color_hw == COLOR_HW and scene.depth_hw == DEPTH_HW
    np.testing.assert_allclose(scene.K_color, K_COLOR)
    np.testing.assert_allclose(scene.K_depth, K_DEPTH)
    f = scene.load_frame("2")
    assert f.color.shape == (*COLOR_HW, 3) and f.color.dtype == np.uint8
    assert f.depth.shape == DEPTH_HW and f.depth.dtype == np.float32
    assert np.abs(f.color.astype(int) - scannet_color(2)).mean() < 3  # JPEG, quality 95
    np.testing.assert_allclose(f.cam_to_world, scannet_pose(2))


def test_depth_is_metres_with_holes_at_zero_and_backprojects_onto_the_plane(scannet_root):
    scene = open_dataset("scannet", scannet_root).load_scene("scene0000_01")
    f = scene.load_frame("1")
    assert (f.depth[:10, :20] == 0).all()
    assert np.allclose(f.depth[10:], PLANE_Z_MM / 1000.0)
    pts = backproject_depth(f.depth, f.K_depth, f.cam_to_world)
    assert len(pts) == DEPTH_HW[0] * DEPTH_HW[1] - 200
    np.testing.assert_allclose(pts[:, 2], scannet_pose(1)[2, 3] + 2.0, atol=1e-6)  # world z of the plane


def test_stride_counts_over_the_recording_then_drops_bad_poses_and_caps_frames(scannet_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        s = open_dataset("scannet", scannet_root, stride=3).load_scene("scene0000_00")
        assert s.frame_ids == ["0"]  # frames 0 and 3; 3 has a -inf pose
        s = open_dataset("scannet", scannet_root, stride=2, max_frames=2).load_scene("scene0000_00")
        assert s.frame_ids == ["0", "2"]
        np.testing.assert_allclose(s.poses[1], scannet_pose(2))


def test_gt_mesh_loads_lazily_from_vh_clean_2(scannet_root):
    ds = open_dataset("scannet", scannet_root)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        scene = ds.load_scene("scene0000_00")
    mesh = scene.mesh()
    assert isinstance(mesh, trimesh.Trimesh)
    np.testing.assert_allclose(mesh.extents, (2, 3, 1))
    assert ds.load_scene("scene0000_01").load_gt_mesh is None
    assert scene.meta["axis_alignment"][0][3] == 0.5


def test_intrinsics_are_rescaled_when_the_export_resized_the_images(scannet_root):
    d = scannet_root / "scans" / "scene0000_01"
    text = (d / "scene0000_01.txt").read_text()
    text = text.replace(f"colorWidth = {COLOR_HW[1]}", f"colorWidth = {2 * COLOR_HW[1]}")
    text = text.replace(f"colorHeight = {COLOR_HW[0]}", f"colorHeight = {2 * COLOR_HW[0]}")
    (d / "scene0000_01.txt").write_text(text)
    scene = open_dataset("scannet", scannet_root).load_scene("scene0000_01")
    assert scene.K_color[0, 0] == pytest.approx(K_COLOR[0, 0] / 2)
    assert scene.K_color[0, 2] == pytest.approx((K_COLOR[0, 2] + 0.5) / 2 - 0.5)
    np.testing.assert_allclose(scene.K_depth, K_DEPTH)


def test_scenes_are_found_in_scans_and_scans_test_and_selected_by_split(scannet_root, tmp_path):
    ds = open_dataset("scannet", scannet_root)
    assert ds.scene_names == ["scene0000_00", "scene0000_01", "scene0707_00"]
    ds = open_dataset("scannet", scannet_root, split="test", scenes=["scene0707_00"])
    assert ds.scene_names == ["scene0707_00"] and len(ds) == 1
    lst = tmp_path / "mine.txt"
    lst.write_text("scene0000_01\n# a comment\n\nscene0000_00\n")
    assert open_dataset("scannet", scannet_root, split=str(lst)).scene_names == ["scene0000_01", "scene0000_00"]


def test_a_split_naming_absent_scenes_lists_the_first_missing(scannet_root):
    with pytest.raises(DatasetError, match=r"99 of 100 scenes of split 'test' .*missing: scene0708_00"):
        open_dataset("scannet", scannet_root, split="test")
    with pytest.raises(DatasetError, match="scene0000_00 are not of split 'test'"):
        open_dataset("scannet", scannet_root, split="test", scenes=["scene0000_00"])
    with pytest.raises(DatasetError, match="unknown split 'tset'"):
        open_dataset("scannet", scannet_root, split="tset")


def test_shipped_splits_have_the_published_sizes():
    sizes = {s: len(read_scene_list(shipped_split_path("scannet", s))) for s in ("train", "val", "test")}
    assert sizes == {"train": 1201, "val": 312, "test": 100}
    assert len(read_scene_list(shipped_split_path("7scenes", "test"))) == 13


# ------------------------------------------------------------------ bad input


def _err(root, match):
    with pytest.raises(DatasetError, match=match):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)
            scene = open_dataset("scannet", root).load_scene("scene0000_01")
            for f in scene:
                pass


def test_missing_intrinsics_is_one_clear_error(scannet_root):
    (scannet_root / "scans/scene0000_01/intrinsic/intrinsic_depth.txt").unlink()
    _err(scannet_root, r"ScanNetReader: scene0000_01/intrinsic/intrinsic_depth.txt is missing")


def test_a_pose_file_with_three_rows_names_the_file(scannet_root):
    write_matrix(scannet_root / "scans/scene0000_01/pose/1.txt", np.eye(4)[:3])
    _err(scannet_root, r"ScanNetReader: scene0000_01/pose/1.txt has 3 rows of 4 numbers, expected 4x4")


def test_an_8bit_depth_png_is_rejected(scannet_root):
    Image.fromarray(np.full(DEPTH_HW, 20, np.uint8)).save(scannet_root / "scans/scene0000_01/depth/2.png")
    _err(scannet_root, r"scene0000_01/depth/2.png has image mode L \(8-bit greyscale\), expected a 16-bit")


def test_a_depth_png_of_another_size_is_rejected(scannet_root):
    Image.fromarray(np.ones((30, 40), np.uint16)).save(scannet_root / "scans/scene0000_01/depth/1.png")
    _err(scannet_root, r"scene0000_01/depth/1.png is 30x40 \(HxW\), but the scene's depth images are 60x80")


def test_an_empty_scene_and_missing_frames_are_errors(scannet_root):
    (scannet_root / "scans/scene0000_01/color/2.jpg").unlink()
    _err(scannet_root, r"scene0000_01/color/ lacks 1 frames that pose/ has \(first: 2")
    for p in (scannet_root / "scans/scene0000_01/pose").iterdir():
        p.unlink()
    _err(scannet_root, r"scene scene0000_01 is empty")


def test_a_corrupt_colour_image_names_the_file(scannet_root):
    (scannet_root / "scans/scene0000_01/color/1.jpg").write_bytes(b"not a jpeg")
    _err(scannet_root, r"scene0000_01/color/1.jpg is not a readable image")


def test_all_poses_invalid_is_an_error_not_an_empty_scene(tmp_path):
    d = write_scannet_scene(tmp_path / "scans", "scene0000_01", n=2, bad=None, mesh=False)
    for i in range(2):
        write_matrix(d / "pose" / f"{i}.txt", np.full((4, 4), -np.inf))
    _err(tmp_path, "has no frame with a finite pose")


# ------------------------------------------------------------------ synthetic and info


def _write_synthetic(root: Path) -> Path:
    write_scannet_scene(root / "scans", "room_000", n=2, bad=None, mesh=True, meta=False)
    write_scannet_scene(root / "scans", "room_001", n=3, bad=None, mesh=True, meta=False)
    (root / "splits").mkdir()
    (root / "splits" / "val.txt").write_text("room_001\n")
    (root / "splits" / "test.txt").write_text("room_000\nroom_001\n")
    return root


def test_synthetic_reads_the_scannet_layout_with_its_own_split_files(tmp_path):
    root = _write_synthetic(tmp_path / "synthetic")
    ds = open_dataset("synthetic", root=root, split="val")
    assert ds.name == "synthetic" and ds.scene_names == ["room_001"]
    scene = ds.load_scene("room_001")
    assert scene.meta["dataset"] == "synthetic" and len(scene) == 3


def test_synthetic_without_root_asks_the_generator_for_the_split(tmp_path, monkeypatch):
    import bench.synthetic

    root = _write_synthetic(tmp_path / "synthetic")
    calls = []

    def ensure_split(split, data_dir=None, quick=False):
        calls.append((split, data_dir, quick))
        return root

    monkeypatch.setattr(bench.synthetic, "ensure_split", ensure_split, raising=False)
    ds = open_dataset("synthetic", split="test", data_dir=tmp_path, quick=True)
    assert calls == [("test", tmp_path, True)]
    assert ds.scene_names == ["room_000", "room_001"]


def test_info_lists_scenes_with_frame_counts_after_dropping_bad_poses(scannet_root, capsys):
    from bench.cli import main

    assert main(["info", "--dataset", "scannet", "--root", str(scannet_root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["scene"]: r for r in out["scenes"]}
    assert rows["scene0000_00"]["frames"] == N_FRAMES - 1 and rows["scene0000_00"]["dropped"] == 1
    assert rows["scene0000_00"]["color_hw"] == list(COLOR_HW) and rows["scene0000_00"]["depth_hw"] == list(DEPTH_HW)
    np.testing.assert_allclose(rows["scene0707_00"]["K_depth"], K_DEPTH)
    assert main(["info", "--dataset", "scannet", "--root", str(scannet_root)]) == 0
    table = capsys.readouterr().out
    assert "scene0000_00" in table and "3 scenes, 10 frames" in table


def test_info_reports_bad_input_as_one_line(scannet_root, capsys):
    from bench.cli import main

    (scannet_root / "scans/scene0000_01/intrinsic/intrinsic_color.txt").write_text("1 0\n0 1\n")
    assert main(["info", "--dataset", "scannet", "--root", str(scannet_root), "--scenes", "scene0000_01"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("reconbench info: error: ScanNetReader: scene0000_01/intrinsic/intrinsic_color.txt "
                   "has 2 rows of 2 numbers, expected 4x4 or 3x3")


def test_scenes_pickle_so_that_data_loader_workers_can_read_frames(scannet_root):
    import pickle

    scene = pickle.loads(pickle.dumps(open_dataset("scannet", scannet_root).load_scene("scene0000_01")))
    np.testing.assert_allclose(scene.load_frame("1").depth[10:], PLANE_Z_MM / 1000.0)


def test_a_half_written_hidden_scene_folder_is_not_a_scene(scannet_root):
    write_scannet_scene(scannet_root / "scans", ".scene0000_02.x1y2.tmp", n=1, bad=None, mesh=False)
    assert ".scene0000_02.x1y2.tmp" not in open_dataset("scannet", scannet_root).scene_names


# ------------------------------------------------------------------ poses and calibration that are not what they claim


def _turned_pose(i: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = scannet_pose(i)
    T[:3, :3] = Rotation.from_rotvec([0.3 + 0.1 * i, -0.7, 0.2 * i]).as_matrix()
    return T


def test_poses_printed_with_six_decimals_are_handed_on_as_exact_rotations(tmp_path):
    d = write_scannet_scene(tmp_path / "scans", "scene0000_01", n=3, bad=None, mesh=False)
    for i in range(3):
        write_matrix(d / "pose" / f"{i}.txt", _turned_pose(i))  # %f, as ScanNet: R R^T off I by ~1e-6
    printed = np.loadtxt(d / "pose" / "1.txt")
    R = printed[:3, :3]
    assert np.abs(R @ R.T - np.eye(3)).max() > 1e-8  # the file itself is not orthonormal
    scene = open_dataset("scannet", tmp_path).load_scene("scene0000_01")
    for T in (*scene.poses, scene.load_frame("1").cam_to_world):
        R = T[:3, :3]
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-12 and np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(scene.poses[1], printed, atol=2e-6)  # the nearest rotation: the same pose
    np.testing.assert_array_equal(scene.load_frame("1").cam_to_world, scene.poses[1])


@pytest.mark.parametrize("pose, why", [
    (np.zeros((4, 4)), "its rotation is all zero"),
    (np.diag([1.5, 1.5, 1.5, 1.0]), "scaled or sheared"),
    (np.array([[1, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "scaled or sheared"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "a reflection"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1.0]]), "bottom row is 0 0 0.5 1"),
])
def test_a_pose_that_is_not_rigid_is_an_error_naming_the_file(scannet_root, pose, why):
    write_matrix(scannet_root / "scans/scene0000_01/pose/1.txt", pose)
    _err(scannet_root, rf"ScanNetReader: scene0000_01/pose/1.txt is not a rigid camera pose: .*{why}")


def test_metadata_announcing_images_of_height_zero_is_an_error_naming_the_file(scannet_root):
    meta = scannet_root / "scans/scene0000_01/scene0000_01.txt"
    meta.write_text(meta.read_text().replace(f"depthHeight = {DEPTH_HW[0]}", "depthHeight = 0"))
    _err(scannet_root, r"scene0000_01/scene0000_01.txt gives depth images of 0x80 \(HxW\); both must be positive")


def test_a_principal_point_outside_the_image_is_an_error_naming_the_file(scannet_root):
    M = np.eye(4)
    M[:3, :3] = K_DEPTH
    M[0, 2] = -5000.0
    write_matrix(scannet_root / "scans/scene0000_01/intrinsic/intrinsic_depth.txt", M)
    _err(scannet_root, r"scene0000_01/intrinsic/intrinsic_depth.txt puts the principal point at \(cx, cy\) = "
                       r"\(-5000, 29.8\), outside the 60x80 \(HxW\) images")


def test_zero_intrinsics_are_an_error_naming_the_file(scannet_root):
    write_matrix(scannet_root / "scans/scene0000_01/intrinsic/intrinsic_color.txt", np.zeros((4, 4)))
    _err(scannet_root, r"scene0000_01/intrinsic/intrinsic_color.txt is not a pinhole intrinsic matrix")
