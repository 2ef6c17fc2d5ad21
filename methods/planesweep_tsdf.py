"""`planesweep-tsdf`: classical plane-sweep stereo (ZNCC) fused by TSDF integration.

Per reference frame a plane sweep over the stage-1 hypotheses (methods.stereo), the
depth maps fused into a 4 cm TSDF with a 3-voxel truncation (geometry.fusion), and marching
cubes. The depth maps it returns for the 2D metrics are the filtered stereo depth maps
themselves (`depth_output: stereo`, the default: like vf-stage1-tsdf's masked depths and
COLMAP's fused maps, and the harness scores the depth rendered from the mesh for every
method anyway, as `mesh_*`), or depth rendered from the fused mesh (`depth_output: mesh`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.fusion import FusionConfig, fuse_to_mesh
from geometry.mesh import is_empty_mesh
from geometry.render import MeshRenderer
from geometry.types import Scene, TSDFVolume
from methods.base import DepthPrediction, Method, Reconstruction
from methods.stereo.multiview import scene_depth_maps
from methods.stereo.zncc import StereoConfig


def stereo_fusion() -> FusionConfig:
    """4 cm, 3 voxels (as VolumeFusion's volumes, Sec. 4.1, and Atlas's GT); stereo depth to
    5 m; voxels integrated fewer than 1.5 times count as unobserved (drops one-view floaters)."""
    return FusionConfig(depth_max=5.0, min_weight=1.5)


@dataclass
class PlaneSweepTSDFConfig:
    stereo: StereoConfig = field(default_factory=StereoConfig)
    fusion: FusionConfig = field(default_factory=stereo_fusion)
    reference_stride: int = 1  # sweep every n-th frame (all frames stay usable as neighbours)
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
    volume, mesh = fuse_to_mesh(frames, cfg.fusion, device=device)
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
