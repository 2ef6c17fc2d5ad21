"""pycolmap and COLMAP's dense workspace on disk: the import of pycolmap, the `.bin` depth /
normal map format and the layout.

A dense map file is a text header `width&height&channels&` followed by float32 values in
column-major order of a (width, height, channels) array, i.e. channel by channel, each an
H x W row-major image (COLMAP's `mvs::Mat`, read_write_dense.py). Depth maps have one
channel (metres, 0 = no depth), normal maps three (unit camera-frame normals).

Layout (what `undistort_images` writes and `stereo_fusion` reads):

    <ws>/images/<name>              the frames, resized, as given to SIFT
    <ws>/database.db                features and matches
    <ws>/sparse/                    the known-pose model with triangulated points
    <ws>/dense/images/<name>        undistorted (pinhole) images
    <ws>/dense/sparse/              the undistorted model
    <ws>/dense/stereo/depth_maps/<name>.geometric.bin
    <ws>/dense/stereo/normal_maps/<name>.geometric.bin
    <ws>/dense/stereo/{patch-match,fusion}.cfg
    <ws>/dense/fused.ply, fused.ply.vis, meshed-poisson.ply
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.files import atomic_write_bytes


def import_pycolmap():
    """pycolmap, logging warnings and errors only; a clear error where it is absent."""
    try:
        import pycolmap
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise ImportError(f"the colmap method needs pycolmap (`pip install pycolmap`, or pycolmap-cuda12): {e}") from e
    pycolmap.logging.minloglevel = 2  # warnings and errors only
    return pycolmap


def write_dense_map(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write an H x W (depth) or H x W x C (normals) float32 map in COLMAP's .bin format,
    atomically."""
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"{path}: a dense map must be H x W or H x W x C, got shape {a.shape}")
    h, w, c = a.shape
    # column-major (w, h, c) == C-order (c, h, w)
    blob = f"{w}&{h}&{c}&".encode("ascii") + np.ascontiguousarray(a.transpose(2, 0, 1)).astype("<f4").tobytes()
    atomic_write_bytes(path, blob)


def read_dense_map(path: str | os.PathLike) -> np.ndarray:
    """Read a COLMAP .bin dense map: H x W for one channel, else H x W x C (float32)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot read dense map ({e})") from e
    fields, pos = [], 0
    for _ in range(3):
        amp = data.find(b"&", pos)
        if amp < 0 or amp - pos > 12:
            raise ValueError(f"{path}: not a COLMAP dense map (header must be 'width&height&channels&')")
        fields.append(data[pos:amp])
        pos = amp + 1
    try:
        w, h, c = (int(x) for x in fields)
    except ValueError:
        raise ValueError(f"{path}: not a COLMAP dense map (header {b'&'.join(fields)!r})") from None
    n = w * h * c
    if len(data) - pos != 4 * n:
        raise ValueError(f"{path}: header says {w}x{h}x{c} floats but the file holds {(len(data) - pos) / 4:g}")
    a = np.frombuffer(data, dtype="<f4", count=n, offset=pos).reshape(c, h, w).transpose(1, 2, 0)
    a = np.ascontiguousarray(a, dtype=np.float32)
    return a[:, :, 0] if c == 1 else a


@dataclass(frozen=True)
class Workspace:
    """Paths of one scene's COLMAP workspace."""

    root: Path

    @property
    def images(self) -> Path:
        return self.root / "images"

    @property
    def database(self) -> Path:
        return self.root / "database.db"

    @property
    def sparse(self) -> Path:
        return self.root / "sparse"

    @property
    def dense(self) -> Path:
        return self.root / "dense"

    def depth_map(self, image_name: str, kind: str = "geometric") -> Path:
        return self.dense / "stereo" / "depth_maps" / f"{image_name}.{kind}.bin"

    def normal_map(self, image_name: str, kind: str = "geometric") -> Path:
        return self.dense / "stereo" / "normal_maps" / f"{image_name}.{kind}.bin"

    @property
    def fused(self) -> Path:
        return self.dense / "fused.ply"

    @property
    def meshed(self) -> Path:
        return self.dense / "meshed-poisson.ply"

    def make(self) -> "Workspace":
        for p in (self.images, self.sparse, self.dense):
            p.mkdir(parents=True, exist_ok=True)
        return self
