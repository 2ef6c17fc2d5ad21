"""Alignment of a reconstruction that lives in its own frame and scale (feed-forward models
such as DUSt3R, VGGT, MASt3R predict up to scale) to the GT frame, before it is scored.

- `umeyama(src, dst)`: the least-squares similarity (s, R, t) with dst ~ s R src + t
  (Umeyama 1991), from corresponding points: the predicted camera centres to the GT ones.
- `fit_to_surface(points, gt_points)`: a similarity without correspondences: centroids and
  spreads matched first, then ICP with scaling (Open3D's point-to-point estimation with
  `with_scaling=True`) at shrinking correspondence distances.
- `refine_icp(points, gt_points, max_distance)`: a rigid ICP within `max_distance` (m).

Each returns a 4 x 4 matrix T (a similarity: T[:3, :3] = s R) and the fit's residual
(m, RMS over the correspondences it used).
"""
from __future__ import annotations

import numpy as np

SURFACE_DISTANCES = (1.0, 0.3, 0.1)  # m: the scaled ICP's correspondence distances, coarse to fine (ours)
ICP_DISTANCE = 0.1  # m: the optional rigid ICP's correspondence distance (ours; twice the 5 cm threshold)


def similarity(s: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = s * np.asarray(R, dtype=np.float64)
    T[:3, 3] = t
    return T


def scale_of(T: np.ndarray) -> float:
    """The scale of a similarity: the cube root of its linear part's determinant."""
    return float(np.cbrt(np.linalg.det(np.asarray(T)[:3, :3])))


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[np.ndarray, float]:
    """(T 4x4, RMS residual m): the similarity that maps the N x 3 points `src` onto their
    counterparts `dst` in the least-squares sense (Umeyama's closed form). N >= 3 points
    not all on one line."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise ValueError(f"umeyama: need two N x 3 arrays of N >= 3 corresponding points, got {src.shape}, {dst.shape}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs ** 2).sum() / len(src))
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    if np.linalg.matrix_rank(cov) < 2 or var_s <= 0:
        raise ValueError("umeyama: the points are degenerate (all on one line or one point)")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    T = similarity(s, R, mu_d - s * R @ mu_s)
    return T, float(np.sqrt(np.mean(np.sum((apply(T, src) - dst) ** 2, axis=1))))


def _cloud(points):
    import open3d as o3d

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
    return pc


def _icp(points, gt_points, init: np.ndarray, max_distance: float, with_scaling: bool):
    import open3d as o3d

    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        _cloud(points), _cloud(gt_points), max_distance, init,
        reg.TransformationEstimationPointToPoint(with_scaling=with_scaling),
        reg.ICPConvergenceCriteria(max_iteration=60))
    return np.asarray(result.transformation), float(result.inlier_rmse), float(result.fitness)


def fit_to_surface(points: np.ndarray, gt_points: np.ndarray,
                   distances=SURFACE_DISTANCES) -> tuple[np.ndarray, float]:
    """(T, residual): a similarity taking `points` (N x 3, any frame and scale) onto the GT
    points, without correspondences: centroids and RMS spreads matched (no rotation), then
    scaled ICP at each of `distances` (m). Converges from rotations of some degrees, not
    from an arbitrary one: give camera poses for that."""
    p, g = np.asarray(points, dtype=np.float64), np.asarray(gt_points, dtype=np.float64)
    if len(p) < 3 or len(g) < 3:
        raise ValueError(f"fit_to_surface: too few points ({len(p)} predicted, {len(g)} GT)")
    spread = lambda x: np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1)))  # noqa: E731
    s = float(spread(g) / spread(p))
    T = similarity(s, np.eye(3), g.mean(0) - s * p.mean(0))
    rmse = float("nan")
    for d in distances:
        T, rmse, _ = _icp(p, g, T, d, with_scaling=True)
    return T, rmse


def refine_icp(points: np.ndarray, gt_points: np.ndarray, init: np.ndarray,
               max_distance: float = ICP_DISTANCE) -> tuple[np.ndarray, float]:
    """(T, residual): `init` (a similarity) refined by rigid point-to-point ICP within
    `max_distance` m; its scale is kept."""
    T, rmse, _ = _icp(points, gt_points, np.asarray(init, dtype=np.float64), max_distance, with_scaling=False)
    return T, rmse
