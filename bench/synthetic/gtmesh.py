"""The GT mesh a scan of a synthetic room would give: densely tessellated, and only the
surfaces that the cameras observe within the fusion range.

The Atlas protocol scores mesh vertices, so the GT must be tessellated finely (edges of a
few cm) and must not hold faces no camera saw (a scanned mesh has no hidden faces): then
the oracle's F-score measures the pipeline, not the generator. Tessellation comes first,
then visibility: every face of the fine mesh that a camera ray hits at depth <= depth_max
(z-depth, as the fusion's depth_max) is kept, the rest are dropped.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np
import trimesh

from geometry.render import MeshRenderer


def tessellate(mesh: trimesh.Trimesh, max_edge_m: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Subdivide until every edge is <= max_edge_m. Returns the fine mesh and, per fine
    face, the index of the coarse face it came from."""
    v, f, index = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=max_edge_m, max_iter=32, return_index=True
    )
    fine = trimesh.Trimesh(v, f, process=False)
    return fine, np.asarray(index)


def observed_faces(
    mesh: trimesh.Trimesh, cameras: Iterable[tuple[np.ndarray, np.ndarray]], hw: tuple[int, int], depth_max: float
) -> np.ndarray:
    """Boolean (F,) mask of the faces hit by a ray of any camera (K 3x3, cam_to_world)
    cast on an hw=(H, W) grid, at z-depth <= depth_max."""
    renderer = MeshRenderer(mesh)
    seen = np.zeros(len(mesh.faces), bool)
    for K, cam_to_world in cameras:
        hit = renderer.cast(K, cam_to_world, hw)
        ids = hit["primitive_ids"]
        ok = (ids >= 0) & (hit["t_hit"] <= depth_max)
        seen[ids[ok]] = True
    return seen


def keep_faces(mesh: trimesh.Trimesh, keep: np.ndarray) -> trimesh.Trimesh:
    """The faces of `mesh` where keep (F,) is True, unused vertices dropped."""
    out = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
    out.remove_unreferenced_vertices()
    out.merge_vertices()
    return out
