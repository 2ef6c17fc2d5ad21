"""`vf-stage1-tsdf` (Stage1TSDF), VolumeFusion's stage 1 as a benchmark method.

Stage-1 masked depth maps of every frame (frame n uses two neighbours chosen by pose,
baseline nearest the 0.1 m stage 1 was trained at: stage1.scene_neighbours); of those, the
depths that `check.min_consistent` of the frames at `check.offsets` (n-2..n+2) confirm
(planesweep-tsdf's geometric check), fused by the shared TSDF fusion (geometry.fusion: 4 cm
voxels, 3-voxel truncation, bounds from the predicted depth points, never GT), voxels integrated fewer than `fusion.min_weight` times dropped (as
planesweep-tsdf: one-view floaters), then marching cubes: the paper's "TSDF integration of
learned MVS depth" row. The 2D metrics score the masked depth maps themselves, before the check.

Its config (Stage1TSDFConfig) is the checkpoint's Stage1Config (`stage1`) beside this
method's own `fusion` and `check`: `--set vf-stage1-tsdf.fusion.voxel_size=0.08` changes a
field the checkpoint does not fix (methods.learned). Checkpoints saved before these left
Stage1Config carry them as `stage1.fusion_*` (LEGACY_FUSION_FIELDS translates them).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from geometry.fusion import FusionConfig, fuse_to_mesh
from geometry.types import Scene
from methods.base import DepthPrediction, Reconstruction
from methods.checkpoint import load_model_state
from methods.learned import LearnedMethod, default_checkpoint
from methods.precision import autocast
from methods.stereo.zncc import StereoConfig, consistency_count
from methods.volumefusion.config import Stage1Config, VolumeFusionConfig, translate_saved
from methods.volumefusion.stage1 import ARCH_FIELDS, Stage1Net, scene_neighbours

STAGE1_CHECKPOINT = default_checkpoint("vf_stage1")
STAGE1_TASK = "volumefusion-stage1"


def stage1_fusion() -> FusionConfig:
    """Stage 2's 4 cm with a 3-voxel truncation (Atlas); depth to 5 m (as planesweep-tsdf);
    0.25 m around the predicted points (as gt-tsdf: holds the band); voxels integrated
    fewer than 1.5 times count as unobserved (one-view floaters, as planesweep-tsdf; chosen
    on val, docs/models.md). Ours: vf-stage1-tsdf is not in the paper."""
    return FusionConfig(depth_max=5.0, bounds_margin=0.25, min_weight=1.5)


@dataclass
class FusionCheckConfig:
    """A depth is fused only where >= min_consistent of the frames at `offsets` confirm it
    (forward-backward reprojection, as planesweep-tsdf's geometric check); 0 = off.
    min_consistent and FusionConfig.min_weight were chosen on val (docs/models.md)."""

    min_consistent: int = 1  # ours
    offsets: tuple[int, ...] = (-2, -1, 1, 2)  # ours: frames n + k checked against frame n
    px: float = 1.0  # ours: reprojection error (feature pixels) of a confirmed depth
    rel_depth: float = 0.02  # ours: relative depth disagreement of a confirmed depth


@dataclass
class Stage1TSDFConfig:
    stage1: Stage1Config = field(default_factory=Stage1Config)  # the checkpoint's network
    fusion: FusionConfig = field(default_factory=stage1_fusion)
    check: FusionCheckConfig = field(default_factory=FusionCheckConfig)


# Stage1Config's fields of older checkpoints -> (section, field) of Stage1TSDFConfig
LEGACY_FUSION_FIELDS = {
    "fusion_voxel_size": ("fusion", "voxel_size"),
    "fusion_trunc_voxels": ("fusion", "trunc_voxels"),
    "fusion_depth_max": ("fusion", "depth_max"),
    "fusion_bounds_margin": ("fusion", "bounds_margin"),
    "fusion_min_weight": ("fusion", "min_weight"),
    "fusion_min_consistent": ("check", "min_consistent"),
    "fusion_check_offsets": ("check", "offsets"),
    "fusion_check_px": ("check", "px"),
    "fusion_check_rel_depth": ("check", "rel_depth"),
}


def saved_stage1_tsdf_config(saved: dict, where: str) -> Stage1TSDFConfig:
    """The Stage1TSDFConfig of a stage-1 checkpoint's saved config (a VolumeFusionConfig
    dict): its stage1 section, and its legacy `stage1.fusion_*` fields in their new place
    (this method's defaults for the rest)."""
    from methods.config import ConfigError, load_config

    old = saved.get("stage1", {}) or {}
    unknown = sorted(k for k in old if k.startswith("fusion_") and k not in LEGACY_FUSION_FIELDS)
    if unknown:
        raise ConfigError(f"{where}: stage1 has unknown fusion field(s) {unknown}; known: {sorted(LEGACY_FUSION_FIELDS)}")
    data: dict = {"stage1": translate_saved(saved).get("stage1", {})}
    for key, (section, name) in LEGACY_FUSION_FIELDS.items():
        if key in old:
            data.setdefault(section, {})[name] = old[key]
    try:
        return load_config(Stage1TSDFConfig, data)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


STAGE1_MAPS = ("masked_depth", "depth", "mask_prob")


@torch.no_grad()
def predict_stage1(net: Stage1Net, scene: Scene, cfg: Stage1Config, device: str, progress: bool = False,
                   desc: str = "stage 1", keep: tuple[str, ...] = STAGE1_MAPS) -> list[dict]:
    """Stage 1 on every frame of `scene`, one reference at a time. Returns per frame a dict:
    frame_id, K (3 x 3 at h x w), cam_to_world (4 x 4) and the maps of `keep` (masked_depth
    and depth: h x w float32 m, mask_prob: h x w); a caller that needs fewer keeps fewer, so
    that a long capture holds only what it uses."""
    n_frames = len(scene)
    offsets = tuple(cfg.neighbours)
    if n_frames < 1 + len(offsets):
        raise ValueError(f"scene {scene.name}: {n_frames} frames, stage 1 needs at least {1 + len(offsets)}")
    hw = (cfg.image_height, cfg.image_width)
    cache: dict[int, tuple[torch.Tensor, np.ndarray]] = {}

    def features(i: int):
        """Frame i's 2D features (1 x C x h x w) and K at hw, computed once for every reference that uses it."""
        if i not in cache:
            img, K = scene.frame(i).color_at(hw)
            img = torch.from_numpy(np.array(img)).permute(2, 0, 1).float().div(255.0)
            cache[i] = (net.features(img[None].to(device)), K)
        return cache[i]

    neighbours = scene_neighbours(scene.poses, scene.K_color, scene.color_hw, cfg)
    last_use = {}
    for n, nbrs in enumerate(neighbours):
        for i in [n, *nbrs]:
            last_use[i] = n
    out = []
    for n in tqdm(range(n_frames), desc=desc, unit="frame", leave=False, disable=not progress):
        nbrs = neighbours[n]
        for i in [i for i in cache if last_use[i] < n]:
            del cache[i]  # keep only the frames a later reference still needs
        ref, K = features(n)
        srcs = torch.stack([features(i)[0][0] for i in nbrs])
        T = np.stack([np.linalg.inv(scene.poses[i]) @ scene.poses[n] for i in nbrs])
        res = net.from_features(ref, srcs[None], torch.from_numpy(K).float()[None].to(device),
                                torch.from_numpy(T).float()[None].to(device), hw)
        out.append({
            "frame_id": scene.frame_ids[n],
            **{k: res[k][0].float().cpu().numpy() for k in keep},
            "K": res["K_feat"][0].double().cpu().numpy(),
            "cam_to_world": scene.poses[n],
        })
    return out


def confirmed_depths(preds: list[dict], cfg: FusionCheckConfig) -> list[np.ndarray]:
    """Each frame's masked depth where at least cfg.min_consistent of the frames at
    cfg.offsets confirm it (the geometric check of planesweep-tsdf: MVSNet / COLMAP's
    forward-backward reprojection); the masked depths as they are when it is 0."""
    if cfg.min_consistent <= 0:
        return [p["masked_depth"] for p in preds]
    check = StereoConfig(consistency_px=cfg.px, consistency_rel_depth=cfg.rel_depth)
    depths = [torch.from_numpy(p["masked_depth"]) for p in preds]
    out = []
    for n, p in enumerate(preds):
        nbrs = [n + k for k in cfg.offsets if 0 <= n + k < len(preds)]
        count = consistency_count(depths[n], p["K"], p["cam_to_world"], [depths[i] for i in nbrs],
                                  [preds[i]["cam_to_world"] for i in nbrs], check, K_srcs=[preds[i]["K"] for i in nbrs])
        out.append(np.where(count.numpy() >= cfg.min_consistent, p["masked_depth"], 0.0).astype(np.float32))
    return out


class Stage1TSDF(LearnedMethod):
    name = "vf-stage1-tsdf"
    description = "VolumeFusion stage-1 masked MVS depth (learned), fused by TSDF integration at 4 cm"

    task = STAGE1_TASK
    training_tasks = {STAGE1_TASK: "bench.training.stage1_task:Stage1Task"}
    arch_fields = {"stage1": ARCH_FIELDS}
    config_cls = Stage1TSDFConfig

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None, overrides=(), precision="auto"):
        path = Path(checkpoint) if checkpoint else self.default_checkpoint(variant)
        if not path.is_file():
            raise FileNotFoundError(self._no_checkpoint(path))
        super().__init__(variant, device, checkpoint, config, overrides, precision)
        net = Stage1Net(self.config.stage1)
        load_model_state(net, self.state, self.checkpoint)
        self.net = net.to(device).eval()

    @classmethod
    def default_checkpoint(cls, variant: str | None) -> Path:
        return STAGE1_CHECKPOINT

    def saved_config(self, saved: dict, where: str) -> Stage1TSDFConfig:
        return saved_stage1_tsdf_config(saved, where)

    def config_source(self, config):
        # a whole VolumeFusionConfig (perf inference passes one) or a Stage1Config: that stage 1
        if isinstance(config, VolumeFusionConfig):
            config = config.stage1
        if isinstance(config, Stage1Config):
            config = Stage1TSDFConfig(stage1=config)
        return super().config_source(config)

    def arch_config(self) -> dict:
        return {"stage1": dataclasses.asdict(self.config.stage1)}

    @staticmethod
    def _no_checkpoint(path: Path) -> str:
        return (f"no checkpoint: {path} is absent; train one with `reconbench train --config "
                f"recipes/vf_stage1_cpu.yaml --out ckpt/stage1` (then copy ckpt/stage1/finetune/best.pt there) "
                f"or pass --checkpoint")

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        if device.startswith("cuda") and not torch.cuda.is_available():
            return False, "no CUDA device here"
        if not STAGE1_CHECKPOINT.is_file():
            return False, cls._no_checkpoint(STAGE1_CHECKPOINT)
        return True, ""

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: Stage1TSDFConfig = self.config
        with autocast(self.device, self.precision):
            # only the masked depth is fused and scored: half the per-frame memory of a long capture
            preds = predict_stage1(self.net, scene, cfg.stage1, self.device, progress, desc=f"{self.name} {scene.name}",
                                   keep=("masked_depth",))
        frames = [(d, p["K"], p["cam_to_world"]) for d, p in zip(confirmed_depths(preds, cfg.check), preds)]
        masked = np.mean([float((p["masked_depth"] > 0).mean()) for p in preds])
        fused = np.mean([float((d[0] > 0).mean()) for d in frames])
        info = {"frames": len(preds), "masked_fraction": float(masked), "fused_fraction": float(fused)}
        # the 2D metrics score stage 1's masked depth itself; the check only chooses what is fused
        depths = {p["frame_id"]: DepthPrediction(p["masked_depth"], p["K"]) for p in preds}
        if fused == 0:
            info["warning"] = ("the overlap mask rejected every pixel" if masked == 0 else
                               "no masked depth is confirmed by a neighbour") + ": nothing to fuse"
            return Reconstruction(depths=depths, info=info)
        volume, mesh = fuse_to_mesh(frames, cfg.fusion, device=self.device)
        return Reconstruction(mesh=mesh, depths=depths, tsdf=volume, info=info)
