"""`gt-tsdf`: the oracle. TSDF integration of the ground-truth depth, then marching cubes.

It reads GT depth, which no real method may do: it checks the whole pipeline (readers,
fusion, meshing, evaluation) and is the ceiling every other method is read against.
It returns a mesh and a TSDF but no depth maps of its own, so its 2D columns come from
depth rendered from its mesh (the paper's "after fusion" depth).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from tqdm.auto import tqdm

from geometry.fusion import FusionConfig, fuse_to_mesh, fusion_bounds, reference_fusion
from geometry.types import Scene
from methods.base import Method, Reconstruction


@dataclass
class GTTSDFConfig:
    fusion: FusionConfig = field(default_factory=reference_fusion)  # the GT's fusion (bench.gt), one declaration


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
        bounds = fusion_bounds(self._depths(scene, progress, "bounds"), cfg.fusion)
        volume, mesh = fuse_to_mesh(self._depths(scene, progress, "fuse"), cfg.fusion, bounds, device=self.device)
        return Reconstruction(mesh=mesh, tsdf=volume, info={"frames_fused": len(scene)})

    def _depths(self, scene: Scene, progress: bool, what: str):
        """(depth_m, K_depth, cam_to_world) of each frame, read one at a time."""
        for frame in tqdm(scene, total=len(scene), desc=f"{self.name} {what}", leave=False, disable=not progress):
            if frame.depth is None:
                raise ValueError(f"gt-tsdf: scene {scene.name} frame {frame.frame_id} has no depth")
            yield frame.depth, frame.K_depth, frame.cam_to_world
