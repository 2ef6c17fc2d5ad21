"""Key frames and trajectory statistics of a camera path (pure functions over poses).

The key-frame rule is NeuralRecon's (and the one Atlas-style pipelines use on video): the
first frame is a key frame, and a later frame becomes one once the camera has moved more
than `max_translation_m` or turned more than `max_rotation_deg` since the last key frame.
"""
from __future__ import annotations

import numpy as np

KEY_FRAME_TRANSLATION_M = 0.1  # NeuralRecon's key-frame distance (min_distance)
KEY_FRAME_ROTATION_DEG = 15.0  # NeuralRecon's key-frame angle (min_angle)


def relative_motion(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(translation in metres, rotation in degrees) between two 4x4 cam_to_world poses."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    dist = float(np.linalg.norm(b[:3, 3] - a[:3, 3]))
    R = a[:3, :3].T @ b[:3, :3]
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return dist, float(np.degrees(np.arccos(cos)))


def key_frame_indices(cam_to_world, max_translation_m: float = KEY_FRAME_TRANSLATION_M,
                      max_rotation_deg: float = KEY_FRAME_ROTATION_DEG) -> list[int]:
    """Indices of the key frames of a path of N 4x4 cam_to_world poses (list or N x 4 x 4).

    The first finite pose is a key frame; a later one is kept when its translation from
    the last key frame exceeds `max_translation_m` or its rotation exceeds
    `max_rotation_deg`. Poses with a non-finite entry are never key frames.
    """
    if max_translation_m < 0 or max_rotation_deg < 0:
        raise ValueError(f"key-frame thresholds must be >= 0, got {max_translation_m} m, {max_rotation_deg} deg")
    poses = np.asarray(cam_to_world, dtype=np.float64).reshape(-1, 4, 4)
    keep: list[int] = []
    last = None
    for i, T in enumerate(poses):
        if not np.isfinite(T).all():
            continue
        if last is None:
            keep.append(i)
            last = T
            continue
        dist, angle = relative_motion(last, T)
        if dist > max_translation_m or angle > max_rotation_deg:
            keep.append(i)
            last = T
    return keep


def path_stats(cam_to_world) -> dict:
    """Path length (m, sum of consecutive camera-centre distances), median baseline (m)
    and median rotation (deg) between consecutive frames, of N 4x4 finite poses."""
    poses = np.asarray(cam_to_world, dtype=np.float64).reshape(-1, 4, 4)
    poses = poses[np.isfinite(poses).all(axis=(1, 2))]
    if len(poses) < 2:
        return {"path_length_m": 0.0, "median_baseline_m": 0.0, "median_rotation_deg": 0.0}
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    R = np.einsum("nji,njk->nik", poses[:-1, :3, :3], poses[1:, :3, :3])  # R_a^T R_b
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return {"path_length_m": float(steps.sum()), "median_baseline_m": float(np.median(steps)),
            "median_rotation_deg": float(np.median(np.degrees(np.arccos(cos))))}
