"""One synthetic scene: a furnished room, a hand-held key-frame path, rendered frames and
the GT mesh a scan would give. `make_scene` keeps it in memory (tests, examples); the
writer (bench/synthetic/writer.py) puts it on disk in ScanNet's exported layout.

Scene `seed` draws from generators of its own, one per purpose, so that turning one
setting on changes nothing else: default_rng(seed) the room (layout.make_room),
[seed, 1] the camera path, [seed, 2] the exposures, [seed, 3] the colour noise,
[seed, 4, frame] the depth sensor's faults, [seed, 5, k] what the wider-data settings
draw (`scene_draws`: k = 0 key translation, 1 key rotation, 2 camera, 3 depth model;
4 the room's flat paints).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np
import trimesh

from bench.synthetic.config import SyntheticConfig
from bench.synthetic.gtmesh import keep_faces, observed_faces, tessellate
from bench.synthetic.layout import SyntheticRoom, make_room
from bench.synthetic.render import exposures, render_albedo, render_color
from bench.synthetic.sensor import DEPTH_MODELS, kinect_depth, tof_depth
from bench.synthetic.trajectory import camera_path
from geometry.camera import resize_image, scale_intrinsics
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
    depth_model: str = "exact"  # one of sensor.DEPTH_MODELS
    draws: dict = field(default_factory=dict)  # what the scene drew from the config's ranges (scene_draws)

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
        exact or with a sensor's faults, as depth_model says.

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
            # the sensor's own generator per frame: the colour noise stays as it was
            sensor = np.random.default_rng([self.seed, 4, i])
            if self.depth_model == "kinect":
                depth = kinect_depth(depth, sensor, self.cfg.depth_noise, self.cfg.depth_holes)
            elif self.depth_model == "tof":
                # the texture's grey level stands in for the surface's infrared reflectance
                albedo, _ = resize_image(render_albedo(self.room, hit, self.K_color, T), self.K_color, self.depth_hw)
                depth = tof_depth(depth, sensor, albedo, self.cfg.tof)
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


def _log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]))))


def scene_draws(seed: int, cfg: SyntheticConfig) -> dict:
    """What scene `seed` draws from the wider-data settings that are on (none at the
    defaults): key_translation_m and key_rotation_deg (log-uniform in their ranges),
    camera (a profile's name, uniformly), depth_model (by the depth_models probabilities)."""
    rng = lambda k: np.random.default_rng([seed, 5, k])  # noqa: E731
    out = {}
    if cfg.key_translation_range_m:
        out["key_translation_m"] = _log_uniform(rng(0), cfg.key_translation_range_m)
    if cfg.key_rotation_range_deg:
        out["key_rotation_deg"] = _log_uniform(rng(1), cfg.key_rotation_range_deg)
    if cfg.cameras:
        out["camera"] = cfg.cameras[int(rng(2).integers(len(cfg.cameras)))].name
    if cfg.depth_models:
        names = [m for m in DEPTH_MODELS if cfg.depth_models.get(m, 0) > 0]  # a fixed order: the draw never depends on the YAML's
        p = np.array([cfg.depth_models[m] for m in names])
        out["depth_model"] = names[int(rng(3).choice(len(names), p=p / p.sum()))]
    return out


def scene_recipe(seed: int, cfg: SyntheticConfig = SyntheticConfig(), kind: str | None = None, n_frames: int | None = None) -> SceneRecipe:
    """Room, camera path and intrinsics of scene `seed` (kind random when None)."""
    draws = scene_draws(seed, cfg)
    room = make_room(seed, kind, low_texture=cfg.low_texture)
    n = cfg.frames if n_frames is None else n_frames
    key_m, key_deg = draws.get("key_translation_m", cfg.key_translation_m), draws.get("key_rotation_deg", cfg.key_rotation_deg)
    poses = camera_path(room, n, seed, key_m, key_deg)
    if "camera" in draws:
        camera = next(c for c in cfg.cameras if c.name == draws["camera"])
        color_hw, depth_hw, hfov = camera.render_hw("color"), camera.render_hw("depth"), camera.hfov()
    else:
        color_hw, depth_hw, hfov = tuple(cfg.color_hw), tuple(cfg.depth_hw), cfg.hfov_deg
    K_color = default_intrinsics(color_hw, hfov)
    K_depth = scale_intrinsics(K_color, color_hw, depth_hw)
    gains = exposures(n, np.random.default_rng([seed, 2]), cfg.exposure_spread)
    depth_model = draws.get("depth_model", "kinect" if cfg.depth_noise > 0 or cfg.depth_holes > 0 else "exact")
    return SceneRecipe(seed, room, poses, K_color, K_depth, color_hw, depth_hw, gains, cfg, depth_model, draws)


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
