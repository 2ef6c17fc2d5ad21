"""Offscreen pictures of meshes from one view, grey-shaded or in their vertex colours.

A view is a JSON-able pinhole camera (K, cam_to_world, W, H; the offscreen renderer's
child process takes it as is): `perspective_view(cam)` looks through a camera with a wider
field of view; `top_view(lo, hi, up)` looks straight down on a box of the world from above.

Two renderers: `raycast` (the default) casts the view's rays with
open3d.t.geometry.RaycastingScene, interpolates the hit triangle's vertex colours and
shades them by its normal, with no graphics stack; `open3d` is Open3D's offscreen renderer
(Filament), run in a child process (`python -m reports.render`) with a time limit, so that
a graphics driver that aborts or stalls takes the child down, not the run, and the
raycaster draws instead (the report says so).

Why raycasting is the default (open3d 0.20, llvmpipe, two busy cores): Filament took about
20 s for one 320x240 picture of a room seen from outside and did not finish within 100 s
with the camera inside the room, where the preview cameras are; raycasting a 520 x 390
picture takes well under a second. After one failure the offscreen renderer is not tried
again in the same process (each try would wait out its time limit).
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

WIDTH = 520  # picture width in pixels (a figure shows it 1:1: legible, at least 480 px)
FOV_SCALE = 0.6  # focal length factor of a perspective view: wider than the camera's own
RENDER_TIMEOUT_S = 60  # the offscreen renderer's time limit before the fallback draws
RENDERERS = ("raycast", "open3d")
NEAR_M, FAR_M = 0.05, 100.0  # clipping planes of the offscreen renderer (metres)
LIGHT_DIR = np.array([0.3, -1.0, 0.2])  # camera-ish light of perspective views
AMBIENT, DIFFUSE = 0.45, 0.55  # shade = AMBIENT + DIFFUSE * |n . light| (colours stay readable)
GREY = 205  # colour of a mesh without vertex colours
BACKGROUND = 255
TOP_MARGIN_M = 0.1  # room around the box of a top view (metres)
TOP_DISTANCE = 1.6  # a top view's eye is this many half-widths of the box above its top


# ------------------------------------------------------------------ views
def perspective_view(cam: dict, width: int = WIDTH) -> dict:
    """The view through preview camera `cam` (K at resolution hw, cam_to_world), scaled to
    `width` pixels, focal length times FOV_SCALE."""
    K = np.asarray(cam["K"], dtype=np.float64)
    h, w = cam["hw"]
    s = width / w
    W, H = int(width), max(1, int(round(h * s)))
    K2 = K.copy()
    K2[0, 0] *= s * FOV_SCALE
    K2[1, 1] *= s * FOV_SCALE
    K2[0, 2] = (W - 1) / 2
    K2[1, 2] = (H - 1) / 2
    return {"kind": "perspective", "K": K2.tolist(), "cam_to_world": np.asarray(cam["cam_to_world"], float).tolist(),
            "W": W, "H": H}


def up_axis(cams: list[dict]) -> tuple[int, float]:
    """(world axis, sign) nearest to 'up' as the cameras hold it (minus their mean y axis,
    OpenCV cameras look with y down)."""
    up = -np.mean([np.asarray(c["cam_to_world"], float)[:3, 1] for c in cams], axis=0)
    a = int(np.argmax(np.abs(up)))
    return a, float(np.sign(up[a]) or 1.0)


def top_view(lo, hi, up: tuple[int, float], width: int = WIDTH) -> dict:
    """A perspective view straight down (against `up` = (axis, sign)) on the world box
    lo..hi, from above its centre and far enough that the box's top rim fills the picture:
    the floor and furniture in the middle, the inner face of every wall around them (the
    way papers show a room). Image right is the next world axis after `up`, image up the
    one after that."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    a, s = up
    b, c = (a + 1) % 3, (a + 2) % 3
    half = (hi - lo) / 2 + TOP_MARGIN_M
    W = int(width)
    H = max(1, int(round(W * half[c] / half[b])))
    top = hi[a] if s > 0 else lo[a]  # the box's top along up
    distance = TOP_DISTANCE * max(half[b], half[c])  # eye above the top rim
    f = min((W / 2) * distance / half[b], (H / 2) * distance / half[c])
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    c2w = np.eye(4)
    c2w[:3, 0] = s * np.eye(3)[b]  # x right
    c2w[:3, 1] = -np.eye(3)[c]  # y down: image up is +c
    c2w[:3, 2] = -s * np.eye(3)[a]  # looking down
    c2w[:3, 3] = (lo + hi) / 2
    c2w[a, 3] = top + s * distance
    return {"kind": "perspective", "K": K.tolist(), "cam_to_world": c2w.tolist(), "W": W, "H": H}


def view_rays(view: dict) -> np.ndarray:
    """H x W x 6 float32 rays (origin, direction) of a view, for RaycastingScene."""
    W, H = view["W"], view["H"]
    K = np.asarray(view["K"], float)
    c2w = np.asarray(view["cam_to_world"], float)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    d = d_cam @ c2w[:3, :3].T
    o = np.broadcast_to(c2w[:3, 3], d.shape)
    return np.concatenate([o, d], -1).astype(np.float32)


def _light(view: dict) -> np.ndarray:
    """World direction of the light: fixed to the camera, from above its right shoulder."""
    light = np.asarray(view["cam_to_world"], float)[:3, :3] @ LIGHT_DIR
    return light / np.linalg.norm(light)


# ------------------------------------------------------------------ raycasting
def _vertex_colors(mesh) -> np.ndarray | None:
    """N x 3 float colours of a trimesh mesh's vertices (0..255), or None when it has none."""
    vis = getattr(mesh, "visual", None)
    if vis is None or getattr(vis, "kind", None) != "vertex":
        return None
    return np.asarray(vis.vertex_colors, np.float64)[:, :3]


def raycast_picture(mesh, view: dict, rays: np.ndarray | None = None) -> np.ndarray:
    """H x W x 3 uint8 picture of a trimesh mesh: its vertex colours (grey without them),
    interpolated over each hit triangle and Lambert-shaded; white background. rays: the
    view's view_rays, when the caller has them already."""
    import open3d as o3d
    import open3d.core as o3c

    img = np.full((view["H"], view["W"], 3), BACKGROUND, np.uint8)
    if len(mesh.faces) == 0:
        return img
    faces = np.asarray(mesh.faces, np.int64)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3c.Tensor(np.asarray(mesh.vertices, np.float32)), o3c.Tensor(faces.astype(np.uint32)))
    ans = scene.cast_rays(o3c.Tensor(view_rays(view) if rays is None else rays))
    hit = np.isfinite(ans["t_hit"].numpy())
    if not hit.any():
        return img
    prim = ans["primitive_ids"].numpy()[hit].astype(np.int64)
    n = ans["primitive_normals"].numpy()[hit]
    shade = AMBIENT + DIFFUSE * np.abs(n @ _light(view))
    colors = _vertex_colors(mesh)
    if colors is None:
        rgb = np.full((len(prim), 3), float(GREY))
    else:
        uv = ans["primitive_uvs"].numpy()[hit]
        tri = colors[faces[prim]]  # (n, 3 corners, rgb)
        w = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], -1)
        rgb = np.einsum("nk,nkc->nc", w, tri)
    img[hit] = np.clip(rgb * shade[:, None], 0, 255).astype(np.uint8)
    return img


# ------------------------------------------------------------------ Open3D's offscreen renderer
def _filament_child(mesh_paths: list[str], view: dict, out_npz: str) -> None:
    """Runs in the child process: render every mesh with OffscreenRenderer into out_npz."""
    import open3d as o3d

    W, H = view["W"], view["H"]
    rendering = o3d.visualization.rendering
    r = rendering.OffscreenRenderer(W, H)
    r.scene.set_background([1.0, 1.0, 1.0, 1.0])
    r.scene.set_lighting(rendering.Open3DScene.LightingProfile.NO_SHADOWS, -_light(view))
    images = []
    for p in mesh_paths:
        m = o3d.io.read_triangle_mesh(p)
        m.compute_vertex_normals()
        mat = rendering.MaterialRecord()
        mat.shader = "defaultLit"
        if not m.has_vertex_colors():
            mat.base_color = [GREY / 255] * 3 + [1.0]
        r.scene.clear_geometry()
        r.scene.add_geometry("mesh", m, mat)
        # explicit near/far planes: setup_camera derives them from the geometry's bounds and
        # hangs in 0.20 when the camera sits inside them, as it does in a room
        K = np.asarray(view["K"])
        c2w = np.asarray(view["cam_to_world"])
        fov_y = float(np.degrees(2 * np.arctan(H / 2 / K[1, 1])))
        r.scene.camera.set_projection(fov_y, W / H, NEAR_M, FAR_M, rendering.Camera.FovType.Vertical)
        eye = c2w[:3, 3]
        r.scene.camera.look_at(eye + c2w[:3, 2], eye, -c2w[:3, 1])
        images.append(np.asarray(r.render_to_image())[..., :3].copy())
    np.savez(out_npz, *images)


def _filament(meshes: list, view: dict) -> tuple[list[np.ndarray] | None, str]:
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, m in enumerate(meshes):
            paths.append(str(Path(tmp) / f"m{i}.ply"))
            Path(paths[-1]).write_bytes(m.export(file_type="ply"))
        spec = Path(tmp) / "spec.json"
        out = Path(tmp) / "images.npz"
        spec.write_text(json.dumps({"meshes": paths, "view": view}))
        try:
            proc = subprocess.run([sys.executable, "-m", "reports.render", str(spec), str(out)],
                                  capture_output=True, text=True, timeout=RENDER_TIMEOUT_S)
            if proc.returncode == 0 and out.exists():
                with np.load(out) as z:
                    return [z[f"arr_{i}"] for i in range(len(meshes))], ""
            return None, (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
        except (subprocess.TimeoutExpired, OSError) as e:
            return None, str(e)


_FILAMENT_FAILED: dict = {}  # why the offscreen renderer failed in this process, once it has


def render_pictures(meshes: list, view: dict, renderer: str = "raycast") -> tuple[list[np.ndarray], str]:
    """Pictures (H x W x 3 uint8) of trimesh meshes from one view, and the name of the
    renderer that drew them. renderer: 'raycast' or 'open3d' (raycasting when it fails)."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    if renderer == "open3d" and meshes:
        why = _FILAMENT_FAILED.get("why")
        if why is None:
            images, why = _filament(meshes, view)
            if images is not None:
                return images, "Open3D OffscreenRenderer"
            _FILAMENT_FAILED["why"] = why  # the next views of this process go straight to the fallback
        rays = view_rays(view)
        return ([raycast_picture(m, view, rays) for m in meshes],
                f"fallback: shaded raycasting, the offscreen renderer failed ({why[:200]})")
    rays = view_rays(view)
    return [raycast_picture(m, view, rays) for m in meshes], "shaded raycasting (Open3D RaycastingScene)"


def render_meshes(mesh_paths: list[Path], cam: dict, renderer: str = "raycast") -> tuple[list[np.ndarray], str]:
    """Pictures of the meshes stored at `mesh_paths` seen from preview camera `cam` (a dict
    with K, cam_to_world, hw), and the renderer that drew them."""
    from store.files import read_mesh

    return render_pictures([read_mesh(p) for p in mesh_paths], perspective_view(cam), renderer)


if __name__ == "__main__":
    spec = json.loads(Path(sys.argv[1]).read_text())
    _filament_child(spec["meshes"], spec["view"], sys.argv[2])
