"""`gt-tsdf`: the oracle. TSDF integration of the ground-truth depth, then marching cubes.

It reads GT depth, which no real method may do: it checks the whole pipeline (readers,
fusion, meshing, evaluation) and is the ceiling every other method is read against.
It returns a mesh and a TSDF but no depth maps of its own, so its 2D columns come from
depth rendered from its mesh (the paper's "after fusion" depth).
"""
from __future__ import annotations

from dataclasses import dataclass

from tqdm.auto import tqdm

from geometry.tsdf import TSDFIntegrator, bounds_from_depths, tsdf_to_mesh
from geometry.types import Scene
from methods.base import Method, Reconstruction


@dataclass
class GTTSDFConfig:
    voxel_size: float = 0.04  # 4 cm, as VolumeFusion's GT volumes (Sec. 4.1) and Atlas
    trunc_voxels: float = 3.0  # truncation of 3 voxels (Atlas's GT TSDF)
    depth_max: float = 3.0  # metres; depth beyond it is ignored, as Atlas fuses its GT TSDFs
    bounds_margin: float = 0.25  # metres around the depth points' quantiles (as bench.gt: holds the band)
    bounds_quantile: float = 0.005  # robust bounds against stray depth pixels
    mesh_extend: int = 1  # tsdf_to_mesh(extend=): exact depth, so rims go on one voxel (ours; no holes at frustum edges)


class GTTSDF(Method):
    name = "gt-tsdf"
    description = "oracle: reads GT depth, fuses it into a 4 cm TSDF and meshes it (the pipeline's ceiling)"
    takes_checkpoint = False
    config_cls = GTTSDFConfig

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: GTTSDFConfig = self.config
        if len(scene) == 0:
            raise ValueError(f"gt-tsdf: scene {scene.name} has no frames")
        # two streamed passes (bounds, then fusion), as bench.gt prepares the GT: memory
        # stays one frame whatever the length of the capture
        bounds = bounds_from_depths(self._depths(scene, progress, "bounds"), cfg.depth_max,
                                    quantile=cfg.bounds_quantile, margin=cfg.bounds_margin)
        integrator = TSDFIntegrator(bounds, cfg.voxel_size, cfg.trunc_voxels, cfg.depth_max, self.device)
        for depth_m, K, cam_to_world in self._depths(scene, progress, "fuse"):
            integrator.integrate(depth_m, K, cam_to_world)
        volume = integrator.volume()
        mesh = tsdf_to_mesh(volume, extend=cfg.mesh_extend)
        return Reconstruction(mesh=mesh, tsdf=volume, info={"frames_fused": integrator.frames})

    def _depths(self, scene: Scene, progress: bool, what: str):
        """(depth_m, K_depth, cam_to_world) of each frame, read one at a time."""
        for frame in tqdm(scene, total=len(scene), desc=f"{self.name} {what}", leave=False, disable=not progress):
            if frame.depth is None:
                raise ValueError(f"gt-tsdf: scene {scene.name} frame {frame.frame_id} has no depth")
            yield frame.depth, frame.K_depth, frame.cam_to_world
