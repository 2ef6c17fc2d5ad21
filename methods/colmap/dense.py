"""The dense stages of the colmap method (methods.colmap): depth and normal maps into COLMAP's
workspace (COLMAP's PatchMatch on CUDA builds, else this package's plane sweep written in
COLMAP's .bin format), Atlas's 5 m rule, then COLMAP's `stereo_fusion` and
`poisson_meshing`. Every function takes the workspace and a ColmapConfig; the pycolmap
calls run wherever the caller runs them (methods.colmap.method: in a child process; the
`*_stage` functions are those calls as they run there: module-level, plain arguments).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from geometry.mesh import is_empty_mesh
from geometry.types import Scene
from methods.colmap.config import ColmapConfig
from methods.colmap.io import Workspace, import_pycolmap, read_dense_map, write_dense_map
from methods.colmap.isolate import stage
from methods.stereo.multiview import scene_depth_maps
from methods.stereo.zncc import depth_normals


def window_normals(depth_m: np.ndarray, K: np.ndarray, window: int) -> np.ndarray:
    """Camera-frame unit normals (H x W x 3, zero where depth is 0) of a depth map (H x W),
    from its mean over window x window valid pixels (where at least half are valid).

    COLMAP's fusion compares normals across views (max_normal_error). PatchMatch's normals
    are fitted over its window; central differences of a plane-sweep depth 1 pixel apart
    scatter by tens of degrees, so at COLMAP's 10 degrees fusion kept about 1 % of the
    valid pixels (2 488 points from 20 depth maps). Averaging over the stereo's own ZNCC
    window gives normals of that window's plane, as PatchMatch's are."""
    import torch.nn.functional as F

    d = torch.from_numpy(np.ascontiguousarray(depth_m, np.float32))[None, None].double()
    valid = (d > 0).double()
    r = max(int(window), 1) // 2
    size = 2 * r + 1
    total = F.avg_pool2d(d, size, 1, r, count_include_pad=False)
    count = F.avg_pool2d(valid, size, 1, r, count_include_pad=False)
    smooth = torch.where(count >= 0.5, total / count.clamp(min=1e-9), torch.zeros_like(total))[0, 0]
    normals = depth_normals(smooth.float(), torch.from_numpy(np.asarray(K, np.float64))).numpy()
    normals[np.asarray(depth_m) <= 0] = 0
    return normals


def planesweep_into_workspace(scene: Scene, ws: Workspace, names, cfg: ColmapConfig, device: str,
                              progress: bool = False) -> dict:
    """Plane-sweep depth maps and their normals (window_normals) written as COLMAP's
    geometric maps."""
    depths, K, info = scene_depth_maps(scene, cfg.planesweep, device, progress=progress)
    for i, depth in depths.items():
        normals = window_normals(depth, K, cfg.normal_window)
        write_dense_map(ws.depth_map(names[i]), depth)
        write_dense_map(ws.normal_map(names[i]), normals)
    return info


def patchmatch_into_workspace(pycolmap, ws: Workspace, cfg: ColmapConfig) -> dict:  # pragma: no cover - CUDA only
    """COLMAP's PatchMatch stereo (photometric then geometric maps) on the GPU."""
    options = pycolmap.PatchMatchOptions()
    options.max_image_size = cfg.patch_match_max_image_size
    options.geom_consistency = True
    pycolmap.patch_match_stereo(ws.dense, options=options)
    return {}


def drop_far_depth(ws: Workspace, names, max_depth: float) -> None:
    """Zero every depth beyond max_depth in the geometric maps (Atlas's 5 m rule)."""
    if max_depth <= 0:
        return
    for name in names:
        path = ws.depth_map(name)
        if path.exists():
            d = read_dense_map(path)
            if (d > max_depth).any():
                write_dense_map(path, np.where(d > max_depth, 0, d))


def fuse(pycolmap, ws: Workspace, cfg: ColmapConfig) -> int:
    """COLMAP's stereo_fusion of the workspace's geometric depth / normal maps into
    dense/fused.ply. Returns the number of fused points."""
    fusion = pycolmap.StereoFusionOptions()
    fusion.min_num_pixels = cfg.fusion_min_num_pixels
    fusion.max_reproj_error = cfg.fusion_max_reproj_error
    fusion.max_depth_error = cfg.fusion_max_depth_error
    fusion.max_normal_error = cfg.fusion_max_normal_error
    stage("stereo_fusion")
    fused = pycolmap.stereo_fusion(ws.fused, ws.dense, input_type="geometric", options=fusion, output_type="ply")
    return int(fused.num_points3D())


def poisson(pycolmap, ws: Workspace, cfg: ColmapConfig) -> None:
    """poisson_meshing of dense/fused.ply into dense/meshed-poisson.ply."""
    options = pycolmap.PoissonMeshingOptions()
    options.depth = cfg.poisson_depth
    options.trim = cfg.poisson_trim
    stage("poisson_meshing")
    pycolmap.poisson_meshing(ws.fused, ws.meshed, options)


def load_mesh(ws: Workspace):
    """The Poisson mesh as a trimesh.Trimesh, or None when there is no surface."""
    import trimesh

    if not ws.meshed.exists():
        return None
    mesh = trimesh.load(ws.meshed, process=False, force="mesh")
    if is_empty_mesh(mesh):
        return None
    return trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces), process=False)


def patchmatch_stage(root: str, cfg: ColmapConfig) -> dict:  # pragma: no cover - CUDA only
    stage("patch_match_stereo")
    return patchmatch_into_workspace(import_pycolmap(), Workspace(Path(root)), cfg)


def fusion_stage(root: str, cfg: ColmapConfig) -> tuple[int, dict]:
    """stereo_fusion; returns (fused points, {image name: (PINHOLE params, height, width)})
    of the dense model, which the depth maps' K come from."""
    pycolmap = import_pycolmap()
    ws = Workspace(Path(root))
    n = fuse(pycolmap, ws, cfg)
    stage("read dense model")
    dense = pycolmap.Reconstruction(ws.dense / "sparse")
    cameras = {}
    for image in dense.images.values():
        cam = dense.camera(image.camera_id)
        cameras[image.name] = ([float(p) for p in cam.params], int(cam.height), int(cam.width))
    return n, cameras


def poisson_stage(root: str, cfg: ColmapConfig) -> None:
    poisson(import_pycolmap(), Workspace(Path(root)), cfg)
