"""The results layout: where every file of a results folder lives, and the schema of the
previews' cameras.json. The writer (store.results, called by bench.runner) and the
readers (store.results.load_rows, reports/) both take their paths from here, so the two
can never disagree.

    OUT/<method>/<scene>/mesh.ply            the method's mesh (when it returned one)
    OUT/<method>/<scene>/depth/<frame>.png   the depth its 2D columns score (uint16 mm)
    OUT/<method>/<scene>/tsdf.npz            its TSDF (when it returned one)
    OUT/<method>/<scene>/frames.csv          per-frame depth metrics
    OUT/<method>/<scene>/metrics.json        the scene's row, written last
    OUT/previews/<dataset>/<scene>/          GT depth, GT mesh and cameras of a few frames,
        gt_depth/<frame>.png, gt_mesh.ply,   so that reports draw pictures without a dataset
        cameras.json
    OUT/gt/                                  the GT cache (bench.gt)
    OUT/shared/<dataset>/<scene>/shared_depth.json   AbsRel of every own-depth method on the
                                             pixels they all cover (store.shared_depth)
    OUT/plots/                               figures of the reports
    OUT/leaderboard.md, leaderboard.csv, scenes.csv, report.md, report.html

A method name may hold a colon (`volumefusion:conv3d`), which some filesystems refuse:
its folder replaces ':' by '+' (`volumefusion+conv3d`); `metrics.json` keeps the real name.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

METRICS_FILE = "metrics.json"
MESH_FILE = "mesh.ply"
TSDF_FILE = "tsdf.npz"
FRAMES_FILE = "frames.csv"
DEPTH_DIR = "depth"
ARTEFACTS = (MESH_FILE, TSDF_FILE, FRAMES_FILE)  # files of a scene besides metrics.json and depth/

# the reports, at the top of OUT
LEADERBOARD_MD = "leaderboard.md"
LEADERBOARD_CSV = "leaderboard.csv"
SCENES_CSV = "scenes.csv"
REPORT_MD = "report.md"
REPORT_HTML = "report.html"

PREVIEWS = "previews"
PLOTS = "plots"
GT_CACHE = "gt"
SHARED = "shared"
SHARED_DEPTH_FILE = "shared_depth.json"
# folders under OUT that hold no method's results
RESERVED = {PREVIEWS, PLOTS, GT_CACHE, SHARED}

# a row's 2D columns: `depth_from` ("own", "mesh" or "none") names the depth the
# leaderboard shows; the columns of each depth carry its prefix (own_abs_rel: the
# method's own depth maps, mesh_abs_rel: depth rendered from its mesh), both kept
from metrics.table import DEPTH_PREFIX as DEPTH_COLUMN_PREFIX  # noqa: E402,F401 - declared once, in metrics.table

CAMERAS_FILE = "cameras.json"
GT_DEPTH_DIR = "gt_depth"
GT_MESH_FILE = "gt_mesh.ply"


def method_dir_name(method: str) -> str:
    """Filesystem-safe folder name of a method ('volumefusion:conv3d' -> 'volumefusion+conv3d')."""
    bad = set('/\\*?"<>|')
    if any(c in bad for c in method) or method in RESERVED or not method.strip():
        raise ValueError(f"method name {method!r} cannot name a results folder")
    return method.replace(":", "+")


def scene_dir(out: str | os.PathLike, method: str, scene: str) -> Path:
    return Path(out) / method_dir_name(method) / scene


def gt_cache_dir(out: str | os.PathLike, dataset: str) -> Path:
    """OUT/gt/<dataset>/: bench.gt's cache of GT TSDFs and meshes."""
    return Path(out) / GT_CACHE / dataset


def shared_depth_path(out: str | os.PathLike, dataset: str, scene: str) -> Path:
    """OUT/shared/<dataset>/<scene>/shared_depth.json: {schema, dataset, scene, eval,
    inputs: {method: sha1 of its metrics.json}, methods: {method: {shared_abs_rel,
    shared_pixels, shared_methods}}} (store.shared_depth)."""
    return Path(out) / SHARED / dataset / scene / SHARED_DEPTH_FILE


def depth_png(result_dir: str | os.PathLike, frame_id: str) -> Path:
    """The scored depth of one frame in a scene's result folder."""
    return Path(result_dir) / DEPTH_DIR / f"{frame_id}.png"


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


# ---------------------------------------------------------------- previews


def preview_dir(out: str | os.PathLike, dataset: str, scene: str) -> Path:
    return Path(out) / PREVIEWS / dataset / scene


def gt_depth_png(folder: str | os.PathLike, frame_id: str) -> Path:
    """A preview's GT depth of one frame."""
    return Path(folder) / GT_DEPTH_DIR / f"{frame_id}.png"


def preview_folders(out: str | os.PathLike) -> list[Path]:
    """OUT/previews/<dataset>/<scene>/ of every preview with a cameras.json, sorted."""
    return [p.parent for p in sorted((Path(out) / PREVIEWS).glob(f"*/*/{CAMERAS_FILE}"))]


def camera_record(frame_id: str, K, cam_to_world, hw) -> dict:
    """One frame of cameras.json: frame_id, K (3x3 at the GT depth), cam_to_world (4x4),
    hw (the GT depth's height, width)."""
    return {"frame_id": frame_id, "K": np.asarray(K).tolist(), "cam_to_world": np.asarray(cam_to_world).tolist(),
            "hw": [int(v) for v in hw]}


def cameras_document(dataset: str, scene: str, frames: list[dict], fingerprint: dict | None) -> dict:
    """cameras.json: {dataset, scene, frames: [camera_record], fingerprint}; `fingerprint`
    names the frames the preview was made from (bench.cache_key.scene_fingerprint)."""
    return {"dataset": dataset, "scene": scene, "frames": frames, "fingerprint": fingerprint}


def read_preview_cameras(folder: str | os.PathLike) -> list[dict]:
    """The camera records of a preview's cameras.json."""
    path = Path(folder) / CAMERAS_FILE
    try:
        return json.loads(path.read_text())["frames"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: unreadable preview cameras ({e})") from e
