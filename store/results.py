"""One scene's result folder (written by the runner) and the rows of a results folder
(read by every report), in the layout of store.layout.

A scene whose `metrics.json` exists is done: the file is written after every artefact,
by temp file and rename, so a crash never leaves a half-written scene looking complete.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from store import shared_depth
from store.codec import read_json, write_json
from store.files import write_depth_png, write_mesh, write_rows_csv
from store.layout import (
    ARTEFACTS, CAMERAS_FILE, DEPTH_DIR, FRAMES_FILE, GT_DEPTH_DIR, GT_MESH_FILE, MESH_FILE, METRICS_FILE, TSDF_FILE,
    camera_record, cameras_document, depth_png, gt_depth_png, iter_metrics_files, preview_dir, scene_dir,
)
from store.row import OK, SceneRow, normalise


class SceneResult:
    """The artefacts of one method on one scene, under OUT/<method>/<scene>/."""

    def __init__(self, out: str | os.PathLike, method: str, scene: str):
        self.dir = scene_dir(out, method, scene)

    @property
    def metrics_path(self) -> Path:
        return self.dir / METRICS_FILE

    def stored(self) -> dict | None:
        """The stored metrics.json ({row, cache_key, ...}), None when absent or unreadable."""
        if not self.metrics_path.exists():
            return None
        try:
            return read_json(self.metrics_path)
        except ValueError:
            return None

    def cached_row(self, cache_key: dict) -> dict | None:
        """The stored row when it succeeded and was made with the same cache key (method
        config hash, evaluation settings, ...), else None (failed scenes are tried again)."""
        stored = self.stored()
        if stored is None or stored.get("cache_key") != cache_key or stored.get("row", {}).get("status") != OK:
            return None
        return stored["row"]

    def is_done(self, cache_key: dict) -> bool:
        return self.cached_row(cache_key) is not None

    def clear(self) -> None:
        """Remove a previous run's metrics.json first (so a crash mid-scene never leaves an
        old row beside new artefacts), then its artefacts (so none of them outlives it)."""
        self.metrics_path.unlink(missing_ok=True)
        for name in ARTEFACTS:
            (self.dir / name).unlink(missing_ok=True)
        shutil.rmtree(self.dir / DEPTH_DIR, ignore_errors=True)

    def save_reconstruction(self, recon) -> None:
        """mesh.ply and tsdf.npz of a methods.base.Reconstruction, where it has them."""
        if recon.mesh is not None and len(getattr(recon.mesh, "faces", [])) > 0:
            write_mesh(self.dir / MESH_FILE, recon.mesh)
        if recon.tsdf is not None:
            recon.tsdf.save(self.dir / TSDF_FILE)

    def save_depth(self, frame_id: str, depth_m: np.ndarray) -> None:
        """depth/<frame>.png: H x W metres as uint16 millimetres."""
        write_depth_png(depth_png(self.dir, frame_id), depth_m)

    def save_frames(self, rows: list[dict]) -> None:
        if rows:
            write_rows_csv(self.dir / FRAMES_FILE, rows)

    def save_row(self, row: SceneRow | dict, cache_key: dict, extra: dict | None = None) -> dict:
        """metrics.json: the row, the cache key, anything else worth keeping. Written last.
        Returns the row as stored (flat)."""
        flat = row.to_dict() if isinstance(row, SceneRow) else dict(row)
        write_json(self.metrics_path, {"row": flat, "cache_key": cache_key, **(extra or {})})
        return flat


def stored_eval_settings(result_dir: str | os.PathLike) -> dict:
    """The evaluation settings a stored row was made with (its cache key's `eval`: protocol,
    threshold, ...); a KeyError or ValueError when the file has none."""
    return read_json(Path(result_dir) / METRICS_FILE)["cache_key"]["eval"]


def load_rows(*outs: str | os.PathLike) -> list[dict]:
    """Every stored scene row under one or more results folders (shards of one run may
    write to one folder or to several), migrated to this version (store.row.normalise).
    A (dataset, method, scene) seen twice keeps the later folder's row. Each row gains
    `result_dir`, the folder of its artefacts, and the shared-pixel depth columns
    (store.shared_depth.SHARED_COLUMNS) where a current file holds them."""
    rows: dict[tuple, dict] = {}
    for out in outs:
        found = []
        for f in iter_metrics_files(out):
            data = f.read_bytes()
            try:
                row = normalise(read_json(f, data).get("row"))
            except ValueError as e:
                raise ValueError(f"{f}: {e}") from None
            found.append((dict(row, result_dir=str(f.parent)), shared_depth.metrics_digest(f, data)))
        shared_depth.attach(out, found)
        for row, _ in found:
            rows[(row.get("dataset"), row["method"], row["scene"])] = row
    return list(rows.values())


# ---------------------------------------------------------------- previews for reports


def preview_is_current(out, dataset: str, scene: str, fingerprint: dict) -> bool:
    """True when the scene's preview was made from the frames `fingerprint` names
    (bench.cache_key.scene_fingerprint), not from another root or frame selection."""
    path = preview_dir(out, dataset, scene) / CAMERAS_FILE
    if not path.exists():
        return False
    try:
        return read_json(path).get("fingerprint") == json.loads(json.dumps(fingerprint, default=str))
    except ValueError:
        return False


def save_preview(out, dataset: str, scene: str, frames: list, gt_mesh, fingerprint: dict | None = None) -> None:
    """GT depth and cameras of a few frames (frames: geometry.types.Frame) and the GT mesh
    of one scene, for the reports' depth-error and mesh pictures; `fingerprint` says which
    frames they come from."""
    d = preview_dir(out, dataset, scene)
    (d / CAMERAS_FILE).unlink(missing_ok=True)  # written last: no stale preview survives a failure
    shutil.rmtree(d / GT_DEPTH_DIR, ignore_errors=True)
    (d / GT_MESH_FILE).unlink(missing_ok=True)
    cams = []
    for fr in frames:
        write_depth_png(gt_depth_png(d, fr.frame_id), fr.depth)
        cams.append(camera_record(fr.frame_id, fr.K_depth, fr.cam_to_world, fr.depth.shape))
    if gt_mesh is not None and len(gt_mesh.faces) > 0:
        write_mesh(d / GT_MESH_FILE, gt_mesh)
    write_json(d / CAMERAS_FILE, cameras_document(dataset, scene, cams, fingerprint))
