"""Small file helpers the reports and the result store share: atomic writes (the one
`geometry.files.atomic_write`: temp file and rename, so a crash never leaves half a file)
and reading stored depth PNGs, meshes and result rows."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from geometry.files import atomic_write, atomic_write_text  # noqa: F401 - the one atomic write, re-exported
from metrics.table import OWN
from reports.layout import iter_metrics_files, shared_depth_path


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


def read_json(path: str | os.PathLike, data: bytes | None = None) -> dict:
    """A result file (or `data`, its bytes as already read) with inf/nan restored."""
    import json

    try:
        return _from_json(json.loads(Path(path).read_bytes() if data is None else data))
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read result file ({e})") from e


def upgrade_row(row: dict) -> dict:
    """A row as this version names its columns, so that an old results folder reports the
    same numbers as before:
    - rows written before `depth_from` (they have `depth_source`) held the own depth's
      figures unprefixed (abs_rel, ..., n_valid); n_gt stays: the mesh metrics overwrote it there;
    - rows written before the own depth had one word (depth_from 'method', columns
      depth_abs_rel, ...) become depth_from 'own', own_abs_rel, ...
    """
    from metrics.table import DEPTH_PREFIX, OWN, keys

    own = [*keys("2d")]
    stems = set(own) | {f"{k}_pooled" for k in own} | {"n_valid", "n_frames"}
    if "depth_source" in row and "depth_from" not in row:
        source = row["depth_source"]
        row = {(f"depth_{k}" if k in stems else k): v for k, v in row.items() if k != "depth_source"}
        row["depth_from"] = source
    if row.get("depth_from") == "method" or any(k.startswith("depth_") and k[6:] in stems for k in row):
        row = {(DEPTH_PREFIX[OWN] + k[6:] if k.startswith("depth_") and k[6:] in stems else k): v for k, v in row.items()}
        if row.get("depth_from") == "method":
            row["depth_from"] = OWN
    if row.get("status") == "failed" and "fscore" not in row and row.get("protocol") in ("atlas", "culled"):
        from metrics.mesh import empty_scores  # a failed row from before the policy: it counts as empty

        row = dict(empty_scores(row["protocol"]), **row)
    return row


SHARED_COLUMNS = ("shared_abs_rel", "shared_pixels", "shared_methods")


def _attach_shared(out, rows: list[tuple[dict, str]]) -> None:
    """Give the rows of one results folder (row, sha1 of its metrics.json) their
    shared-pixel depth columns from OUT/shared/<dataset>/<scene>/ (bench.shared_depth),
    where that file is current: made from exactly the ok own-depth rows (depth_from
    'own', its convention) the folder holds for that scene, as they are now."""
    by_scene: dict[tuple, list[tuple[dict, str]]] = {}
    for row, digest in rows:
        by_scene.setdefault((row.get("dataset"), row["scene"]), []).append((row, digest))
    for (dataset, scene), group in by_scene.items():
        path = shared_depth_path(out, str(dataset), scene)
        if not path.exists():
            continue
        try:
            doc = read_json(path)
        except ValueError:
            continue
        convention = doc.get("eval", {}).get("convention")
        own = {r["method"]: (r, d) for r, d in group if r.get("status") == "ok" and r.get("depth_from") == OWN
               and r.get("convention") == convention}
        inputs = doc.get("inputs", {})
        if set(own) != set(inputs) or any(own[m][1] != inputs[m] for m in own):
            continue  # stale: a method ran again or joined since; the next run remakes it
        for m, (r, _) in own.items():
            r.update({k: v for k, v in doc.get("methods", {}).get(m, {}).items() if k in SHARED_COLUMNS})


def load_rows(*outs: str | os.PathLike) -> list[dict]:
    """Every stored scene row under one or more results folders (shards of one run may
    write to one folder or to several). A (dataset, method, scene) seen twice keeps the
    later folder's row. Each row gains `result_dir`, the folder of its artefacts, and
    the shared-pixel depth columns (SHARED_COLUMNS) where a current file holds them."""
    import hashlib

    rows: dict[tuple, dict] = {}
    for out in outs:
        found = []
        for f in iter_metrics_files(out):
            data = f.read_bytes()
            row = read_json(f, data).get("row")
            if not isinstance(row, dict) or "method" not in row or "scene" not in row:
                raise ValueError(f"{f}: no result row (expected 'row' with 'method' and 'scene')")
            found.append((dict(upgrade_row(row), result_dir=str(f.parent)), hashlib.sha1(data).hexdigest()))
        _attach_shared(out, found)
        for row, _ in found:
            rows[(row.get("dataset"), row["method"], row["scene"])] = row
    return list(rows.values())
