"""One synthetic scene: a furnished room, a hand-held key-frame path, rendered frames and
the GT mesh a scan would give. `make_scene` keeps it in memory (tests, examples); the
writer (bench/synthetic/writer.py) puts it on disk in ScanNet's exported layout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np
import trimesh

from bench.synthetic.config import SyntheticConfig
from bench.synthetic.gtmesh import keep_faces, observed_faces, tessellate
from bench.synthetic.layout import SyntheticRoom, make_room
from bench.synthetic.render import exposures, render_color
from bench.synthetic.sensor import kinect_depth
from bench.synthetic.trajectory import camera_path
from geometry.camera import scale_intrinsics
from geometry.render import MeshRenderer
from geometry.types import Frame, Scene


def default_intrinsics(hw: tuple[int, int], hfov_deg: float = 58.0) -> np.ndarray:
    """3x3 K at resolution hw=(H, W): square pixels, horizontal field of view hfov_deg,
    principal point at the image centre (OpenCV pixel centres)."""
    h, w = hw
    f = (w / 2) / np.tan(np.deg2rad(hfov_deg) / 2)
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


@dataclass
class SceneRecipe:
    """Everything a scene is made of, before any frame is rendered."""

    seed: int
    room: SyntheticRoom
    poses: np.ndarray          # N x 4 x 4 cam_to_world
    K_color: np.ndarray        # 3x3 at color_hw
    K_depth: np.ndarray        # 3x3 at depth_hw
    color_hw: tuple[int, int]
    depth_hw: tuple[int, int]
    exposure: np.ndarray       # (N,) per-frame gains
    cfg: SyntheticConfig

    def __post_init__(self):
        self._fine: tuple[trimesh.Trimesh, np.ndarray] | None = None
        self._seen: np.ndarray | None = None

    def fine_mesh(self) -> tuple[trimesh.Trimesh, np.ndarray]:
        """The room tessellated to gt_max_edge_m, and each fine face's coarse face."""
        if self._fine is None:
            self._fine = tessellate(self.room.mesh, self.cfg.gt_max_edge_m)
        return self._fine

    def frames(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """(index, colour H x W x 3 uint8, depth h x w float32 m) of every frame; depth
        with Kinect-like noise and holes when the config asks (depth_noise, depth_holes).

        When the colour grid is the GT mesh's visibility grid, colour rays are cast on the
        fine mesh and its observed faces are recorded on the way (one cast serves both)."""
        coarse = MeshRenderer(self.room.mesh)
        record = tuple(self.color_hw) == tuple(self.cfg.gt_ray_hw)
        if record:
            fine, index = self.fine_mesh()
            renderer = MeshRenderer(fine)
            seen = np.zeros(len(fine.faces), bool)
        rng = np.random.default_rng([self.seed, 3])
        for i, T in enumerate(self.poses):
            if record:
                hit = renderer.cast(self.K_color, T, self.color_hw)
                ids = hit["primitive_ids"]
                seen[ids[(ids >= 0) & (hit["t_hit"] <= self.cfg.gt_depth_max)]] = True
                hit["primitive_ids"] = np.where(ids >= 0, index[np.maximum(ids, 0)], -1)
            else:
                hit = coarse.cast(self.K_color, T, self.color_hw)
            color = render_color(self.room, hit, self.K_color, T, self.exposure[i], rng, self.cfg.noise_sigma / 255)
            if self.depth_hw == self.color_hw:
                depth = np.where(hit["primitive_ids"] >= 0, hit["t_hit"], 0).astype(np.float32)
            else:
                depth = coarse.depth(self.K_depth, T, self.depth_hw)
            if self.cfg.depth_noise > 0 or self.cfg.depth_holes > 0:
                # the sensor's own generator per frame: the colour noise stays as it was
                sensor = np.random.default_rng([self.seed, 4, i])
                depth = kinect_depth(depth, sensor, self.cfg.depth_noise, self.cfg.depth_holes)
            yield i, color, depth
        if record:
            self._seen = seen

    def gt_mesh(self) -> trimesh.Trimesh:
        """The room's surfaces as a scan would hold them: the fine mesh's faces that a ray
        of the gt_ray_hw grid hits within gt_depth_max at some camera."""
        fine, _ = self.fine_mesh()
        seen = self._seen
        if seen is None:
            ray_hw = tuple(self.cfg.gt_ray_hw)
            K = scale_intrinsics(self.K_color, self.color_hw, ray_hw)
            seen = observed_faces(fine, [(K, T) for T in self.poses], ray_hw, self.cfg.gt_depth_max)
        return keep_faces(fine, seen)


def scene_recipe(seed: int, cfg: SyntheticConfig = SyntheticConfig(), kind: str | None = None, n_frames: int | None = None) -> SceneRecipe:
    """Room, camera path and intrinsics of scene `seed` (kind random when None)."""
    room = make_room(seed, kind)
    n = cfg.frames if n_frames is None else n_frames
    poses = camera_path(room, n, seed, cfg.key_translation_m, cfg.key_rotation_deg)
    color_hw, depth_hw = tuple(cfg.color_hw), tuple(cfg.depth_hw)
    K_color = default_intrinsics(color_hw, cfg.hfov_deg)
    K_depth = scale_intrinsics(K_color, color_hw, depth_hw)
    gains = exposures(n, np.random.default_rng([seed, 2]), cfg.exposure_spread)
    return SceneRecipe(seed, room, poses, K_color, K_depth, color_hw, depth_hw, gains, cfg)


def make_scene(
    seed: int = 0,
    n_frames: int = 20,
    hw: tuple[int, int] = (240, 320),
    name: str | None = None,
    kind: str | None = None,
    depth_hw: tuple[int, int] | None = None,
) -> Scene:
    """An in-memory synthetic Scene, frames rendered eagerly; colour at hw, depth at
    depth_hw (default hw). The GT mesh (fine, observed faces only) is built on first
    `scene.mesh()` call, since it costs about a second."""
    cfg = SyntheticConfig(frames=n_frames, color_hw=tuple(hw), depth_hw=tuple(depth_hw or hw))
    recipe = scene_recipe(seed, cfg, kind)
    frames = {}
    for i, color, depth in recipe.frames():
        fid = str(i)
        frames[fid] = Frame(fid, color, depth, recipe.K_color.copy(), recipe.K_depth.copy(), recipe.poses[i].copy())
    return Scene(
        name=name or f"synthetic_{seed:04d}",
        frame_ids=list(frames),
        load_frame=frames.__getitem__,
        poses=recipe.poses.copy(),
        depth_hw=recipe.depth_hw,
        color_hw=recipe.color_hw,
        K_depth=recipe.K_depth,
        K_color=recipe.K_color,
        load_gt_mesh=recipe.gt_mesh,
        meta={"synthetic_seed": seed, "kind": recipe.room.plan.kind, "world_up": [0.0, 0.0, 1.0]},
    )
