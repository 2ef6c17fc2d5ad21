"""Point-set primitives of the 3D metrics: nearest-neighbour distances, voxel
down-sampling, uniform surface sampling. Inputs are N x 3 float arrays in metres."""
from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from geometry.mesh import is_empty_mesh


def as_points(name: str, points) -> np.ndarray:
    """N x 3 float64 array (an empty input gives 0 x 3); a clear error otherwise."""
    if points is None:
        return np.zeros((0, 3))
    if isinstance(points, trimesh.Trimesh):
        points = points.vertices
    arr = np.asarray(points, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be an N x 3 array of points in metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds {int((~np.isfinite(arr)).any(axis=1).sum())} non-finite points")
    return arr


def _tree(points: np.ndarray) -> cKDTree:
    # sliding-midpoint tree: builds about twice as fast as the balanced one, queries alike
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _query(tree: cKDTree, queries: np.ndarray, order: np.ndarray, workers: int) -> np.ndarray:
    """Distances of queries to the tree's points, queried in `order` (a spatially
    coherent order: a tree over the queries' own leaf order, 3-4x faster than a random
    order because neighbouring queries walk the same branches) and returned in the
    queries' original order."""
    out = np.empty(len(queries))
    out[order] = tree.query(queries[order], k=1, workers=workers)[0]
    return out


def nearest_distances(queries: np.ndarray, points: np.ndarray, workers: int = -1) -> np.ndarray:
    """Euclidean distance (M,) from each of M query points to its nearest of N points
    (scipy's cKDTree, exact, all cores with workers=-1). inf for every query when N = 0."""
    queries = np.asarray(queries, dtype=np.float64)
    if len(queries) == 0:
        return np.zeros(0)
    if len(points) == 0:
        return np.full(len(queries), np.inf)
    return _query(_tree(np.asarray(points, dtype=np.float64)), queries, _tree(queries).indices, workers)


def mutual_nearest_distances(a: np.ndarray, b: np.ndarray, workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """(a -> b distances (N,), b -> a distances (M,)) for N x 3 and M x 3 non-empty
    point sets; one tree per set serves as index and as query order."""
    ta, tb = _tree(a), _tree(b)
    return _query(tb, a, ta.indices, workers), _query(ta, b, tb.indices, workers)


def voxel_down_sample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Open3D's voxel_down_sample (one point per occupied voxel, the mean of its points),
    as Atlas's eval_mesh does it. voxel_size <= 0 returns the points unchanged."""
    if voxel_size <= 0 or len(points) == 0:
        return np.asarray(points, dtype=np.float64)
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    return np.asarray(pcd.voxel_down_sample(float(voxel_size)).points, dtype=np.float64)


def sample_surface(mesh: trimesh.Trimesh | None, n_points: int, seed: int = 0) -> np.ndarray:
    """n_points points (n_points x 3) uniform in area on a mesh's surface (seeded).
    An empty or missing mesh gives 0 x 3."""
    if is_empty_mesh(mesh) or mesh.area <= 0:
        return np.zeros((0, 3))
    pts, _ = trimesh.sample.sample_surface(mesh, int(n_points), seed=seed)
    return np.asarray(pts, dtype=np.float64)
