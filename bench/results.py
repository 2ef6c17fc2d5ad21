"""The result store: one folder per method and scene, written atomically, in the layout
that reports.layout describes (the readers in reports/ take their paths from there too).

A scene whose `metrics.json` exists is done: the file is written after every artefact,
by temp file and rename, so a crash never leaves a half-written scene looking complete.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from reports.io import (  # noqa: F401 - re-exported: the store reads what it writes
    atomic_write, load_rows, read_depth_png, read_json, read_mesh, write_text,
)
from reports.layout import (  # noqa: F401 - re-exported
    ARTEFACTS, CAMERAS_FILE, DEPTH_DIR, FRAMES_FILE, GT_DEPTH_DIR, GT_MESH_FILE, MESH_FILE, METRICS_FILE, PREVIEWS,
    RESERVED, TSDF_FILE, camera_record, cameras_document, depth_png, gt_cache_dir, gt_depth_png, iter_metrics_files,
    method_dir_name, preview_dir, scene_dir,
)


def _json_safe(value):
    """inf/nan are not JSON: store them as strings 'inf' / '-inf' / 'nan'."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist()) if value.size <= 64 else f"array {value.dtype} {value.shape}"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def write_json(path: str | os.PathLike, data: dict) -> None:
    # default=str: a method's free-form `info` may hold objects JSON has no type for
    text = json.dumps(_json_safe(data), indent=2, sort_keys=True, allow_nan=False, default=str)
    write_text(path, text + "\n")


def write_depth_png(path: str | os.PathLike, depth_m: np.ndarray) -> None:
    """H x W float32 metres (0 = invalid) as a uint16 millimetre PNG (ScanNet's format);
    depth beyond 65.535 m or non-finite becomes 0."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.rint(d * 1000.0), 0)
    mm = np.where(mm <= np.iinfo(np.uint16).max, mm, 0).astype(np.uint16)
    atomic_write(Path(path), lambda f: Image.fromarray(mm).save(f, format="PNG"))


def write_mesh(path: str | os.PathLike, mesh) -> None:
    """A trimesh.Trimesh as binary PLY."""
    blob = mesh.export(file_type="ply")
    atomic_write(Path(path), lambda f: f.write(blob))


def write_rows_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    import pandas as pd

    text = pd.DataFrame(rows).to_csv(index=False)
    write_text(path, text)


class SceneResult:
    """The artefacts of one method on one scene, under OUT/<method>/<scene>/."""

    def __init__(self, out: str | os.PathLike, method: str, scene: str):
        self.dir = scene_dir(out, method, scene)

    @property
    def metrics_path(self) -> Path:
        return self.dir / METRICS_FILE

    def is_done(self, cache_key: dict) -> bool:
        """True when metrics.json exists, its row succeeded and it was made with the same
        method config hash and evaluation settings (failed scenes are tried again)."""
        if not self.metrics_path.exists():
            return False
        try:
            stored = read_json(self.metrics_path)
        except ValueError:
            return False
        return stored.get("cache_key") == cache_key and stored.get("row", {}).get("status") == "ok"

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

    def save_row(self, row: dict, cache_key: dict, extra: dict | None = None) -> None:
        """metrics.json: the row, the cache key, anything else worth keeping. Written last."""
        write_json(self.metrics_path, {"row": row, "cache_key": cache_key, **(extra or {})})


# ---------------------------------------------------------------- previews for reports


def preview_is_current(out, dataset: str, scene: str, fingerprint: dict) -> bool:
    """True when the scene's preview was made from the frames `fingerprint` names
    (bench.runner.scene_fingerprint), not from another root or frame selection."""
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


# ---------------------------------------------------------------- one writer per results folder


def check_writable_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """Create the folder `path` if needed and prove that a file can be written there,
    before any work: a one-line ValueError when it is a file or cannot be written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{what} {p} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{what} {p}: cannot create the folder ({e.strerror or e})") from None
    from geometry import files

    # one probe per process: DDP ranks check the same --out at once
    probe = p / f".reconbench-write-test.{os.getpid()}"
    try:
        files.atomic_write(probe, lambda f: None)  # the very way every result file is written
        probe.unlink()
    except OSError as e:
        raise ValueError(f"{what} {p} is not writable ({e.strerror or e})") from None
    return p


class ResultsLocked(ValueError):
    """Another live run writes the same scenes of this results folder."""


def _lock_name(shard: tuple[int, int]) -> str:
    return ".reconbench-run.lock" if tuple(shard) == (1, 1) else f".reconbench-run.shard-{shard[0]}-of-{shard[1]}.lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


class RunLock:
    """OUT/.reconbench-run.lock (a shard's: .reconbench-run.shard-K-of-N.lock) while a run
    writes there, so that a second run into the same folder stops at once with a clear
    message instead of doing all the work again. A whole run conflicts with any live lock,
    a shard with a whole run and with the same shard (shards of a job array share OUT).
    A lock whose process is gone (same host) is stale: it is removed with a warning."""

    def __init__(self, out: str | os.PathLike, shard: tuple[int, int] = (1, 1)):
        self.out = Path(out)
        self.shard = tuple(shard)
        self.path = self.out / _lock_name(self.shard)

    def _conflicts(self) -> list[Path]:
        if self.shard == (1, 1):
            return sorted(self.out.glob(".reconbench-run*.lock"))
        return [p for p in (self.out / _lock_name((1, 1)), self.path) if p.exists()]

    def _holder(self, path: Path) -> dict | None:
        """The live holder of `path`, or None after removing a stale lock."""
        import socket

        try:
            info = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            info = {}
        pid, host = info.get("pid"), info.get("host")
        if isinstance(pid, int) and host == socket.gethostname() and not _pid_alive(pid):
            import sys

            print(f"warning: removing the stale lock {path} (process {pid} is gone)", file=sys.stderr)
            path.unlink(missing_ok=True)
            return None
        return info

    def __enter__(self):
        import socket
        import sys
        import time

        for other in self._conflicts():
            info = self._holder(other)
            if info is not None:
                raise ResultsLocked(
                    f"{self.out} is in use by another reconbench run (pid {info.get('pid', '?')} on "
                    f"{info.get('host', '?')}, since {info.get('started', '?')}, lock {other.name}): wait for it "
                    f"to finish or pass another --out; delete {other} if no such run is going")
        payload = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "argv": sys.argv,
                              "started": time.strftime("%Y-%m-%d %H:%M:%S")})
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:  # taken between the check and now
            raise ResultsLocked(f"{self.out} is in use by another reconbench run (lock {self.path.name}); "
                                "wait for it to finish or pass another --out") from None
        with os.fdopen(fd, "w") as f:
            f.write(payload)
        return self

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False
