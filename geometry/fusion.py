"""TSDF fusion as every part of the project does it: depth maps -> dense TSDF over bounds
-> weight filter -> marching cubes, under one `FusionConfig`.

Its users: gt-tsdf (GT depth), planesweep-tsdf (stereo depth), vf-stage1-tsdf (stage-1
masked depth), GT preparation (bench.gt, several voxel sizes over common bounds), the
atlas protocol's trim and the mesh-only L1 (depth rendered from a mesh, on a given grid).
Each declares its own FusionConfig values; the steps are written once, here. The GT and
the oracle share one declaration, `reference_fusion`: the oracle meshes what the GT is.

Frames are (depth_m H x W float32 metres, 0 = invalid; K 3 x 3 at H x W; cam_to_world 4 x 4).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import trimesh

from geometry.tsdf import TSDFIntegrator, bounds_from_depths, filter_weight, tsdf_to_mesh
from geometry.types import TSDFVolume

Frame = tuple  # (depth_m, K, cam_to_world)


@dataclass
class FusionConfig:
    """One TSDF fusion. The defaults are Atlas's GT fusion at VolumeFusion's 4 cm; each user
    states what it changes."""

    voxel_size: float = 0.04  # m; paper: 4 cm volumes, Sec. 4.1 (Atlas's GT TSDF)
    trunc_voxels: float = 3.0  # truncation in voxels (Atlas's GT TSDF)
    depth_max: float = 3.0  # m; depth beyond it is not integrated (Atlas fuses its GT to 3 m)
    bounds_quantile: float = 0.005  # bounds from the 0.5 / 99.5 % quantiles of the depth points (Atlas)
    bounds_margin: float = 0.1  # m around those quantiles
    min_weight: float = 0.0  # voxels integrated fewer times count as unobserved; 0 = keep all
    mesh_extend: int = 0  # geometry.tsdf.tsdf_to_mesh(extend=): rims continued by this many voxels

    def __post_init__(self):
        if not self.voxel_size > 0 or not self.trunc_voxels > 0 or not self.depth_max > 0:
            raise ValueError(f"voxel_size, trunc_voxels and depth_max must be > 0, got "
                             f"{self.voxel_size}, {self.trunc_voxels}, {self.depth_max}")
        if not 0.0 <= self.bounds_quantile < 0.5 or self.bounds_margin < 0 or self.min_weight < 0 or self.mesh_extend < 0:
            raise ValueError("bounds_quantile must be in [0, 0.5); bounds_margin, min_weight and mesh_extend >= 0")


def reference_fusion() -> FusionConfig:
    """The fusion of exact (GT) depth, declared once for GT preparation (bench.gt) and the
    oracle (methods.gt_tsdf), so that the oracle fuses and meshes the GT's very volume.

    Atlas's GT fusion (FusionConfig's defaults: 4 cm, 3-voxel truncation, depth beyond 3 m
    ignored, the training targets too; bounds from the 0.5 / 99.5 % quantiles of the depth
    points) with a 0.25 m margin around those quantiles: it holds the 4 cm truncation band
    (0.12 m) behind the outermost surfaces twice over, and the 0.5 % of points clipped by
    the quantiles. Every voxel is kept (no weight filter). Rims are continued by one voxel
    when meshing (ours): the depth is exact, so no holes at frustum edges; without it every
    surface stopped one cell before its observed end and the oracle's precision on the
    7-Scenes sample was .922 (.983 with it)."""
    return FusionConfig(bounds_margin=0.25, mesh_extend=1)


def fusion_bounds(frames: Iterable[Frame], cfg: FusionConfig) -> np.ndarray:
    """2 x 3 world box of the depth points (cfg's quantiles, depth limit and margin)."""
    return bounds_from_depths(frames, cfg.depth_max, quantile=cfg.bounds_quantile, margin=cfg.bounds_margin)


def fusion_integrator(bounds: np.ndarray, cfg: FusionConfig, device: str = "cpu") -> TSDFIntegrator:
    """An integrator over `bounds` (2 x 3) for a caller that streams its frames itself."""
    return TSDFIntegrator(bounds, cfg.voxel_size, cfg.trunc_voxels, cfg.depth_max, device)


def integrated_volume(integrator: TSDFIntegrator, cfg: FusionConfig) -> TSDFVolume:
    """What `integrator` fused, weight-filtered at cfg.min_weight: the volume every fusion here returns."""
    return filter_weight(integrator.volume(), cfg.min_weight)


def fuse_tsdfs(frames: Iterable[Frame], cfg: FusionConfig, bounds: np.ndarray, voxel_sizes: Sequence[float] = (),
               device: str = "cpu") -> dict[float, TSDFVolume]:
    """One pass over `frames` into a grid per voxel size (default cfg.voxel_size) over
    common `bounds`, each weight-filtered at cfg.min_weight. Keyed by voxel size."""
    sizes = [float(v) for v in voxel_sizes] or [float(cfg.voxel_size)]
    integrators = {v: fusion_integrator(bounds, dataclasses.replace(cfg, voxel_size=v), device) for v in sizes}
    for depth_m, K, cam_to_world in frames:
        for integrator in integrators.values():
            integrator.integrate(depth_m, K, cam_to_world)
    return {v: integrated_volume(integrator, cfg) for v, integrator in integrators.items()}


def fuse_tsdf(frames: Iterable[Frame], cfg: FusionConfig, bounds: np.ndarray | None = None,
              device: str = "cpu") -> TSDFVolume:
    """The weight-filtered TSDF of `frames` at cfg.voxel_size; bounds from the depth points
    (fusion_bounds) unless given."""
    if bounds is None:  # the frames are read twice: bounds, then fusion
        frames = list(frames)
        bounds = fusion_bounds(frames, cfg)
    return fuse_tsdfs(frames, cfg, bounds, device=device)[float(cfg.voxel_size)]


def fuse_to_mesh(frames: Iterable[Frame], cfg: FusionConfig, bounds: np.ndarray | None = None,
                 device: str = "cpu") -> tuple[TSDFVolume, trimesh.Trimesh]:
    """fuse_tsdf, then marching cubes with cfg.mesh_extend: (volume, mesh)."""
    volume = fuse_tsdf(frames, cfg, bounds, device)
    return volume, tsdf_to_mesh(volume, extend=cfg.mesh_extend)
