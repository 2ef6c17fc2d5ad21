"""The files of a results folder other than JSON: text written atomically (the one
`geometry.files.atomic_write`: temp file and rename, so a crash never leaves half a
file), stored depth PNGs (uint16 millimetres, as ScanNet), meshes (PLY), tables (CSV)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from geometry.files import PNG_COMPRESS_LEVEL, atomic_write, atomic_write_text

__all__ = ["atomic_write", "write_text", "read_depth_png", "write_depth_png", "read_mesh", "write_mesh",
           "write_rows_csv"]


def write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_text(path, text)


def read_depth_png(path: str | os.PathLike) -> np.ndarray:
    """A uint16 millimetre PNG as H x W float32 metres (0 = invalid)."""
    try:
        with Image.open(path) as im:
            a = np.asarray(im)
    except OSError as e:
        raise ValueError(f"{path}: cannot read depth PNG ({e})") from e
    if a.ndim != 2 or a.dtype not in (np.uint16, np.int32, np.uint8):
        raise ValueError(f"{path}: expected a single-channel 16-bit depth PNG, got {a.dtype} {a.shape}")
    return a.astype(np.float32) / 1000.0


def write_depth_png(path: str | os.PathLike, depth_m: np.ndarray) -> None:
    """H x W float32 metres (0 = invalid) as a uint16 millimetre PNG (ScanNet's format);
    depth beyond 65.535 m or non-finite becomes 0."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0)
    mm = np.where(mm <= np.iinfo(np.uint16).max, mm, 0).astype(np.uint16)
    atomic_write(Path(path), lambda f: Image.fromarray(mm).save(f, format="PNG", compress_level=PNG_COMPRESS_LEVEL))


def read_mesh(path: str | os.PathLike):
    """A PLY (or any trimesh format) as trimesh.Trimesh, vertices in world metres."""
    import trimesh

    try:
        return trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds; name the file
        raise ValueError(f"{path}: cannot read mesh ({e})") from e


def write_mesh(path: str | os.PathLike, mesh) -> None:
    """A trimesh.Trimesh as binary PLY."""
    blob = mesh.export(file_type="ply")
    atomic_write(Path(path), lambda f: f.write(blob))


def write_rows_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    import pandas as pd

    write_text(path, pd.DataFrame(rows).to_csv(index=False))
