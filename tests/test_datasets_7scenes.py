"""7-Scenes reader: on sequences written in its layout, and on the 200 real frames in
../shared/data/7scenes-sample."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from bench.datasets import DatasetError, open_dataset
from geometry.camera import backproject_depth
from helpers import SEVEN_SCENES_HW as HW, write_sequence

def test_depth_65535_is_invalid_and_becomes_zero(tmp_path):
    write_sequence(tmp_path, "chess/seq-01")
    scene = open_dataset("7scenes", tmp_path).load_scene("chess/seq-01")
    f = scene.load_frame("000002")
    assert (f.depth[100:120, 200:260] == 0).all() and (f.depth[0] == 0).all()
    assert np.allclose(f.depth[1:100], 1.5) and f.depth.dtype == np.float32
    np.testing.assert_allclose(f.K_depth, [[585, 0, 320], [0, 585, 240], [0, 0, 1]])
    np.testing.assert_allclose(f.K_color, [[525, 0, 320], [0, 525, 240], [0, 0, 1]])
    assert f.color.shape == (*HW, 3) and f.color[0, 0, 0] == 60
    # the plane 1.5 m in front of a camera at z = 0.4 lies at world z = 1.9
    np.testing.assert_allclose(backproject_depth(f.depth, f.K_depth, f.cam_to_world)[:, 2], 1.9, atol=1e-6)


def test_scene_ids_hold_a_slash_and_scene_names_do_not(tmp_path):
    write_sequence(tmp_path, "chess/seq-01", n=2)
    write_sequence(tmp_path, "chess/seq-02", n=2, color_ext=".color.jpg")
    ds = open_dataset("7scenes", tmp_path)
    assert ds.scene_names == ["chess/seq-01", "chess/seq-02"]
    scene = ds.load_scene("chess__seq-02")
    assert scene.name == "chess__seq-02" and scene.meta["scene_id"] == "chess/seq-02"
    assert scene.load_gt_mesh is None and scene.mesh() is None
    assert scene.frame_ids == ["000000", "000001"]


def test_split_test_is_the_dvmvs_sequences(tmp_path):
    write_sequence(tmp_path, "chess/seq-01", n=1)
    write_sequence(tmp_path, "chess/seq-03", n=1)  # a training sequence
    ds = open_dataset("7scenes", tmp_path, split="test", scenes=["chess__seq-01"])
    assert ds.scene_names == ["chess/seq-01"]
    with pytest.raises(DatasetError, match=r"12 of 13 scenes of split 'test' are not in .*redkitchen/seq-01"):
        open_dataset("7scenes", tmp_path, split="test")
    with pytest.raises(DatasetError, match=r"chess/seq-03 are not of split 'test'"):
        open_dataset("7scenes", tmp_path, split="test", scenes=["chess/seq-03"])


def test_bad_7scenes_input_names_the_file(tmp_path):
    d = write_sequence(tmp_path, "fire/seq-01", n=2)
    np.savetxt(d / "frame-000001.pose.txt", np.eye(4)[:, :3])
    with pytest.raises(DatasetError, match=r"SevenScenesReader: fire/seq-01/frame-000001.pose.txt has 4 rows of 3"):
        open_dataset("7scenes", tmp_path).load_scene("fire/seq-01")
    np.savetxt(d / "frame-000001.pose.txt", np.eye(4))
    Image.fromarray(np.zeros(HW, np.float32)).save(d / "frame-000001.depth.tif")
    (d / "frame-000001.depth.png").write_bytes((d / "frame-000001.depth.tif").read_bytes())
    scene = open_dataset("7scenes", tmp_path).load_scene("fire/seq-01")
    with pytest.raises(DatasetError, match=r"fire/seq-01/frame-000001.depth.png has image mode F \(32-bit float\)"):
        scene.load_frame("000001")
    (d / "frame-000000.color.png").unlink()
    with pytest.raises(DatasetError, match=r"fire/seq-01/frame-000000.color.png \(or .color.jpg\) is missing"):
        open_dataset("7scenes", tmp_path).load_scene("fire/seq-01")


def test_zipped_sequences_and_a_root_one_level_too_deep_get_a_hint(tmp_path):
    (tmp_path / "heads").mkdir()
    (tmp_path / "heads" / "seq-02.zip").write_bytes(b"PK")
    with pytest.raises(DatasetError, match=r"unzip the sequences first \(heads/seq-02.zip\)"):
        open_dataset("7scenes", tmp_path)
    write_sequence(tmp_path, "office/seq-01", n=1)
    with pytest.raises(DatasetError, match="is itself one scene: give its parent folder"):
        open_dataset("7scenes", tmp_path / "office")


def test_poses_off_orthonormal_by_1e4_become_the_nearest_rotation_and_shears_are_refused(tmp_path):
    from scipy.spatial.transform import Rotation

    d = write_sequence(tmp_path, "heads/seq-01", n=2)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.2, -0.4, 1.1]).as_matrix() + 1e-4 * np.array([[1, -2, 0], [0, 1, 3], [2, 0, -1]])
    T[:3, 3] = [0.5, 0.1, 1.2]
    np.savetxt(d / "frame-000001.pose.txt", T, delimiter="\t")
    scene = open_dataset("7scenes", tmp_path).load_scene("heads/seq-01")
    for P in (scene.poses[1], scene.load_frame("000001").cam_to_world):
        R = P[:3, :3]
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-12 and np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(P, T, atol=5e-4)
    T[:3, :3] = T[:3, :3] @ np.array([[1, 0.2, 0], [0, 1, 0], [0, 0, 1]])
    np.savetxt(d / "frame-000001.pose.txt", T, delimiter="\t")
    with pytest.raises(DatasetError, match=r"SevenScenesReader: heads/seq-01/frame-000001.pose.txt is not a rigid "
                                           r"camera pose: its rotation is scaled or sheared"):
        open_dataset("7scenes", tmp_path).load_scene("heads/seq-01")


# ------------------------------------------------------------------ the real sample


@pytest.fixture(scope="module")
def sample(shared_dir):
    root = shared_dir / "data" / "7scenes-sample"
    if not root.is_dir():
        pytest.skip(f"{root} is absent: the real 7-Scenes sample ships in the project's shared data")
    return open_dataset("7scenes", root).load_scene("sample/seq-01")


def test_real_sample_has_200_frames_at_480x640(sample):
    assert sample.name == "sample__seq-01" and len(sample) == 200
    assert sample.depth_hw == HW and sample.color_hw == HW
    assert sample.poses.shape == (200, 4, 4)
    R = sample.poses[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-3)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-3)
    steps = np.linalg.norm(np.diff(sample.poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.1  # a hand-held camera moves centimetres between frames


def test_real_sample_depth_is_metres_with_holes(sample):
    f = sample.load_frame("000000")
    assert f.depth.dtype == np.float32 and f.color.dtype == np.uint8 and f.color.shape == (*HW, 3)
    valid = f.depth[f.depth > 0]
    assert 0.01 < (f.depth == 0).mean() < 0.5  # real sensor holes
    assert 0.3 < np.median(valid) < 4.0 and valid.max() < 10.0


def test_real_sample_poses_are_camera_to_world(sample):
    """Two frames 20 apart, back-projected with cam_to_world, land on the same surface;
    with the inverse convention they would not."""
    a, b = sample.load_frame("000000"), sample.load_frame("000020")
    pa = backproject_depth(a.depth, a.K_depth, a.cam_to_world)[::7]
    pb = backproject_depth(b.depth, b.K_depth, b.cam_to_world)[::7]
    d_right = np.median(cKDTree(pa).query(pb)[0])
    wrong = np.linalg.inv(b.cam_to_world)
    d_wrong = np.median(cKDTree(pa).query(backproject_depth(b.depth, b.K_depth, wrong)[::7])[0])
    assert d_right < 0.02 and d_wrong > 2 * d_right
