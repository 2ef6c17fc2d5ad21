"""Surface textures for synthetic rooms, and the planar mapping of a texture onto a face.

The bank mixes real photographs that ship with scikit-image (brick, gravel, grass, ...)
with procedural patterns (wood grain, tiles, multi-scale noise) and nearly uniform paint,
as real walls are. Every texture is H x W x 3 float32 in [0, 1].
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.ndimage import zoom

# texture categories: which surfaces may use which kind of texture
PHOTO_GREY = ("brick", "gravel", "grass", "camera", "moon", "coins")
PHOTO_COLOUR = ("coffee", "chelsea", "astronaut", "rocket", "immunohistochemistry")


SIZE = 512  # texels per side of every texture in the atlas


@lru_cache(maxsize=None)
def _photo(name: str) -> np.ndarray:
    """A bundled scikit-image photograph, centre square resized to SIZE x SIZE x 3
    float32 in [0, 1] (read once per process)."""
    from PIL import Image
    from skimage import data

    img = getattr(data, name)()
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    img = img[..., :3]
    h, w = img.shape[:2]
    n = min(h, w)
    img = img[(h - n) // 2 : (h - n) // 2 + n, (w - n) // 2 : (w - n) // 2 + n]
    img = np.asarray(Image.fromarray(img).resize((SIZE, SIZE), Image.BILINEAR), np.float32) / 255.0
    img.setflags(write=False)
    return img


def _noise(rng: np.random.Generator, size: int, octaves: int = 4) -> np.ndarray:
    """Multi-scale value noise, size x size in [0, 1]."""
    out = np.zeros((size, size), np.float32)
    for o in range(octaves):
        n = 4 * 2**o
        coarse = rng.random((n, n)).astype(np.float32)
        out += zoom(coarse, size / n, order=1, mode="grid-wrap", grid_mode=True)[:size, :size] / 2**o
    out -= out.min()
    return out / max(out.max(), 1e-6)


def _wood(rng: np.random.Generator, size: int) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    rings = np.sin(2 * np.pi * (rng.uniform(8, 20) * y + 2.0 * _noise(rng, size, 3)))
    base = rng.uniform([0.45, 0.28, 0.12], [0.75, 0.5, 0.3]).astype(np.float32)
    return np.clip(base * (0.8 + 0.2 * rings[..., None]), 0, 1)


def _tiles(rng: np.random.Generator, size: int) -> np.ndarray:
    n = int(rng.integers(4, 9))
    y, x = np.mgrid[0:size, 0:size] * n / size
    grout = (np.abs(x - np.round(x)) < 0.04) | (np.abs(y - np.round(y)) < 0.04)
    colours = rng.uniform(0.35, 0.95, (n + 1, n + 1, 3)).astype(np.float32)
    colours = 0.7 * colours + 0.3 * colours.mean()
    tile = colours[y.astype(int), x.astype(int)] * (0.9 + 0.1 * _noise(rng, size, 3))[..., None]
    tile[grout] = 0.25
    return tile


PAINT_NOISE = 0.015  # the bank's paint: faint noise, as real painted walls have
FLAT_NOISE = 0.002   # flat paint (SyntheticConfig.low_texture): half an 8-bit level, under the colour noise


def _paint(rng: np.random.Generator, size: int, noise: float = PAINT_NOISE) -> np.ndarray:
    """Nearly textureless: a uniform colour with faint noise of amplitude `noise`."""
    base = rng.uniform(0.5, 0.92, 3).astype(np.float32)
    return np.clip(base + noise * (_noise(rng, size, 3)[..., None] - 0.5), 0, 1)


@dataclass
class TextureBank:
    """`textures` list of SIZE x SIZE x 3 float32; `atlas` the same stacked as
    T x SIZE x SIZE x 3 uint8 (one gather samples them all); index lists per surface."""

    textures: list[np.ndarray]
    walls: list[int]
    floors: list[int]
    ceilings: list[int]
    furniture: list[int]
    atlas: np.ndarray | None = None

    def __post_init__(self):
        if self.atlas is None:
            self.atlas = np.stack([np.clip(t * 255 + 0.5, 0, 255).astype(np.uint8) for t in self.textures])


def make_texture_bank(rng: np.random.Generator) -> TextureBank:
    """A per-scene bank: all photographs, plus fresh procedural textures from `rng`."""
    size = SIZE
    tex: list[np.ndarray] = []

    def add(img) -> int:
        tex.append(np.asarray(img, np.float32))
        return len(tex) - 1

    grey = {name: add(_photo(name)) for name in PHOTO_GREY}
    colour = [add(_photo(name)) for name in PHOTO_COLOUR]
    paints = [add(_paint(rng, size)) for _ in range(4)]
    woods = [add(_wood(rng, size)) for _ in range(2)]
    tiles = [add(_tiles(rng, size)) for _ in range(2)]
    noises = [add(0.25 + 0.7 * _noise(rng, size)[..., None] * rng.uniform(0.6, 1.0, 3)) for _ in range(2)]
    return TextureBank(
        textures=tex,
        # about a third nearly textureless: real walls often are, but no scene may be all paint
        walls=paints + [grey["brick"], grey["camera"], grey["moon"]] + noises + colour[:2],
        floors=woods + tiles + [grey["gravel"], grey["grass"], grey["coins"]] + paints[:1],
        ceilings=paints,
        furniture=woods + colour + noises + [grey["coins"], grey["camera"]] + paints[:2],
    )


def add_flat_paints(bank: TextureBank, rng: np.random.Generator, n: int) -> list[int]:
    """Append n flat paints (uniform colours, FLAT_NOISE) to the bank; their indices."""
    start = len(bank.textures)
    flats = [_paint(rng, SIZE, FLAT_NOISE) for _ in range(n)]
    if flats:
        bank.textures += flats
        bank.atlas = np.concatenate([bank.atlas, TextureBank(flats, [], [], [], []).atlas])
    return list(range(start, start + n))


def face_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Texture axes (F x 3 each) in the plane of faces with unit normals (F x 3): u is
    horizontal on vertical faces (z up), rightwards as seen from the side the normal
    points to; v = u x n, downwards on walls, so photographs hang upright."""
    up = np.array([0.0, 0.0, 1.0])
    u = np.cross(up, normals)
    horizontal = np.linalg.norm(u, axis=1) < 1e-6
    u[horizontal] = [1.0, 0.0, 0.0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(u, normals)
    return u, v


def sample_atlas(atlas: np.ndarray, tex_ids: np.ndarray, uu: np.ndarray, vv: np.ndarray) -> np.ndarray:
    """Bilinear, wrapping lookup in a T x S x S x 3 uint8 atlas: (N,) texture ids and
    texel coordinates (column uu, row vv) -> N x 3 float32 rgb in [0, 1]."""
    size = atlas.shape[1]
    flat = atlas.reshape(-1, 3)
    x = np.mod(uu, size).astype(np.float32)
    y = np.mod(vv, size).astype(np.float32)
    x0 = np.minimum(x.astype(np.int32), size - 1)
    y0 = np.minimum(y.astype(np.int32), size - 1)
    fx = (x - x0.astype(np.float32))[:, None]
    fy = (y - y0.astype(np.float32))[:, None]
    x1 = (x0 + 1) % size
    base = tex_ids.astype(np.int32) * (size * size)
    row0 = base + y0 * size
    row1 = base + ((y0 + 1) % size) * size
    top = flat[row0 + x0] * (1 - fx) + flat[row0 + x1] * fx
    bottom = flat[row1 + x0] * (1 - fx) + flat[row1 + x1] * fx
    return (top * (1 - fy) + bottom * fy) * np.float32(1 / 255)
