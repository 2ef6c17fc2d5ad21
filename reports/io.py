"""Small file helpers the reports and the result store share: atomic writes (the one
`geometry.files.atomic_write`: temp file and rename, so a crash never leaves half a file)
and reading stored depth PNGs, meshes and result rows."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from geometry.files import atomic_write, atomic_write_text  # noqa: F401 - the one atomic write, re-exported
from reports.layout import iter_metrics_files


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


def read_mesh(path: str | os.PathLike):
    """A PLY (or any trimesh format) as trimesh.Trimesh, vertices in world metres."""
    import trimesh

    try:
        return trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds; name the file
        raise ValueError(f"{path}: cannot read mesh ({e})") from e


# ---------------------------------------------------------------- result rows

def _from_json(value):
    """JSON has no inf/nan: the store writes them as the strings 'inf', '-inf', 'nan'."""
    if isinstance(value, dict):
        return {k: _from_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_json(v) for v in value]
    if value in ("inf", "-inf", "nan"):
        return float(value)
    return value


def read_json(path: str | os.PathLike) -> dict:
    import json

    try:
        return _from_json(json.loads(Path(path).read_text()))
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read result file ({e})") from e


def load_rows(*outs: str | os.PathLike) -> list[dict]:
    """Every stored scene row under one or more results folders (shards of one run may
    write to one folder or to several). A (dataset, method, scene) seen twice keeps the
    later folder's row. Each row gains `result_dir`, the folder of its artefacts."""
    rows: dict[tuple, dict] = {}
    for out in outs:
        for f in iter_metrics_files(out):
            row = read_json(f).get("row")
            if not isinstance(row, dict) or "method" not in row or "scene" not in row:
                raise ValueError(f"{f}: no result row (expected 'row' with 'method' and 'scene')")
            row = dict(row, result_dir=str(f.parent))
            rows[(row.get("dataset"), row["method"], row["scene"])] = row
    return list(rows.values())
