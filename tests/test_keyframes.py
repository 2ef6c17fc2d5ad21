import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geometry.keyframes import key_frame_indices, path_stats, relative_motion


def pose(x=0.0, yaw_deg=0.0):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix()
    T[0, 3] = x
    return T


def test_a_key_frame_each_time_the_camera_moved_more_than_10_cm():
    # 3 cm steps: 9 cm is not enough, 12 cm is: frames 0, 4, 8, ... are key frames
    poses = [pose(x=0.03 * i) for i in range(25)]
    assert key_frame_indices(poses, 0.1, 15) == [0, 4, 8, 12, 16, 20, 24]
    assert key_frame_indices(poses, 0.2, 15) == [0, 7, 14, 21]


def test_a_key_frame_each_time_the_camera_turned_more_than_15_degrees():
    poses = np.stack([pose(yaw_deg=4.0 * i) for i in range(10)])  # 4 deg steps, no translation
    assert key_frame_indices(poses, 0.1, 15) == [0, 4, 8]
    # the rotation is measured from the last key frame, not the previous frame
    assert relative_motion(poses[0], poses[4]) == pytest.approx((0.0, 16.0))


def test_non_finite_poses_are_never_key_frames():
    poses = [pose(x=0.0), np.full((4, 4), -np.inf), pose(x=0.5)]
    assert key_frame_indices(poses) == [0, 2]
    assert key_frame_indices([np.full((4, 4), np.nan), pose(x=0.0)]) == [1]


def test_path_length_and_median_baseline_of_a_known_path():
    steps = [0.0, 0.01, 0.03, 0.06, 0.16]  # baselines 0.01, 0.02, 0.03, 0.10
    s = path_stats([pose(x=x) for x in steps])
    assert s["path_length_m"] == pytest.approx(0.16)
    assert s["median_baseline_m"] == pytest.approx(0.025)
    assert s["median_rotation_deg"] == pytest.approx(0.0, abs=1e-6)
    assert path_stats([pose()])["path_length_m"] == 0.0
