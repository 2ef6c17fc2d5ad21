"""`planesweep-tsdf`: classical plane-sweep stereo (ZNCC) fused by TSDF integration.

Per reference frame a plane sweep over the stage-1 hypotheses (methods.stereo), the
depth maps fused into a 4 cm TSDF with a 3-voxel truncation (geometry.tsdf), and marching
cubes. The depth maps it returns for the 2D metrics are the filtered stereo depth maps
themselves (`depth_output: stereo`, the default: like vf-stage1-tsdf's masked depths and
COLMAP's fused maps, and the harness scores the depth rendered from the mesh for every
method anyway, as `mesh_*`), or depth rendered from the fused mesh (`depth_output: mesh`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.mesh import is_empty_mesh
from geometry.render import MeshRenderer
from geometry.tsdf import filter_weight, fuse_depth_maps, tsdf_to_mesh
from geometry.types import Scene, TSDFVolume
from methods.base import DepthPrediction, Method, Reconstruction
from methods.stereo.multiview import scene_depth_maps
from methods.stereo.plane_sweep import StereoConfig

@dataclass
class PlaneSweepTSDFConfig:
    stereo: StereoConfig = field(default_factory=StereoConfig)
    reference_stride: int = 1  # sweep every n-th frame (all frames stay usable as neighbours)
    voxel_size: float = 0.04  # 4 cm, as VolumeFusion's volumes, Sec. 4.1
    trunc_voxels: float = 3.0  # truncation of 3 voxels (Atlas's GT TSDF)
    depth_max: float = 5.0  # m; stereo depth beyond this is not integrated
    min_weight: float = 1.5  # voxels integrated fewer times count as unobserved (drops one-view floaters)
    depth_output: str = "stereo"  # stereo | mesh: what feeds the 2D metrics

    def __post_init__(self):
        if self.depth_output not in ("mesh", "stereo"):
            raise ValueError(f"depth_output must be 'mesh' or 'stereo', got {self.depth_output!r}")


def fuse_stereo_depths(
    depths: dict[int, np.ndarray], K: np.ndarray, poses: np.ndarray, cfg: PlaneSweepTSDFConfig, device: str
) -> tuple[TSDFVolume | None, object | None, str | None]:
    """TSDF of plane-sweep depth maps and its mesh; (None, None, reason) without depth."""
    frames = [(d, K, poses[i]) for i, d in depths.items() if (d > 0).any()]
    if not frames:
        return None, None, "plane sweep found no reliable depth in any frame"
    volume = fuse_depth_maps(frames, cfg.voxel_size, cfg.trunc_voxels, cfg.depth_max, device=device)
    volume = filter_weight(volume, cfg.min_weight)
    mesh = tsdf_to_mesh(volume)
    if is_empty_mesh(mesh):
        return volume, None, "TSDF of the stereo depth has no surface"
    return volume, mesh, None


class PlaneSweepTSDF(Method):
    name = "planesweep-tsdf"
    description = "classical plane-sweep stereo (ZNCC, stage-1 planes) + 4 cm TSDF fusion; CPU or CUDA"
    takes_checkpoint = False
    config_cls = PlaneSweepTSDFConfig

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: PlaneSweepTSDFConfig = self.config
        refs = list(range(0, len(scene), max(cfg.reference_stride, 1)))
        depths, K, info = scene_depth_maps(scene, cfg.stereo, self.device, refs, progress)
        volume, mesh, reason = fuse_stereo_depths(depths, K, scene.poses, cfg, self.device)
        if reason:
            info["reason"] = reason
        out = {}
        hw = (cfg.stereo.height, cfg.stereo.width)
        if cfg.depth_output == "mesh":
            if mesh is not None:
                renderer = MeshRenderer(mesh)
                for i, fid in enumerate(scene.frame_ids):
                    out[fid] = DepthPrediction(renderer.depth(K, scene.poses[i], hw), K)
        else:  # stereo
            # a frame with no reliable pixel is left out (the harness scores it as empty)
            out = {scene.frame_ids[i]: DepthPrediction(d, K) for i, d in depths.items() if (d > 0).any()}
        info["depth_output"] = cfg.depth_output
        return Reconstruction(mesh=mesh, depths=out, tsdf=volume, info=info)
