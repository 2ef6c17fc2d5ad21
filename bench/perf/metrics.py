"""3D metric speed: point_metrics and the atlas protocol vs Atlas's per-point KD-tree loop.

Atlas's eval_mesh finds nearest neighbours with a Python loop over
open3d.geometry.KDTreeFlann.search_knn_vector_3d, one query at a time. Ours is one
scipy cKDTree query over all cores. This target times both on the same points, checks
that the distances agree to 1e-9 and prints the speed-up. The loop runs on a subsample
of queries (--loop-points, 0 = all) and is extrapolated linearly when sampled.
"""
from __future__ import annotations

import itertools
import time

import numpy as np

from geometry.camera import look_at

TOL = 1e-9  # distances of the two paths must agree to this (m)


def add_arguments(p) -> None:
    p.add_argument("--points", type=float, default=1e6, help="points per set for point_metrics (default 1e6)")
    p.add_argument("--loop-points", type=float, default=2e5,
                   help="queries per direction the Python loop runs on (0 = all; the rest is extrapolated)")
    p.add_argument("--mesh-subdivisions", type=int, default=8,
                   help="icosphere subdivisions of the two meshes (8: 655 362 vertices each)")
    p.add_argument("--seed", type=int, default=0)


def loop_distances(queries: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """Atlas's nn_correspondance: a KDTreeFlann over `points`, one search per query.
    Returns (distances, seconds including the tree build)."""
    import open3d as o3d

    t0 = time.perf_counter()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    tree = o3d.geometry.KDTreeFlann(pcd)
    out = np.empty(len(queries))
    for i, q in enumerate(queries):
        _, _, d2 = tree.search_knn_vector_3d(q, 1)
        out[i] = np.sqrt(d2[0])
    return out, time.perf_counter() - t0


def compare_nn(pred: np.ndarray, gt: np.ndarray, loop_points: int, rng) -> dict:
    """Our nearest-neighbour distances in both directions (pred->gt, gt->pred, as
    point_metrics computes them) vs Atlas's loop on the same queries."""
    from metrics.points import mutual_nearest_distances

    t0 = time.perf_counter()
    fast_pred, fast_gt = mutual_nearest_distances(pred, gt)
    res = {"fast_s": time.perf_counter() - t0, "loop_s": 0.0, "max_diff": 0.0, "sampled": False}
    for queries, points, fast in ((pred, gt, fast_pred), (gt, pred, fast_gt)):
        n = len(queries) if loop_points <= 0 else min(loop_points, len(queries))
        idx = np.sort(rng.choice(len(queries), n, replace=False)) if n < len(queries) else np.arange(len(queries))
        slow, seconds = loop_distances(queries[idx], points)
        res["loop_s"] += seconds * len(queries) / n
        res["sampled"] |= n < len(queries)
        res["max_diff"] = max(res["max_diff"], float(np.max(np.abs(slow - fast[idx]))) if n else 0.0)
    return res


def _report(label: str, res: dict, extra_s: float = 0.0) -> bool:
    fast, slow = res["fast_s"] + extra_s, res["loop_s"] + extra_s
    note = " (loop extrapolated from a subsample)" if res["sampled"] else ""
    ok = res["max_diff"] <= TOL
    print(f"{label}: fast {fast:.2f} s, KD-tree loop {slow:.2f} s{note}, speed-up {slow / fast:.1f}x, "
          f"max |distance difference| {res['max_diff']:.1e} m ({'identical' if ok else 'DIFFERENT'} to {TOL:g})")
    return ok


def main(args) -> int:
    import trimesh

    from metrics.mesh import AtlasProtocol, atlas_points, point_metrics

    rng = np.random.default_rng(args.seed)
    loop_points = int(args.loop_points)
    n = int(args.points)
    # 1. point_metrics on n vs n points: a noisy copy of a room-sized cloud
    gt = rng.uniform([0, 0, 0], [6.0, 5.0, 3.0], (n, 3))
    pred = gt + rng.normal(0, 0.03, (n, 3))
    t0 = time.perf_counter()
    point_metrics(pred, gt)
    total = time.perf_counter() - t0
    print(f"point_metrics on {n:,} vs {n:,} points: {total:.2f} s in all")
    ok = _report("  nearest neighbours, both directions", compare_nn(pred, gt, loop_points, rng))

    # 2. the atlas protocol on two meshes of about 500k vertices
    sphere = trimesh.creation.icosphere(subdivisions=args.mesh_subdivisions, radius=2.0)
    bumpy = sphere.copy()
    bumpy.vertices = bumpy.vertices * (1 + 0.01 * np.sin(5 * bumpy.vertices[:, :1]))
    dirs = np.concatenate([np.eye(3), -np.eye(3), np.array(list(itertools.product([-1, 1], repeat=3))) / np.sqrt(3)])
    K = np.array([[240.0, 0, 159.5], [0, 240.0, 119.5], [0, 0, 1]])
    cameras = [(K, look_at(6.0 * d, np.zeros(3)), (240, 320)) for d in dirs]
    t0 = time.perf_counter()
    p, g = atlas_points(bumpy, sphere, cameras, AtlasProtocol())
    prep = time.perf_counter() - t0
    print(f"atlas protocol on two {len(sphere.vertices):,}-vertex meshes, {len(cameras)} cameras: "
          f"trim + down-sampling {prep:.2f} s -> {len(p):,} vs {len(g):,} points")
    res = compare_nn(p, g, loop_points, rng)
    ok &= _report("  nearest neighbours only", res)
    _report("  whole protocol", res, extra_s=prep)
    return 0 if ok else 1
