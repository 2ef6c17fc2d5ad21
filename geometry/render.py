"""Depth rendering of meshes by raycasting (open3d.t.geometry.RaycastingScene)."""
from __future__ import annotations

import numpy as np
import trimesh

from geometry.camera import invert_pose, open3d_intrinsics
from geometry.mesh import is_empty_mesh
from geometry.tsdf import _o3d


class MeshRenderer:
    """Renders z-depth of one mesh at any camera; build once, render many times."""

    def __init__(self, mesh: trimesh.Trimesh):
        o3d, o3c = _o3d()
        self.empty = is_empty_mesh(mesh)
        self.scene = o3d.t.geometry.RaycastingScene()
        if not self.empty:
            self.scene.add_triangles(
                o3c.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                o3c.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
            )

    def cast(self, K: np.ndarray, cam_to_world: np.ndarray, hw: tuple[int, int]) -> dict:
        """Raw hits: 't_hit' (H x W, z-depth, inf on a miss), 'primitive_ids' (H x W,
        -1 on a miss), 'normals' (H x W x 3, world frame)."""
        o3d, o3c = _o3d()
        h, w = hw
        if self.empty:
            return {
                "t_hit": np.full((h, w), np.inf, np.float32),
                "primitive_ids": np.full((h, w), -1, np.int64),
                "normals": np.zeros((h, w, 3), np.float32),
            }
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3c.Tensor(open3d_intrinsics(K)), o3c.Tensor(invert_pose(cam_to_world)), w, h
        )
        ans = self.scene.cast_rays(rays)
        ids = ans["primitive_ids"].numpy().astype(np.int64)
        ids[ids == np.iinfo(np.uint32).max] = -1
        return {
            "t_hit": ans["t_hit"].numpy(),
            "primitive_ids": ids,
            "normals": ans["primitive_normals"].numpy(),
        }

    def depth(self, K: np.ndarray, cam_to_world: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        """H x W float32 z-depth in metres, 0 where no surface is hit.

        Rays of create_rays_pinhole have camera z = 1, so t_hit is z-depth."""
        t = self.cast(K, cam_to_world, hw)["t_hit"]
        return np.where(np.isfinite(t), t, 0).astype(np.float32)


class PointRenderer:
    """z-depth of a point cloud at any camera: every point splatted into the pixel it
    projects to, the nearest kept (a z-buffer; pixel centres at integers as in
    geometry.camera). Holes stay 0: a point is one pixel."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.empty = len(self.points) == 0

    def depth(self, K: np.ndarray, cam_to_world: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        h, w = hw
        out = np.full(h * w, np.inf)
        if not self.empty:
            world_to_cam = invert_pose(cam_to_world)
            p = self.points @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
            z = p[:, 2]
            front = z > 1e-6
            uvw = p[front] @ np.asarray(K, dtype=np.float64).T
            u = np.rint(uvw[:, 0] / uvw[:, 2]).astype(np.int64)
            v = np.rint(uvw[:, 1] / uvw[:, 2]).astype(np.int64)
            inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            np.minimum.at(out, v[inside] * w + u[inside], z[front][inside])
        return np.where(np.isfinite(out), out, 0).reshape(h, w).astype(np.float32)


def surface_renderer(surface):
    """A renderer with `.depth(K, cam_to_world, hw)` for a mesh or a point cloud
    (geometry.mesh.is_point_cloud)."""
    from geometry.mesh import is_point_cloud

    return PointRenderer(surface.vertices) if is_point_cloud(surface) else MeshRenderer(surface)


def render_depth(mesh: trimesh.Trimesh, K: np.ndarray, cam_to_world: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """One-off depth rendering; use MeshRenderer for many cameras."""
    return MeshRenderer(mesh).depth(K, cam_to_world, hw)


def distance_to_mesh(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (N,) of points to the nearest point of a mesh's surface."""
    o3d, o3c = _o3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3c.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3c.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    return scene.compute_distance(o3c.Tensor(np.asarray(points, dtype=np.float32))).numpy().astype(np.float64)
