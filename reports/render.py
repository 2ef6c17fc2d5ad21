"""Pictures of meshes from one camera.

Two renderers: `raycast` (the default) shades the hit normals of
open3d.t.geometry.RaycastingScene and needs no graphics stack; `open3d` is Open3D's
offscreen renderer (Filament), run in a child process (`python -m reports.render`) with a
time limit, so that a graphics driver that aborts or stalls takes the child down, not the
run, and the raycaster draws instead (the report says so).

Why raycasting is the default (open3d 0.20, llvmpipe, two busy cores): Filament took about
20 s for one 320x240 picture of a room seen from outside and did not finish within 100 s
with the camera inside the room, where the preview cameras are; raycasting takes well
under a second.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

WIDTH = 320  # picture width in pixels; the height follows the camera's aspect
FOV_SCALE = 0.6  # focal length factor: a wider view than the camera's own
RENDER_TIMEOUT_S = 60  # the offscreen renderer's time limit before the fallback draws
RENDERERS = ("raycast", "open3d")
NEAR_M, FAR_M = 0.05, 100.0  # clipping planes of the offscreen renderer (metres)
LIGHT_DIR = np.array([0.3, -1.0, 0.2])


def _camera(cam: dict) -> tuple[np.ndarray, np.ndarray, int, int]:
    """K (OpenCV centres) at WIDTH, cam_to_world, width, height of a preview camera."""
    K = np.asarray(cam["K"], dtype=np.float64)
    h, w = cam["hw"]
    s = WIDTH / w
    W, H = WIDTH, max(1, int(round(h * s)))
    K2 = K.copy()
    K2[0, 0] *= s * FOV_SCALE
    K2[1, 1] *= s * FOV_SCALE
    K2[0, 2] = (W - 1) / 2
    K2[1, 2] = (H - 1) / 2
    return K2, np.asarray(cam["cam_to_world"], dtype=np.float64), W, H


def raycast_shaded(mesh_path: Path, cam: dict) -> np.ndarray:
    """H x W x 3 uint8: grey Lambertian shading of the mesh's normals, white background."""
    import open3d as o3d
    import open3d.core as o3c

    from reports.io import read_mesh

    K, cam_to_world, W, H = _camera(cam)
    mesh = read_mesh(mesh_path)
    img = np.full((H, W, 3), 255, np.uint8)
    if len(mesh.faces) == 0:
        return img
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3c.Tensor(np.asarray(mesh.vertices, np.float32)), o3c.Tensor(np.asarray(mesh.faces, np.uint32)))
    Ko = K.copy()
    Ko[:2, 2] += 0.5  # Open3D's pixel centres
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(o3c.Tensor(Ko), o3c.Tensor(np.linalg.inv(cam_to_world)), W, H)
    ans = scene.cast_rays(rays)
    hit = np.isfinite(ans["t_hit"].numpy())
    n = ans["primitive_normals"].numpy()
    light = LIGHT_DIR / np.linalg.norm(LIGHT_DIR)
    shade = 0.25 + 0.7 * np.abs(n @ light)
    grey = np.clip(shade * 230, 0, 255).astype(np.uint8)
    img[hit] = grey[hit][:, None]
    return img


def _filament_child(mesh_paths: list[str], cam: dict, out_npz: str) -> None:
    """Runs in the child process: render every mesh with OffscreenRenderer into out_npz."""
    import open3d as o3d

    K, cam_to_world, W, H = _camera(cam)
    rendering = o3d.visualization.rendering
    r = rendering.OffscreenRenderer(W, H)
    r.scene.set_background([1.0, 1.0, 1.0, 1.0])
    r.scene.set_lighting(rendering.Open3DScene.LightingProfile.NO_SHADOWS, LIGHT_DIR / np.linalg.norm(LIGHT_DIR))
    mat = rendering.MaterialRecord()
    mat.shader = "defaultLit"
    mat.base_color = [0.8, 0.8, 0.8, 1.0]
    images = []
    for p in mesh_paths:
        m = o3d.io.read_triangle_mesh(p)
        m.compute_vertex_normals()
        r.scene.clear_geometry()
        r.scene.add_geometry("mesh", m, mat)
        # explicit near/far planes: setup_camera derives them from the geometry's bounds and
        # hangs in 0.20 when the camera sits inside them, as it does in a room
        fov_y = float(np.degrees(2 * np.arctan(H / 2 / K[1, 1])))
        eye = cam_to_world[:3, 3]
        cam_o3d = r.scene.camera
        cam_o3d.set_projection(fov_y, W / H, NEAR_M, FAR_M, rendering.Camera.FovType.Vertical)
        cam_o3d.look_at(eye + cam_to_world[:3, 2], eye, -cam_to_world[:3, 1])
        images.append(np.asarray(r.render_to_image())[..., :3].copy())
    np.savez(out_npz, *images)


def render_meshes(mesh_paths: list[Path], cam: dict, renderer: str = "raycast") -> tuple[list[np.ndarray], str]:
    """Pictures (H x W x 3 uint8) of each mesh seen from preview camera `cam` (a dict with
    K, cam_to_world, hw), and the name of the renderer that drew them.
    renderer: 'raycast' or 'open3d' (falls back to raycasting when it fails)."""
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    if renderer == "raycast":
        return [raycast_shaded(p, cam) for p in mesh_paths], "shaded raycasting (Open3D RaycastingScene)"
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.json"
        out = Path(tmp) / "images.npz"
        spec.write_text(json.dumps({"meshes": [str(p) for p in mesh_paths], "camera": cam}))
        try:
            proc = subprocess.run([sys.executable, "-m", "reports.render", str(spec), str(out)],
                                  capture_output=True, text=True, timeout=RENDER_TIMEOUT_S)
            if proc.returncode == 0 and out.exists():
                with np.load(out) as z:
                    return [z[f"arr_{i}"] for i in range(len(mesh_paths))], "Open3D OffscreenRenderer"
            why = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
        except (subprocess.TimeoutExpired, OSError) as e:
            why = str(e)
    images = [raycast_shaded(p, cam) for p in mesh_paths]
    return images, f"fallback: shaded raycasting, the offscreen renderer failed ({why[:200]})"


if __name__ == "__main__":
    spec = json.loads(Path(sys.argv[1]).read_text())
    _filament_child(spec["meshes"], spec["camera"], sys.argv[2])
