"""Error-coloured meshes and the two views of every scene, from stored meshes and rows.

Per scene (under OUT/plots/<scene>/):
- `<method>.accuracy.ply`: the method's mesh, each vertex coloured by its distance to the
  GT surface (what is wrong: floaters, offsets), and `<method>.completeness.ply`: the GT
  mesh coloured by its distance to the method's surface (what is missing). One colour map,
  clipped at twice the F-score threshold of the run (0-10 cm at the usual 5 cm); vertex
  colours plus a `distance` vertex property (metres), so MeshLab shows either.
- `top.png`: every method seen straight down on the whole scene, the ceiling cut away;
  `camera.png`: every method through one GT camera. One row per method, accuracy on the
  left, completeness on the right, the F-score of its row in the title, one colour bar.

The distances colour pictures only; the numbers in the titles are the stored rows' (a
report never recomputes a metric).
"""
from __future__ import annotations

import io
import textwrap
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from store.files import atomic_write, read_depth_png, read_mesh  # noqa: E402
from store.layout import MESH_FILE, gt_depth_png  # noqa: E402
from store.results import stored_eval_settings  # noqa: E402
from reports.render import BACKGROUND, perspective_view, render_pictures, top_view, up_axis  # noqa: E402

ERROR_CMAP = "turbo"  # distance colour map of meshes and depth errors (blue: right, red: off)
CLIP_FACTOR = 2.0  # the colour map spans 0 .. CLIP_FACTOR x the F-score threshold (issue 16)
CEILING_CUT = 0.75  # a top view keeps what lies below this share of the GT's height (floor 0, ceiling 1)
HEIGHT_PERCENTILES = (1, 99)  # the GT's floor and ceiling heights, robust to stray vertices
DPI = 100  # figures show the WIDTH-pixel renders 1:1
PNG_COMPRESSION = 3  # zlib level: a third faster than the default 6 for 10 % more bytes


def fscore_threshold(row: dict) -> float:
    """The Prec/Recall/F-score distance threshold (metres) the row was scored with: the run's
    evaluation settings stored beside it, else the default of its mesh protocol."""
    try:
        return float(stored_eval_settings(row["result_dir"])["threshold"])
    except (KeyError, TypeError, ValueError):
        from metrics.mesh import make_protocol

        return float(make_protocol(row.get("protocol") or "atlas").threshold)


def surface_distance(points: np.ndarray, mesh) -> np.ndarray:
    """N float64: unsigned distance (metres) from each point to the surface of a trimesh mesh
    (inf when the mesh has no triangles)."""
    import open3d as o3d
    import open3d.core as o3c

    if len(mesh.faces) == 0:
        return np.full(len(points), np.inf)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3c.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3c.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3c.Tensor(np.asarray(points, np.float32))).numpy().astype(np.float64)


def error_colors(distance_m: np.ndarray, clip_m: float) -> np.ndarray:
    """N x 4 uint8 RGBA of distances on ERROR_CMAP over 0..clip_m (beyond: the top colour)."""
    cmap = plt.get_cmap(ERROR_CMAP)
    return (cmap(np.clip(distance_m / clip_m, 0, 1)) * 255).round().astype(np.uint8)


def colored_mesh(mesh, distance_m: np.ndarray, clip_m: float):
    """A copy of a trimesh mesh with vertex colours and a `distance` vertex property."""
    import trimesh

    out = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False,
                          vertex_colors=error_colors(distance_m, clip_m))
    out.vertex_attributes["distance"] = distance_m.astype(np.float32)
    return out


def _write_ply(path: Path, mesh) -> Path:
    data = mesh.export(file_type="ply", include_attributes=True)
    atomic_write(path, lambda f: f.write(data))
    return path


def _faces(mesh, keep: np.ndarray):
    """The faces of a trimesh mesh where `keep` (one bool per face), vertex colours kept."""
    import trimesh

    out = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[keep], process=False)
    if getattr(mesh.visual, "kind", None) == "vertex":
        out.visual.vertex_colors = np.asarray(mesh.visual.vertex_colors)
    return out


def _pick_camera(cams: list[dict], folder: Path) -> dict:
    """The preview camera that sees the most of the room (largest median GT depth)."""
    def depth(c):
        p = gt_depth_png(folder, c["frame_id"])
        if not p.exists():
            return 0.0
        d = read_depth_png(p)
        return float(np.median(d[d > 0])) if (d > 0).any() else 0.0

    return max(cams, key=depth)


def _figure(panels: list[list[tuple[str, np.ndarray]]], title: str, clip_m: float, threshold_m: float):
    """Rows of (title, image) panels, shown 1:1, and one colour bar of distances in cm."""
    nrow, ncol = len(panels), max(len(r) for r in panels)
    h, w = panels[0][0][1].shape[:2]
    pw, ph = w / DPI, h / DPI + 0.35
    fig = plt.figure(figsize=(ncol * pw + 1.3, nrow * ph + 0.7), dpi=DPI)
    top = 1 - 0.7 / (nrow * ph + 0.7)
    gs = fig.add_gridspec(nrow, ncol, left=0.01, right=1 - 1.3 / (ncol * pw + 1.3), bottom=0.005, top=top,
                          wspace=0.02, hspace=0.35 / ph)
    for i, row in enumerate(panels):
        for j, (name, img) in enumerate(row):
            ax = fig.add_subplot(gs[i, j])
            ax.imshow(img, interpolation="nearest")
            if (img == BACKGROUND).all():
                ax.text(0.5, 0.5, "nothing of this mesh in view", ha="center", va="center", transform=ax.transAxes,
                        fontsize=11, color="0.4")
            ax.set_title(name, fontsize=10)
            ax.set_xticks([])
            ax.set_yticks([])
    cax = fig.add_axes([1 - 1.05 / (ncol * pw + 1.3), 0.25, 0.18 / (ncol * pw + 1.3), 0.5])
    sm = plt.cm.ScalarMappable(cmap=ERROR_CMAP, norm=plt.Normalize(0, clip_m * 100))
    cb = fig.colorbar(sm, cax=cax, extend="max")
    cb.set_label(f"distance (cm); F-score threshold {threshold_m * 100:g} cm", fontsize=9)
    cb.ax.axhline(threshold_m * 100, color="k", lw=1.5)
    title = "\n".join(textwrap.wrap(title, int(ncol * pw * 13)))
    fig.suptitle(title, fontsize=11, x=0.01, ha="left", y=1 - 0.15 / (nrow * ph + 0.7), va="top")
    return fig


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESSION})
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
    return path


def _label(r) -> str:
    f = r.get("fscore")
    fs = f"F-score {f:.3f}" if f is not None and np.isfinite(f) else "F-score -"
    return f"{r['method']}  ({fs})"


def scene_pictures(rows: list[dict], gt_mesh_path: Path, folder: Path, plots: Path, dataset: str, scene: str,
                   cams: list[dict], renderer: str = "raycast") -> dict:
    """Coloured PLYs and the two view figures of one scene. rows: its ok rows (one per
    method, with result_dir); folder: its preview (GT depth, cameras). Returns {'figures':
    [(title, path)], 'meshes': {method: {'mesh', 'accuracy', 'completeness'}}, 'renderer',
    'seconds'}."""
    t0 = time.perf_counter()
    gt = read_mesh(gt_mesh_path)
    out = plots / scene
    methods, meshes = [], {}
    threshold = min(fscore_threshold(r) for r in rows)
    clip = CLIP_FACTOR * threshold
    for r in rows:
        p = Path(r["result_dir"]) / MESH_FILE
        if not p.exists():
            continue
        pred = read_mesh(p)
        if len(pred.faces) == 0:
            continue
        name = Path(r["result_dir"]).parent.name
        acc = colored_mesh(pred, surface_distance(pred.vertices, gt), clip)
        comp = colored_mesh(gt, surface_distance(gt.vertices, pred), clip)
        meshes[r["method"]] = {"mesh": p, "accuracy": _write_ply(out / f"{name}.accuracy.ply", acc),
                               "completeness": _write_ply(out / f"{name}.completeness.ply", comp)}
        methods.append((r, acc, comp))
    result = {"figures": [], "meshes": meshes, "renderer": "", "seconds": 0.0}
    if not methods:
        return result
    up = up_axis(cams)
    a, s = up
    heights = s * np.asarray(gt.vertices)[:, a]
    floor, ceiling = np.percentile(heights, HEIGHT_PERCENTILES)
    cut = floor + CEILING_CUT * (ceiling - floor)
    lo, hi = np.array(gt.bounds[0], float), np.array(gt.bounds[1], float)
    if s > 0:
        hi[a] = cut
    else:
        lo[a] = -cut
    views = [("top", top_view(lo, hi, up), lambda m: _faces(m, s * np.asarray(m.triangles_center)[:, a] < cut),
              f"from above, what lies higher than {cut - floor:.1f} m cut away"),
             ("camera", perspective_view(_pick_camera(cams, folder)), lambda m: m, "through a GT camera")]
    used = set()
    for key, view, prepare, what in views:
        shown = [prepare(m) for _, acc, comp in methods for m in (acc, comp)]
        images, how = render_pictures(shown, view, renderer)
        used.add(how)
        panels = [[(f"{_label(r)}: accuracy", images[2 * i]), (f"{_label(r)}: completeness", images[2 * i + 1])]
                  for i, (r, _, _) in enumerate(methods)]
        title = (f"{dataset}/{scene}, {what}. Left: each method's mesh coloured by its distance to the GT "
                 f"(accuracy); right: the GT coloured by its distance to the method (completeness).")
        fig = _figure(panels, title, clip, threshold)
        result["figures"].append((f"Meshes of {scene}, {what}", _save(fig, out / f"{key}.png")))
    result["renderer"] = "; ".join(sorted(used))
    result["seconds"] = time.perf_counter() - t0
    return result
