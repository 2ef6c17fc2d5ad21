"""Colour and depth of a synthetic room at one camera, by raycasting its coarse mesh.

Colour = texture (planar mapping per face) x lighting: ambient, a directional "sun", a
ceiling lamp with distance falloff, a per-scene colour tint; then per frame an exposure
gain and a mild vignette as a hand-held camera's auto-exposure and lens give, and a
little sensor noise. Depth is exact z-depth (0 where a ray hits nothing).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from bench.synthetic.layout import SyntheticRoom
from bench.synthetic.textures import sample_atlas
from geometry.render import MeshRenderer


@lru_cache(maxsize=8)
def _vignette(h: int, w: int, cx: float, cy: float, strength: float) -> np.ndarray:
    """H x W float32 gain: 1 at the principal point, 1 - strength at the image corners' radius."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - cx) / (w / 2)) ** 2 + ((yy - cy) / (h / 2)) ** 2
    out = (1.0 - strength * r2 / 2).astype(np.float32)
    out.setflags(write=False)
    return out


def shade(room: SyntheticRoom, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Lighting factor (N,) at world points (N x 3) with unit normals (N x 3)."""
    L = room.light
    sun = np.clip(normals @ -L["sun_dir"], 0, None) * L["sun"]
    return L["ambient"] + sun + _lamp(room, points, normals)


def _lamp(room: SyntheticRoom, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The ceiling lamp's Lambertian term with distance falloff (N,), float32."""
    L = room.light
    d = [np.float32(L["lamp_pos"][k]) - points[:, k] for k in range(3)]
    dist = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    cos = (normals[:, 0] * d[0] + normals[:, 1] * d[1] + normals[:, 2] * d[2]) / np.maximum(dist, 1e-6)
    return np.clip(cos, 0, None) * (L["lamp"] / (1.0 + (dist / L["lamp_falloff_m"]) ** 2))


def _face_table(room: SyntheticRoom) -> np.ndarray:
    """Per-face attributes, F x 13 float32: texture axes u (3) and v (3) in texels per
    metre, texel offsets (2), normal (3), ambient + sun light (1), texture id (1)."""
    table = getattr(room, "_face_table", None)
    if table is None:
        L = room.light
        n = room.mesh.face_normals
        s = room.face_scale[:, None]
        flat = L["ambient"] + np.clip(n @ -L["sun_dir"], 0, None) * L["sun"]
        table = np.concatenate(
            [room.face_u * s, room.face_v * s, room.face_offset, n, flat[:, None], room.face_texture[:, None]], axis=1
        ).astype(np.float32)
        room._face_table = table
    return table


@lru_cache(maxsize=8)
def _rays(h: int, w: int, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """3 x (H*W) float32 camera-frame ray directions with z = 1."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    out = np.stack([((u - cx) / fx).ravel(), ((v - cy) / fy).ravel(), np.ones(h * w, np.float32)])
    out.setflags(write=False)
    return out


def _surface(room: SyntheticRoom, hit: dict, K: np.ndarray, cam_to_world: np.ndarray):
    """Per pixel of raw hits (H*W rows): world point (3, float32), face attributes
    (_face_table row), texture colour (3, in [0, 1]) and whether a surface was hit."""
    ids = hit["primitive_ids"]
    h, w = ids.shape
    valid = (ids >= 0).ravel()
    f = np.maximum(ids.ravel(), 0)
    z = np.where(valid, hit["t_hit"].ravel(), 0).astype(np.float32)
    rays = _rays(h, w, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    R, t = cam_to_world[:3, :3].astype(np.float32), cam_to_world[:3, 3].astype(np.float32)
    pw = np.stack([(R[k, 0] * rays[0] + R[k, 1] * rays[1] + R[k, 2]) * z + t[k] for k in range(3)], -1)
    a = _face_table(room)[f]
    uu = pw[:, 0] * a[:, 0] + pw[:, 1] * a[:, 1] + pw[:, 2] * a[:, 2] + a[:, 6]
    vv = pw[:, 0] * a[:, 3] + pw[:, 1] * a[:, 4] + pw[:, 2] * a[:, 5] + a[:, 7]
    rgb = sample_atlas(room.bank.atlas, a[:, 12].astype(np.int64), uu, vv)
    return pw, a, rgb, valid


def render_albedo(room: SyntheticRoom, hit: dict, K: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """H x W float32 in [0, 1]: the grey level of the texture each ray hits, unlit (0 where
    none is hit); what an active sensor's own light sees of a surface."""
    h, w = hit["primitive_ids"].shape
    _, _, rgb, valid = _surface(room, hit, K, cam_to_world)
    return (rgb.mean(axis=1) * valid).reshape(h, w).astype(np.float32)


def render_color(
    room: SyntheticRoom,
    hit: dict,
    K: np.ndarray,
    cam_to_world: np.ndarray,
    exposure: float = 1.0,
    noise_rng: np.random.Generator | None = None,
    noise_sigma: float = 1.5 / 255,
) -> np.ndarray:
    """H x W x 3 uint8 colour from raw hits of MeshRenderer.cast at (K, cam_to_world).

    Float32 and per-component arithmetic throughout: this is the generator's hot loop."""
    h, w = hit["primitive_ids"].shape
    pw, a, rgb, valid = _surface(room, hit, K, cam_to_world)
    light = a[:, 11] + _lamp(room, pw, a[:, 8:11])
    gain = (light * valid) * exposure * _vignette(h, w, float(K[0, 2]), float(K[1, 2]), float(room.light["vignette"])).ravel()
    color = rgb * (gain[:, None] * room.light["tint"].astype(np.float32))
    if noise_rng is not None and noise_sigma > 0:
        color += noise_rng.standard_normal(color.shape, dtype=np.float32) * np.float32(noise_sigma)
    return (np.clip(color, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(h, w, 3)


def render_frame(
    room: SyntheticRoom,
    renderer: MeshRenderer,
    K: np.ndarray,
    cam_to_world: np.ndarray,
    hw: tuple[int, int],
    exposure: float = 1.0,
    noise_rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour (H x W x 3 uint8) and depth (H x W float32 m, 0 = no hit) at one camera."""
    hit = renderer.cast(K, cam_to_world, hw)
    depth = np.where(hit["primitive_ids"] >= 0, hit["t_hit"], 0).astype(np.float32)
    return render_color(room, hit, K, cam_to_world, exposure, noise_rng), depth


def exposures(n_frames: int, rng: np.random.Generator, spread: float = 0.08) -> np.ndarray:
    """Smoothly varying per-frame exposure gains around 1 (auto-exposure drift)."""
    from scipy.ndimage import gaussian_filter1d

    walk = gaussian_filter1d(rng.standard_normal(n_frames + 8), 3.0, mode="nearest")[4:-4]
    return np.exp(spread * walk / max(np.std(walk), 1e-6))
