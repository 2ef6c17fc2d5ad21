import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geometry.frame_selection import path_stats


def pose(x=0.0, yaw_deg=0.0):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix()
    T[0, 3] = x
    return T


def test_path_length_and_median_baseline_of_a_known_path():
    steps = [0.0, 0.01, 0.03, 0.06, 0.16]  # baselines 0.01, 0.02, 0.03, 0.10
    s = path_stats(np.stack([pose(x=x, yaw_deg=2.0 * i) for i, x in enumerate(steps)]))
    assert s["path_length_m"] == pytest.approx(0.16)
    assert s["median_baseline_m"] == pytest.approx(0.025)
    assert s["median_rotation_deg"] == pytest.approx(2.0)
    assert path_stats(pose()[None])["path_length_m"] == 0.0
