"""Hand-held-like camera paths through a room, sampled at ScanNet key-frame spacing.

A person walks a smooth path through the walkable floor (never through furniture, never
near a wall), from one unexplored spot to the next, looking around (yaw sweeps), tilting
(pitch, mostly down as ScanNet operators do) with a little roll and a varying eye height.
Frames are then selected as Atlas and NeuralRecon select ScanNet key frames: a new frame
once the camera has moved `key_translation_m` or turned `key_rotation_deg` since the last.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from skimage.graph import route_through_array

from bench.synthetic.layout import SyntheticRoom
from geometry.frame_selection import select_key_frames

STEP_M = 0.01  # spacing of the dense trajectory the key frames are chosen from


def _look(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """N x 4 x 4 cam_to_world (OpenCV axes) in a z-up world; pitch > 0 looks up."""
    fwd = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], -1)
    right = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], -1)  # fwd x up, normalised
    down = np.cross(fwd, right)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    x = c * right + s * down
    y = -s * right + c * down
    T = np.tile(np.eye(4), (len(yaw), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, fwd, eye
    return T


def _resample(xy: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, xy = s[keep], xy[keep]
    t = np.arange(0, s[-1] + 1e-9, step)
    return np.stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])], -1)


class _Walker:
    """Waypoint-to-waypoint walks over the walkable grid (least-cost routes that keep to
    the middle of the free floor)."""

    def __init__(self, room: SyntheticRoom, rng: np.random.Generator):
        self.room, self.rng = room, rng
        to_wall, to_furn = room.clearance()
        self.clear = np.minimum(to_wall, to_furn)
        self.cost = np.where(room.walkable, 1.0 + 0.5 / np.maximum(self.clear, 0.05), -1.0)
        self.cells = np.argwhere(room.walkable)
        if len(self.cells) == 0:
            raise ValueError("synthetic room has no walkable floor")
        self.path = [self.cells[rng.integers(len(self.cells))]]

    def xy(self, ij: np.ndarray) -> np.ndarray:
        return ij[..., ::-1] * self.room.cell + self.room.grid_origin

    def extend(self) -> None:
        here = self.path[-1]
        d = np.linalg.norm(self.cells - here, axis=1) * self.room.cell
        visited = np.array(self.path[:: max(1, len(self.path) // 200)])
        novelty = np.min(np.linalg.norm(self.cells[:, None] - visited[None], axis=2), axis=1)
        score = novelty * self.rng.uniform(0.5, 1.0, len(self.cells))
        score[(d < 1.0) | (d > 4.0)] = -1
        target = self.cells[int(np.argmax(score))] if score.max() > 0 else self.cells[self.rng.integers(len(self.cells))]
        route, _ = route_through_array(self.cost, tuple(here), tuple(target), fully_connected=True, geometric=True)
        self.path.extend(np.array(route[1:]))


def camera_path(
    room: SyntheticRoom,
    n_frames: int,
    seed: int,
    key_translation_m: float = 0.1,
    key_rotation_deg: float = 15.0,
    min_clearance_m: float = 0.3,
) -> np.ndarray:
    """n_frames x 4 x 4 cam_to_world key frames of a hand-held walk through the room."""
    rng = np.random.default_rng([seed, 1])
    walker = _Walker(room, rng)
    yaw_amp, yaw_len, yaw_phase = rng.uniform(0.5, 1.1), rng.uniform(2.0, 4.0), rng.uniform(0, 2 * np.pi)
    pitch0, pitch_amp, pitch_len = rng.uniform(-0.4, -0.12), rng.uniform(0.08, 0.25), rng.uniform(1.5, 3.0)
    eye0, eye_amp = rng.uniform(1.25, 1.6), rng.uniform(0.03, 0.1)
    noise = rng.standard_normal((3, 4096))
    for _ in range(200):
        walker.extend()
        xy = walker.xy(np.array(walker.path, dtype=np.float64))
        if len(xy) < 2:
            continue
        dense = _resample(xy, 0.02)
        for sigma in (0.3, 0.15, 0.0):
            smooth = gaussian_filter1d(dense, sigma / 0.02, axis=0, mode="nearest") if sigma else dense
            path = _resample(smooth, STEP_M)
            ij = np.clip(room.cell_of(path), 0, np.array(room.walkable.shape) - 1)
            if np.all(walker.clear[ij[:, 0], ij[:, 1]] >= min_clearance_m):
                break
        s = np.arange(len(path)) * STEP_M
        tangent = np.gradient(path, axis=0)
        heading = gaussian_filter1d(np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0])), 0.5 / STEP_M, mode="nearest")
        wobble = lambda k, scale: scale * np.interp(s, np.arange(4096) * 0.25, gaussian_filter1d(noise[k], 2.0, mode="wrap"))  # noqa: E731
        yaw = heading + yaw_amp * np.sin(2 * np.pi * s / yaw_len + yaw_phase) + wobble(0, 0.1)
        pitch = pitch0 + pitch_amp * np.sin(2 * np.pi * s / pitch_len) + wobble(1, 0.05)
        roll = wobble(2, 0.04)
        eye = np.concatenate([path, (eye0 + eye_amp * np.sin(2 * np.pi * s / 3.1))[:, None]], axis=1)
        poses = _look(yaw, pitch, roll, eye)
        keys = select_key_frames(poses, key_translation_m, key_rotation_deg)
        if len(keys) >= n_frames:
            return poses[keys[:n_frames]]
    raise RuntimeError(f"could not fit {n_frames} key frames into the synthetic room (seed {seed})")
