"""Which frames a method sees, from the poses alone: key frames and stereo neighbours.

Key frames follow the rule Atlas and NeuralRecon apply to ScanNet: the first frame, then
a new one once the camera has moved `max_translation_m` or turned `max_rotation_deg`
since the last key frame. Stereo neighbours are chosen by pose, not by index, so that a
network trained at one frame spacing sees that spacing whatever the capture rate, the
stride or a pause of the operator gave.

poses: N x 4 x 4 float64 cam_to_world (OpenCV axes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of the relative rotation between rotation matrices (... x 3 x 3)."""
    tr = np.einsum("...ji,...ji->...", R_a, R_b)
    return np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0))


def select_key_frames(poses: np.ndarray, max_translation_m: float, max_rotation_deg: float) -> list[int]:
    """Indices of the key frames of an N x 4 x 4 trajectory: the first frame, then each
    frame that moved >= max_translation_m or turned >= max_rotation_deg from the last key."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if len(poses) == 0:
        return []
    keys = [0]
    eps = 1e-9  # a 10 cm step of 1 cm steps is 0.0999... in floating point
    max_rot = np.deg2rad(max_rotation_deg) - eps
    for i in range(1, len(poses)):
        last = poses[keys[-1]]
        moved = np.linalg.norm(poses[i, :3, 3] - last[:3, 3]) >= max_translation_m - eps
        if moved or rotation_angle(last[:3, :3], poses[i, :3, :3]) >= max_rot:
            keys.append(i)
    return keys


def consecutive_baselines(poses: np.ndarray) -> np.ndarray:
    """Distances (m) between the camera centres of consecutive frames, N - 1 values."""
    centres = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    return np.linalg.norm(np.diff(centres, axis=0), axis=1)


def path_stats(poses: np.ndarray) -> dict:
    """Path length (m: the sum of consecutive camera-centre distances), median baseline (m)
    and median rotation (deg) between consecutive frames of an N x 4 x 4 trajectory (what
    `reconbench info` reports of a capture; 0 for fewer than two frames)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if len(poses) < 2:
        return {"path_length_m": 0.0, "median_baseline_m": 0.0, "median_rotation_deg": 0.0}
    steps = consecutive_baselines(poses)
    turns = np.rad2deg(rotation_angle(poses[:-1, :3, :3], poses[1:, :3, :3]))
    return {"path_length_m": float(steps.sum()), "median_baseline_m": float(np.median(steps)),
            "median_rotation_deg": float(np.median(turns))}


def frustum_overlap(K: np.ndarray, hw: tuple[int, int], ref_to_world: np.ndarray, src_to_world: np.ndarray,
                    depths_m: tuple[float, ...] = (1.0, 2.0, 3.0), grid: int = 8) -> np.ndarray:
    """Fraction of the reference's view that each source camera sees: points on a grid x grid
    pixel lattice of the reference image at each of `depths_m`, projected into each source
    (same K and size hw=(H, W)); the share that lands in front of it and inside its image.
    ref_to_world: 4 x 4; src_to_world: S x 4 x 4. Returns (S,) in [0, 1]."""
    H, W = hw
    u, v = np.meshgrid((np.arange(grid) + 0.5) * W / grid, (np.arange(grid) + 0.5) * H / grid)
    rays = np.linalg.solve(K, np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))  # 3 x P, z = 1
    pts = np.concatenate([rays * d for d in depths_m], axis=1)
    world = ref_to_world[:3, :3] @ pts + ref_to_world[:3, 3:4]
    src_to_world = np.asarray(src_to_world, dtype=np.float64).reshape(-1, 4, 4)
    R = src_to_world[:, :3, :3].transpose(0, 2, 1)  # world_to_src rotation
    cam = R @ (world[None] - src_to_world[:, :3, 3:4])  # S x 3 x P
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = np.einsum("ij,sjp->sip", K, cam)
        x, y = pix[:, 0] / z, pix[:, 1] / z
    inside = (z > 1e-6) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    return inside.mean(axis=1)


@dataclass(frozen=True)
class NeighbourRule:
    """How stereo neighbours are chosen by pose (see `pose_neighbours`)."""

    target_baseline_m: float = 0.1  # the spacing the network was trained at
    min_baseline_m: float = 0.02  # nearer: almost no parallax
    max_baseline_m: float = 0.6  # farther: little of the same surfaces
    max_view_angle_deg: float = 30.0  # between optical axes
    min_overlap: float = 0.5  # share of the reference's view the neighbour sees (frustum_overlap)
    min_separation_m: float = 0.02  # chosen neighbours at least this far from each other


def pose_neighbours(poses: np.ndarray, index: int, count: int, rule: NeighbourRule, K: np.ndarray,
                    hw: tuple[int, int]) -> list[int]:
    """`count` neighbours of frame `index` chosen by pose: among frames whose baseline,
    view angle and frustum overlap pass the rule, those whose baseline is nearest to
    rule.target_baseline_m (in log ratio, so 0.05 and 0.2 m are equally far from 0.1 m),
    each at least min_separation_m from those already chosen (two frames of a pause are
    one view). Where too few pass, the rest are filled with the frames nearest in the
    sequence that see any of the reference's view, so a short, sparse or odd sequence still
    gets `count` neighbours.
    K: 3 x 3 at hw = (H, W), the size the network sees. Returns indices, best first."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    n = len(poses)
    if n < count + 1:
        raise ValueError(f"stereo needs {count + 1} frames, the sequence has {n}")
    centres = poses[:, :3, 3]
    base = np.linalg.norm(centres - centres[index], axis=1)
    axes = poses[:, :3, 2]
    angle = np.degrees(np.arccos(np.clip(axes @ axes[index], -1.0, 1.0)))
    overlap = frustum_overlap(K, hw, poses[index], poses)
    ok = ((base >= rule.min_baseline_m) & (base <= rule.max_baseline_m) & (angle <= rule.max_view_angle_deg)
          & (overlap >= rule.min_overlap))
    # log-ratio distance to the target; the view angle breaks ties; index distance last
    score = np.abs(np.log(np.maximum(base, 1e-6) / rule.target_baseline_m)) + angle / 180.0
    order = sorted((j for j in range(n) if j != index), key=lambda j: (not ok[j], score[j], abs(j - index)))
    chosen: list[int] = []
    for j in order:
        if ok[j] and all(np.linalg.norm(centres[j] - centres[c]) >= rule.min_separation_m for c in chosen):
            chosen.append(j)
            if len(chosen) == count:
                return chosen
    # too few passed (a wide key-frame spacing, a fast turn): the frames beside the reference
    # fill in, those that see any of its view first; by baseline alone a frame from far back in
    # the sequence, near in space but looking elsewhere, would win (overlap 0: no stereo at all)
    rest = sorted((j for j in order if j not in chosen), key=lambda j: (overlap[j] == 0, abs(j - index), score[j]))
    return chosen + rest[: count - len(chosen)]
