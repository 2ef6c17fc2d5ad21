"""Small file helpers the reports and the result store share: atomic writes (temp file
and rename, so a crash never leaves half a file) and reading stored depth PNGs and meshes."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: str | os.PathLike, write) -> None:
    """write(binary file object) into a temp file beside `path`, then rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are for sharing
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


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

METRICS_FILE = "metrics.json"
# folders under OUT that hold no method's results
RESERVED = {"previews", "plots", "gt"}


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


def iter_metrics_files(out: str | os.PathLike):
    """OUT/<method>/<scene>/metrics.json, sorted."""
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(f"{out}: no such results folder")
    for method_dir in sorted(p for p in out.iterdir() if p.is_dir() and p.name not in RESERVED):
        for scene in sorted(p for p in method_dir.iterdir() if p.is_dir()):
            f = scene / METRICS_FILE
            if f.exists():
                yield f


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
