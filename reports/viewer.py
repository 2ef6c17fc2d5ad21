"""The interactive 3D view of each scene in report.html, from stored meshes and rows.

Per scene, OUT/plots/<scene>/view.js holds the GT and every method's surface, decimated for
the web (Open3D's quadric decimation, at most MAX_TRIANGLES each, all of them under
MAX_SCENE_BYTES) as gzipped binary glTF (reports.glb) in base64, with what the page needs
beside them: the stored F-score, precision and recall of each row, the GT key frames'
cameras, the colour map. A method's mesh carries its accuracy (each vertex's distance to
the GT surface), the GT one completeness colour set per method (distance to that method's
surface): the same 0 .. CLIP_FACTOR x threshold map as the static pictures
(reports.pictures). A point cloud from outside (`reconbench score` with a PLY without
faces) is drawn as points, subsampled to MAX_POINTS.

The data is a script, not a fetched file, so that the page works when opened from disk
(browsers refuse fetch() on file://) as well as served; three.js (reports/static, vendored
from npm) and the viewer's own script are copied to OUT/plots/viewer/ once per report.
Nothing is fetched from the network when the page opens.
"""
from __future__ import annotations

import base64
import gzip
import html
import json
import math
import os
import time
from importlib import resources
from pathlib import Path

import numpy as np

from reports.glb import glb_bytes, spatial_order
from store.files import atomic_write, read_mesh
from store.layout import MESH_FILE
from reports.pictures import CLIP_FACTOR, ERROR_CMAP, fscore_threshold, surface_distance

MAX_TRIANGLES = 100_000  # per mesh: what a browser turns smoothly on a laptop's GPU
MAX_POINTS = 200_000  # per outside point cloud
MAX_SCENE_BYTES = 5_000_000  # a scene's view.js at most (the page loads every scene it shows)
MIN_TRIANGLES = 500  # below this a mesh shows nothing a reader can judge: the budget is too small
BUDGET_TRIES = 4  # rounds of shrinking every mesh alike until the scene fits its budget
VIEW_FILE = "view.js"
VIEW_FORMAT = 1  # in the pictures' cache key: a new format of view.js redraws the scenes once
ASSETS = ("three-viewer.min.js", "viewer.js", "viewer.css")  # reports/static -> OUT/plots/viewer/
ASSET_DIR = "viewer"
LEVELS = 256  # one byte a vertex: the index into the colour map, as matplotlib quantizes it


def error_levels(distance_m: np.ndarray, clip_m: float) -> np.ndarray:
    """N uint8: each distance's entry of the LEVELS-colour map over 0..clip_m (beyond: the top),
    the index matplotlib picks, so the colours equal reports.pictures.error_colors."""
    x = np.nan_to_num(np.asarray(distance_m, np.float64) / clip_m, nan=1.0, posinf=1.0)
    return np.clip(np.floor(x * LEVELS), 0, LEVELS - 1).astype(np.uint8)


def colour_map() -> str:
    """The error colour map as LEVELS x RGB hex (what error_colors gives for each level)."""
    import matplotlib.pyplot as plt

    rgb = (plt.get_cmap(ERROR_CMAP)(np.arange(LEVELS))[:, :3] * 255).round().astype(np.uint8)
    return rgb.tobytes().hex()


def read_surface(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(N x 3 vertices, M x 3 faces) of a stored mesh, faces None for a point cloud (which
    store.files.read_mesh, forcing a mesh, would read as empty)."""
    import trimesh

    try:
        mesh = trimesh.load(path, process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds; name the file
        raise ValueError(f"{path}: cannot read a mesh or point cloud ({e})") from e
    if isinstance(mesh, trimesh.Scene):
        mesh = read_mesh(path)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), np.int64).reshape(-1, 3)
    return np.asarray(mesh.vertices, np.float64), (faces if len(faces) else None)


def decimate(vertices: np.ndarray, faces: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """Open3D's quadric decimation to at most max_triangles (the mesh as it is when smaller)."""
    import open3d as o3d

    if len(faces) <= max_triangles:
        return vertices, faces
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    m = m.simplify_quadric_decimation(target_number_of_triangles=int(max_triangles))
    m.remove_unreferenced_vertices()
    return np.asarray(m.vertices), np.asarray(m.triangles, np.int64)


def subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    """At most max_points of a point cloud (seeded: the same picture every time)."""
    if len(points) <= max_points:
        return points
    return points[np.sort(np.random.default_rng(0).choice(len(points), int(max_points), replace=False))]


def distance_to(points: np.ndarray, surface: tuple[np.ndarray, np.ndarray | None]) -> np.ndarray:
    """N distances (metres) from points to a surface: its triangles, or its points when it has none."""
    vertices, faces = surface
    if faces is not None:
        import trimesh

        return surface_distance(points, trimesh.Trimesh(vertices, faces, process=False))
    from scipy.spatial import cKDTree

    return cKDTree(vertices).query(points)[0] if len(vertices) else np.full(len(points), np.inf)


def _packed(positions, faces, values) -> str:
    """base64 of the gzipped .glb, its triangles and vertices in spatial order."""
    glb = glb_bytes(*spatial_order(positions, faces, values))
    return base64.b64encode(gzip.compress(glb, compresslevel=9, mtime=0)).decode()


def _shapes(gt, preds: list, clip_m: float, max_triangles: int) -> tuple[dict, list[dict]]:
    """The GT and each method's surface reduced to max_triangles (points: the same share of
    MAX_POINTS), coloured, packed. preds: (surface, ...) in the order of the methods."""
    def reduce(surface):
        v, f = surface
        if f is None:
            return subsample(v, MAX_POINTS * max_triangles // MAX_TRIANGLES), None
        return decimate(v, f, max_triangles)

    gt_v, gt_f = reduce(gt)
    gt_values = {f"_ERROR_{i}": error_levels(distance_to(gt_v, p), clip_m) for i, p in enumerate(preds)}
    shapes = []
    for p in preds:
        v, f = reduce(p)
        points = f is None
        shapes.append({"glb": _packed(v, f, {"_ERROR_0": error_levels(distance_to(v, gt), clip_m)}),
                       "kind": "points" if points else "mesh", "count": int(len(v) if points else len(f))})
    return {"glb": _packed(gt_v, gt_f, gt_values), "count": int(len(gt_f))}, shapes


def key_frame_cameras(cams: list[dict]) -> list[dict]:
    """Each preview camera as the page's camera: eye, forward and up (world, from the OpenCV
    cam_to_world: z forward, y down) and the vertical field of view of its GT depth image."""
    out = []
    for c in cams:
        c2w = np.asarray(c["cam_to_world"], float)
        fy, h = float(np.asarray(c["K"], float)[1, 1]), float(c["hw"][0])
        out.append({"frame_id": str(c["frame_id"]), "eye": c2w[:3, 3].tolist(), "forward": c2w[:3, 2].tolist(),
                    "up": (-c2w[:3, 1]).tolist(), "fov_y_deg": math.degrees(2 * math.atan(h / 2 / fy))})
    return out


def _number(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def scene_view(rows: list[dict], gt_mesh_path: Path, plots: Path, dataset: str, scene: str, cams: list[dict],
               up: tuple[int, float]) -> dict | None:
    """Write plots/<scene>/view.js for one scene's ok rows (each with result_dir) and its GT
    mesh; None when no row has a surface. up: (world axis, sign) of up (reports.render.up_axis).
    Returns {'view': path, 'bytes', 'triangles': {name: count}, 'seconds'}."""
    t0 = time.perf_counter()
    gt = read_surface(gt_mesh_path)
    if gt[1] is None:
        return None
    methods = []
    for r in rows:
        p = Path(r["result_dir"]) / MESH_FILE
        if p.exists():
            surface = read_surface(p)
            if len(surface[0]):
                methods.append((r, surface))
    if not methods:
        return None
    threshold = min(fscore_threshold(r) for r, _ in methods)
    clip = CLIP_FACTOR * threshold
    max_triangles = MAX_TRIANGLES
    for _ in range(BUDGET_TRIES):
        gt_shape, shapes = _shapes(gt, [s for _, s in methods], clip, max_triangles)
        size = len(gt_shape["glb"]) + sum(len(s["glb"]) for s in shapes)
        if size <= MAX_SCENE_BYTES:
            break
        max_triangles = int(max_triangles * MAX_SCENE_BYTES / size * 0.9)
        if max_triangles < MIN_TRIANGLES:
            break
    if size > MAX_SCENE_BYTES:
        raise ValueError(f"{scene}: the 3D view does not fit {MAX_SCENE_BYTES} bytes even at {max_triangles} "
                         f"triangles a mesh")
    up_vector = [0.0, 0.0, 0.0]
    up_vector[up[0]] = up[1]
    doc = {"dataset": dataset, "scene": scene, "clip_m": clip, "threshold_m": threshold, "colour_map": colour_map(),
           "up": up_vector, "key_frames": key_frame_cameras(cams), "gt": gt_shape,
           "methods": [dict(shape, method=str(r["method"]), label=str(r.get("label") or r["method"]),
                            fscore=_number(r.get("fscore")), prec=_number(r.get("prec")),
                            recall=_number(r.get("recall")))
                       for (r, _), shape in zip(methods, shapes)]}
    text = f"reconbenchScene({json.dumps(doc, separators=(',', ':'))});\n".encode()
    path = plots / scene / VIEW_FILE
    atomic_write(path, lambda f: f.write(text))
    return {"view": path, "bytes": len(text), "seconds": time.perf_counter() - t0,
            "triangles": {"GT": gt_shape["count"], **{m["method"]: m["count"] for m in doc["methods"]}}}


def copy_assets(plots: Path) -> Path:
    """three.js and the viewer's script and style into plots/viewer/ (what the page loads)."""
    target = plots / ASSET_DIR
    static = resources.files("reports") / "static"
    for name in ASSETS:
        data = (static / name).read_bytes()
        atomic_write(target / name, lambda f: f.write(data))
    return target


def views_html(views: dict[str, Path], out: Path) -> str:
    """The page's 3D views: one block per scene (scene -> its view.js), the scripts that draw
    them, paths relative to the page in `out`."""
    if not views:
        return ""
    assets = copy_assets(out / "plots")

    def rel(p: Path) -> str:
        return html.escape(Path(os.path.relpath(p, out)).as_posix())

    blocks = [f'<h3>{html.escape(scene)}</h3>\n<div class="rb-view" data-scene="{html.escape(scene)}" '
              f'data-src="{rel(path)}"><noscript>The 3D view needs JavaScript.</noscript></div>'
              for scene, path in views.items()]
    return (f'<link rel="stylesheet" href="{rel(assets / "viewer.css")}">\n'
            + "\n".join(blocks)
            + f'\n<script src="{rel(assets / "three-viewer.min.js")}"></script>'
            + f'\n<script src="{rel(assets / "viewer.js")}"></script>\n')
