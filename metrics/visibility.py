"""What the evaluated cameras saw: the two ways protocols drop unseen geometry.

- `trim_by_refusion` (Atlas's "trim"): render the predicted mesh at every camera and
  fuse the rendered depths again; surfaces no camera saw vanish.
- `visible_mask` (the culled protocol): a point is seen if some camera sees it inside
  its image, in front of it, and not hidden behind the GT surface.

Cameras are a sequence of (K 3x3, cam_to_world 4x4, (H, W)) tuples, K at (H, W).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import trimesh

from geometry.camera import invert_pose, project_points
from geometry.fusion import FusionConfig, fusion_integrator, integrated_volume
from geometry.mesh import is_empty_surface
from geometry.render import MeshRenderer, surface_renderer
from geometry.tsdf import tsdf_to_mesh

Camera = tuple  # (K (3, 3), cam_to_world (4, 4), (H, W))


def check_cameras(cameras: Sequence[Camera] | None, who: str) -> list[tuple[np.ndarray, np.ndarray, tuple[int, int]]]:
    """Validated list of (K, cam_to_world, (H, W)); a clear error for anything else."""
    if cameras is None or len(cameras) == 0:
        raise ValueError(f"{who} needs the evaluated cameras: a sequence of (K, cam_to_world, (H, W))")
    out = []
    for i, cam in enumerate(cameras):
        try:
            K, pose, hw = cam
        except (TypeError, ValueError):
            raise ValueError(f"{who}: camera {i} is not a (K, cam_to_world, (H, W)) tuple") from None
        K = np.asarray(K, dtype=np.float64)
        pose = np.asarray(pose, dtype=np.float64)
        if K.shape != (3, 3) or pose.shape != (4, 4):
            raise ValueError(f"{who}: camera {i} has K {K.shape} and cam_to_world {pose.shape}, expected 3x3 and 4x4")
        if not np.all(np.isfinite(pose)):
            raise ValueError(f"{who}: camera {i} has a non-finite pose")
        h, w = (int(x) for x in hw)
        out.append((K, pose, (h, w)))
    return out


class Refusion:
    """`trim_by_refusion` one camera at a time, for a caller that renders the mesh at each
    camera anyway (the evaluation's frame loop): add(depth, K, cam_to_world) the mesh's
    depth rendered at a camera, then mesh() the trimmed mesh. Only the TSDF grid is held."""

    def __init__(self, mesh: trimesh.Trimesh, voxel_size: float, trunc_voxels: float, depth_max: float,
                 margin: float, device: str = "cpu"):
        self.empty = is_empty_surface(mesh)
        self.seen = False
        if self.empty:
            return
        bounds = np.stack([mesh.bounds[0] - margin, mesh.bounds[1] + margin])
        fusion = FusionConfig(voxel_size=voxel_size, trunc_voxels=trunc_voxels, depth_max=depth_max, mesh_extend=1)
        self.fusion, self.integrator = fusion, fusion_integrator(bounds, fusion, device)

    def add(self, depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray) -> None:
        if not self.empty and np.any(depth > 0):
            self.integrator.integrate(depth, K, cam_to_world)
            self.seen = True

    def mesh(self) -> trimesh.Trimesh:
        if self.empty or not self.seen:
            return trimesh.Trimesh()
        return tsdf_to_mesh(integrated_volume(self.integrator, self.fusion), extend=self.fusion.mesh_extend)


def trim_by_refusion(
    mesh: trimesh.Trimesh,
    cameras: Sequence[Camera],
    voxel_size: float,
    trunc_voxels: float,
    depth_max: float,
    margin: float,
    device: str = "cpu",
) -> trimesh.Trimesh:
    """The mesh rendered at every camera, the depths fused at `voxel_size` over the
    mesh's bounds (+ margin) and meshed again at level 0. The rendered depth is exact, so
    the meshing continues rims by one voxel (tsdf_to_mesh extend=1): else each frustum
    edge and each border of the mesh cut the trimmed mesh one cell short again.
    A point cloud (geometry.mesh.is_point_cloud) is rendered by splatting its points
    (geometry.render.PointRenderer) and re-fused the same way."""
    if is_empty_surface(mesh):
        return trimesh.Trimesh()
    cams = check_cameras(cameras, "trim_by_refusion")
    renderer = surface_renderer(mesh)
    refusion = Refusion(mesh, voxel_size, trunc_voxels, depth_max, margin, device)
    for K, pose, hw in cams:
        refusion.add(renderer.depth(K, pose, hw), K, pose)
    return refusion.mesh()


def visible_mask(
    points: np.ndarray,
    cameras: Sequence[Camera],
    gt_mesh: trimesh.Trimesh | None,
    depth_max: float,
    occlusion_margin: float,
) -> np.ndarray:
    """(N,) bool: seen by at least one camera. A camera sees a point if it projects
    inside the image (pixel centres at integers, so u in [-0.5, W - 0.5)), its depth is in
    (0, depth_max], and it lies no more than `occlusion_margin` behind the GT surface
    rendered at that pixel (a pixel where the GT ray misses hides nothing)."""
    points = np.asarray(points, dtype=np.float64)
    seen = np.zeros(len(points), dtype=bool)
    if len(points) == 0:
        return seen
    cams = check_cameras(cameras, "visible_mask")
    renderer = MeshRenderer(gt_mesh) if gt_mesh is not None else None
    for K, pose, (h, w) in cams:
        todo = np.nonzero(~seen)[0]
        if len(todo) == 0:
            break
        uv, z = project_points(points[todo], K, invert_pose(pose))
        with np.errstate(invalid="ignore"):
            u = np.rint(uv[:, 0])
            v = np.rint(uv[:, 1])
            ok = (z > 0) & (z <= depth_max) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        if renderer is not None and np.any(ok):
            gt_depth = renderer.depth(K, pose, (h, w))
            d = gt_depth[v[ok].astype(np.int64), u[ok].astype(np.int64)]
            ok[ok] = (d <= 0) | (z[ok] <= d + occlusion_margin)
        seen[todo[ok]] = True
    return seen
