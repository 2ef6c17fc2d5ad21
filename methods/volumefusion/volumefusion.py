"""`volumefusion`: the paper's two-stage network as a benchmark method.

Variants (the paper's ablations) are config overrides of Stage2Config:
`volumefusion` (PosedConv, depth + mask), `volumefusion:conv3d` (rotation none),
`volumefusion:rot-interp` (rotation interp), `volumefusion:no-mask` (unmasked depth
embedded), `volumefusion:no-depth` (features only). Each has its own default checkpoint,
methods/checkpoints/volumefusion[_variant]_cpu.pt; `--checkpoint` overrides it.

Test time (Sec. 4.1; docs/paper-readings.md, "Output and metrics"): stage 1 on every
reference frame (every `frames_stride`-th frame with its neighbours), the grid from the
cameras and the predicted depth (volume.scene_grid, capped at test_volume), stage 2 in
overlapping chunks, marching cubes at level 0. The 2D columns score depth rendered from
the mesh ("the inferred depth map of our method is the final fused depth"); stage 1's
depth Z~ is scored beside it (depth_* columns: "before fusion").
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from geometry.types import Scene
from methods.base import DepthPrediction, Reconstruction
from methods.checkpoint import CheckpointError
from methods.learned import LearnedMethod, default_checkpoint, finish, reconstruct_upright
from methods.precision import autocast
from methods.volumefusion.config import Stage2Config, VolumeFusionConfig, saved_config
from methods.volumefusion.depth_embedding import depth_hits
from methods.volumefusion.stage1 import ARCH_FIELDS as STAGE1_FIELDS
from methods.volumefusion.stage2 import ARCH_FIELDS as STAGE2_FIELDS
from methods.volumetric.bounds import scene_grid
from methods.volumetric.chunks import scene_chunks
from methods.volumetric.surface import evidence_near, keep_supported_surface
from methods.volumetric.views import Views, load_views

DEFAULT_CONFIG = "volumefusion/cpu.yaml"  # a shipped config (methods/configs/)
VARIANTS: dict[str | None, dict] = {
    None: {},
    "conv3d": {"rotation": "none"},
    "rot-interp": {"rotation": "interp"},
    "no-mask": {"use_mask": False},
    "no-depth": {"use_depth": False},
}


VARIANT_FIELDS = tuple(sorted({k for ov in VARIANTS.values() for k in ov}))  # stage2 fields a variant sets


def _setting(field: str, value) -> str:
    """'stage2.FIELD=value' as --set spells it (booleans in YAML's lower case)."""
    return f"stage2.{field}={str(value).lower() if isinstance(value, bool) else value}"


def variant_label(variant: str | None) -> str:
    return "volumefusion" if variant is None else f"volumefusion:{variant}"


def trained_variant(saved_config: dict) -> tuple[str | None, str]:
    """(the variant a VolumeFusion checkpoint was trained as, its stage-2 settings as
    'stage2.rotation=none, ...'), read from the config saved in it: the variant whose
    overrides of Stage2Config's defaults give exactly its rotation / use_mask /
    use_depth. A combination no variant names raises CheckpointError."""
    default = Stage2Config()
    saved = (saved_config or {}).get("stage2", {}) or {}
    actual = {k: saved.get(k, getattr(default, k)) for k in VARIANT_FIELDS}
    settings = ", ".join(_setting(k, v) for k, v in actual.items())
    for variant, overrides in VARIANTS.items():
        if actual == {**{k: getattr(default, k) for k in VARIANT_FIELDS}, **overrides}:
            return variant, settings
    raise CheckpointError(f"it was trained with {settings}, which no variant of volumefusion names "
                          f"({', '.join(variant_label(v) for v in VARIANTS)})")


def check_trained_variant(path, saved_config: dict, variant: str | None) -> None:
    """A checkpoint runs only under the variant it was trained as (its saved config says
    which): `volumefusion` with a conv3d checkpoint is an error naming the right one."""
    try:
        trained, settings = trained_variant(saved_config)
    except CheckpointError as e:
        raise CheckpointError(f"checkpoint {path}: {e}") from None
    if trained != variant:
        raise CheckpointError(
            f"checkpoint {path} was trained as {variant_label(trained)} ({settings}), not as "
            f"{variant_label(variant)}: run it with --methods {variant_label(trained)}")


def _variant_stem(variant: str | None) -> str:
    return "volumefusion" if variant is None else f"volumefusion_{variant.replace('-', '_')}"


EMBEDDED_DEPTHS = ("stage1", "gt", "zeros")


class VolumeFusion(LearnedMethod):
    name = "volumefusion"
    description = "VolumeFusion (ICCV 2021): stage-1 MVS with overlap mask, PosedConv volumetric fusion to a TSDF"
    task = "volumefusion"
    training_tasks = {"volumefusion": "bench.training.stage2_task:Stage2Task"}
    arch_fields = {"stage1": STAGE1_FIELDS, "stage2": STAGE2_FIELDS}  # a checkpoint must match these
    variant_names = tuple(v for v in VARIANTS if v)
    config_cls = VolumeFusionConfig
    default_config = DEFAULT_CONFIG

    @classmethod
    def default_checkpoint(cls, variant: str | None) -> Path:
        return default_checkpoint(_variant_stem(variant))

    def check_trained(self, path, saved: dict, variant: str | None) -> None:
        check_trained_variant(path, saved, variant)

    def saved_config(self, saved: dict, where: str) -> VolumeFusionConfig:
        return saved_config(saved, where=where)

    def variant_overrides(self) -> tuple[str, ...]:
        return tuple(_setting(k, v) for k, v in VARIANTS[self.variant].items())

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        path = default_checkpoint("volumefusion")
        if not path.is_file():
            return False, f"no checkpoint: train one (`reconbench train --method volumefusion`) and pass --checkpoint, or ship {path}"
        return True, ""

    def build(self):
        from methods.checkpoint import load_model_state
        from methods.volumefusion.model import VolumeFusionNet

        if self.state is None:
            raise ValueError(f"{self.display_name}: no checkpoint ({self.default_checkpoint(self.variant)} is absent); pass one")
        net = VolumeFusionNet(self.config)
        load_model_state(net, self.state, self.checkpoint)
        return net.to(self.device).eval()

    @torch.no_grad()
    def reconstruct(self, scene: Scene, progress: bool = False, embed: str = "stage1") -> Reconstruction:
        """embed: the depth stage 2 embeds: "stage1" (the method), or for diagnostics only
        (`reconbench perf depth-use`) "gt" (the scene's GT depth) or "zeros" (none)."""
        if embed not in EMBEDDED_DEPTHS:
            raise ValueError(f"embed must be one of {EMBEDDED_DEPTHS}, got {embed!r}")
        with autocast(self.device, self.precision):  # stage 2's grid and PosedConv learned a z-up world
            return reconstruct_upright(scene, lambda s: self._reconstruct(s, progress, embed))

    def _reconstruct(self, scene: Scene, progress: bool, embed: str) -> Reconstruction:
        from methods.volumefusion.stage1 import scene_neighbours

        cfg = self.config
        net = self.build()
        views = load_views(scene, cfg.stage1, self.device, cfg.stage2.frames_stride, 1 + len(cfg.stage1.neighbours),
                           method=self.display_name)
        V = len(views.frame_ids)
        feats, K_feat, depths, masked, stage1_depth = [], [], [], [], []
        neighbours = scene_neighbours(views.cam_to_world.cpu().numpy(), views.K_np[0], views.hw, cfg.stage1)
        # every view's 2D features once (the references' are kept for stage 2 in any case), each
        # then serving as reference and as neighbour
        view_feats = [net.stage1.features(views.image(n)) for n in range(V)]
        for n in range(V):
            nb = neighbours[n]
            poses = views.cam_to_world[[n] + nb].unsqueeze(0)
            s1 = net.run_stage1_from_features(view_feats[n], torch.cat([view_feats[i] for i in nb])[None],
                                              views.K[n : n + 1], poses, views.hw)
            feats.append(s1["features"])
            K_feat.append(s1["K_feat"])
            depths.append(net.embedded_depth(s1))
            masked.append(s1["masked_depth"])
            stage1_depth.append(s1["depth"])
        # fp32 between the networks: the view means add up hundreds of views
        feats, K_feat = torch.cat(feats).float(), torch.cat(K_feat).float()
        depths, masked = torch.cat(depths).float(), torch.cat(masked).float()
        if embed != "stage1":
            depths = self._diagnostic_depths(scene, views, K_feat, depths, embed)
        T = views.cam_to_world.cpu().numpy()
        kf = K_feat.double().cpu().numpy()
        grid = scene_grid(T, [(d, k, t) for d, k, t in zip(masked.cpu().numpy(), kf, T)],
                          cfg.stage2.voxel_size, cfg.stage2.bounds_margin, cfg.stage2.depth_max, cfg.stage2.test_volume)
        out = net.stage2.infer(feats, K_feat, views.cam_to_world.to(feats.dtype), depths, grid, scene_chunks(grid.shape, cfg.stage2), progress)
        out = keep_supported_surface(out, cfg.stage2.min_views, self._depth_evidence(depths, K_feat, views, grid))
        # stage 1's own depth Z~ at the feature resolution: the paper's "before fusion"
        before = {fid: DepthPrediction(d, k) for fid, d, k in zip(views.frame_ids, torch.cat(stage1_depth).float().cpu().numpy(), kf)}
        return finish(grid, out, info={"frames": V, "stage1_masked_fraction": float((masked > 0).float().mean())}, depths=before)

    def _depth_evidence(self, depths, K_feat, views: Views, grid):
        """Where stage 1 saw surfaces: voxels near the embedded depth's hits (None: no such rule,
        also for the no-depth ablation, whose stage 2 never sees the depth)."""
        s2 = self.config.stage2
        if not s2.use_depth or s2.surface_evidence_voxels < 0:
            return None
        hits = sum(depth_hits(depths[n], K_feat[n], views.cam_to_world[n], grid, "hard") for n in range(len(depths)))
        return evidence_near(hits, s2.surface_evidence_voxels)

    @staticmethod
    def _diagnostic_depths(scene: Scene, views: Views, K_feat: torch.Tensor, depths: torch.Tensor, embed: str):
        """The GT depth of each view at the feature resolution, or zeros, in place of stage 1's."""
        from geometry.camera import reproject_depth

        if embed == "zeros":
            return torch.zeros_like(depths)
        index = {fid: i for i, fid in enumerate(scene.frame_ids)}
        hw = tuple(depths.shape[-2:])
        gt = [reproject_depth(f.depth, f.K_depth, k, hw) for f, k in
              ((scene.frame(index[fid]), k) for fid, k in zip(views.frame_ids, K_feat.double().cpu().numpy()))]
        return torch.from_numpy(np.stack(gt).astype(np.float32)).to(depths.device)
