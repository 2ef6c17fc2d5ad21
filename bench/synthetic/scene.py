"""Procedural indoor rooms: geometry, textures, camera paths, rendering.

A room is a set of axis-aligned boxes (the room shell seen from inside, furniture seen
from outside). Each box face carries a texture, mapped by projecting the hit point on
the face's plane, so textures need no UV unwrapping.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.ndimage import map_coordinates

from geometry.camera import invert_pose
from geometry.render import MeshRenderer
from geometry.types import Frame, Scene


def _textures(rng: np.random.Generator, size: int = 256) -> list[np.ndarray]:
    """A bank of H x W x 3 float textures in [0, 1]: real photographs (scikit-image's
    bundled images) and procedural noise, a few nearly uniform like painted walls."""
    from skimage import data

    bank = []
    for name in ("brick", "grass", "gravel"):
        g = getattr(data, name)().astype(np.float32) / 255.0
        bank.append(np.repeat(g[..., None], 3, axis=-1))
    for name in ("coffee", "chelsea", "astronaut", "rocket"):
        bank.append(getattr(data, name)().astype(np.float32) / 255.0)
    for _ in range(3):  # smooth procedural noise
        n = rng.random((size // 8, size // 8, 3)).astype(np.float32)
        n = np.kron(n, np.ones((8, 8, 1), np.float32))
        bank.append(0.3 + 0.6 * n)
    for _ in range(2):  # nearly textureless, as real walls are
        base = rng.uniform(0.4, 0.9, 3).astype(np.float32)
        bank.append(np.clip(base + 0.02 * rng.standard_normal((size, size, 3)).astype(np.float32), 0, 1))
    return bank


@dataclass
class SyntheticRoom:
    """Box faces: `mesh` (triangles), per-face `material` (texture index), `texture_scale`
    (pixels per metre), and the texture bank; `interior_boxes` are the (lo, hi) of the
    walkable space (cameras stay inside them, away from furniture)."""

    mesh: trimesh.Trimesh
    face_texture: np.ndarray
    face_scale: np.ndarray
    textures: list[np.ndarray]
    interior: list[tuple[np.ndarray, np.ndarray]]
    obstacles: list[tuple[np.ndarray, np.ndarray]]


def _box(lo, hi, inward: bool, subdivisions: int) -> trimesh.Trimesh:
    m = trimesh.creation.box(bounds=np.stack([lo, hi]))
    for _ in range(subdivisions):
        m = m.subdivide()
    if inward:
        m.invert()
    return m


def make_room(seed: int, subdivisions: int = 3) -> SyntheticRoom:
    """A rectangular room 3-6 m by 3-6 m by 2.4-2.8 m with 2-4 pieces of furniture."""
    rng = np.random.default_rng(seed)
    textures = _textures(rng)
    size = np.array([rng.uniform(3, 6), rng.uniform(2.4, 2.8), rng.uniform(3, 6)])
    # y points down in the camera frame at rest, so the room's floor is at +y; keep the
    # world y axis vertical with the floor at y = size_y and the ceiling at 0
    lo, hi = np.zeros(3), size
    parts = [_box(lo, hi, inward=True, subdivisions=subdivisions)]
    obstacles = []
    for _ in range(rng.integers(2, 5)):
        ext = np.array([rng.uniform(0.4, 1.2), rng.uniform(0.4, 1.1), rng.uniform(0.4, 1.2)])
        # furniture stands against a wall, on the floor
        x = rng.uniform(0.05, size[0] - ext[0] - 0.05)
        z = rng.choice([0.05, size[2] - ext[2] - 0.05])
        blo = np.array([x, size[1] - ext[1], z])
        bhi = blo + ext
        parts.append(_box(blo, bhi, inward=False, subdivisions=subdivisions - 1))
        obstacles.append((blo, bhi))
    face_texture = []
    face_scale = []
    for part in parts:
        # one texture per box side (faces share a side when their normals agree)
        side = np.argmax(np.abs(part.face_normals), axis=1) * 2 + (part.face_normals.max(axis=1) > 0.5)
        tex_of_side = rng.integers(0, len(textures), 6)
        scale_of_side = rng.uniform(150, 400, 6)
        face_texture.append(tex_of_side[side])
        face_scale.append(scale_of_side[side])
    mesh = trimesh.util.concatenate(parts)
    margin = 0.6
    interior = [(lo + margin, hi - margin)]
    return SyntheticRoom(mesh, np.concatenate(face_texture), np.concatenate(face_scale), textures, interior, obstacles)


def look_at(eye: np.ndarray, target: np.ndarray, up=np.array([0.0, -1.0, 0.0])) -> np.ndarray:
    """cam_to_world (OpenCV axes) of a camera at `eye` looking at `target`; world up is -y."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def camera_path(room: SyntheticRoom, n_frames: int, seed: int, step_m: float = 0.12) -> np.ndarray:
    """Hand-held-like trajectory: a loop around the room's interior at eye height, the
    view sweeping around and tilting. Returns n_frames x 4 x 4 cam_to_world."""
    rng = np.random.default_rng(seed + 1)
    lo, hi = room.interior[0]
    centre = (lo + hi) / 2
    radius = (hi - lo) / 2
    poses = []
    phase = rng.uniform(0, 2 * np.pi)
    perimeter = 2 * np.pi * np.mean(radius[[0, 2]])
    dtheta = step_m / max(perimeter, 1e-3) * 2 * np.pi
    for i in range(n_frames):
        th = phase + i * dtheta
        eye = centre + np.array([radius[0] * np.cos(th), 0.0, radius[2] * np.sin(th)]) * 0.8
        eye[1] = room.mesh.bounds[1][1] - rng.uniform(1.3, 1.6)  # eye height above the floor
        yaw = th + np.pi + 0.6 * np.sin(0.5 * i * dtheta * 4) + rng.normal(0, 0.05)
        pitch = 0.25 * np.sin(i * dtheta * 3) + rng.normal(0, 0.03)
        direction = np.array([np.cos(yaw) * np.cos(pitch), np.sin(pitch), np.sin(yaw) * np.cos(pitch)])
        poses.append(look_at(eye, eye + direction))
    return np.stack(poses)


def render_frame(room: SyntheticRoom, renderer: MeshRenderer, K: np.ndarray, cam_to_world: np.ndarray, hw, light_dir=None):
    """Colour (H x W x 3 uint8) and depth (H x W float32 m) of the room at one camera."""
    hit = renderer.cast(K, cam_to_world, hw)
    t = hit["t_hit"]
    ids = hit["primitive_ids"]
    valid = ids >= 0
    h, w = hw
    depth = np.where(valid, t, 0).astype(np.float32)
    color = np.zeros((h, w, 3), np.float32)
    if valid.any():
        v, u = np.nonzero(valid)
        z = depth[v, u].astype(np.float64)
        pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)
        pw = pc @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
        f = ids[v, u]
        normal = room.mesh.face_normals[f]
        axis = np.argmax(np.abs(normal), axis=1)
        a0 = np.where(axis == 0, 1, 0)
        a1 = np.where(axis == 2, 1, 2)
        s = room.face_scale[f]
        uu = pw[np.arange(len(f)), a0] * s
        vv = pw[np.arange(len(f)), a1] * s
        tex_ids = room.face_texture[f]
        rgb = np.zeros((len(f), 3), np.float32)
        for tid in np.unique(tex_ids):
            sel = tex_ids == tid
            tex = room.textures[tid]
            for c in range(3):
                rgb[sel, c] = map_coordinates(tex[..., c], [vv[sel], uu[sel]], order=1, mode="grid-wrap")
        if light_dir is None:
            light_dir = np.array([0.3, -1.0, 0.2])
        light_dir = light_dir / np.linalg.norm(light_dir)
        shade = 0.55 + 0.45 * np.abs(normal @ light_dir)
        color[v, u] = rgb * shade[:, None]
    return (np.clip(color, 0, 1) * 255).astype(np.uint8), depth


def default_intrinsics(hw: tuple[int, int]) -> np.ndarray:
    """ScanNet-like field of view (about 58 x 45 degrees) at resolution hw."""
    h, w = hw
    f = 0.9 * w
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


def make_scene(seed: int = 0, n_frames: int = 20, hw: tuple[int, int] = (240, 320), name: str | None = None) -> Scene:
    """An in-memory synthetic Scene (rendered eagerly; tests and small examples)."""
    room = make_room(seed)
    poses = camera_path(room, n_frames, seed)
    K = default_intrinsics(hw)
    renderer = MeshRenderer(room.mesh)
    frames = {}
    for i, T in enumerate(poses):
        color, depth = render_frame(room, renderer, K, T, hw)
        fid = str(i)
        frames[fid] = Frame(fid, color, depth, K.copy(), K.copy(), T)
    return Scene(
        name=name or f"synthetic_{seed:04d}",
        frame_ids=list(frames),
        load_frame=frames.__getitem__,
        poses=poses,
        depth_hw=hw,
        color_hw=hw,
        K_depth=K,
        K_color=K,
        gt_mesh=room.mesh,
    )
