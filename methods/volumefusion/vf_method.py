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

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from geometry.tsdf import tsdf_to_mesh
from geometry.types import Scene, TSDFVolume
from methods.base import DepthPrediction, Method, Reconstruction
from methods.precision import autocast, resolve_precision
from methods.volumefusion.config import Stage2Config, VolumeFusionConfig, saved_config
from methods.volumefusion.stage1 import ARCH_FIELDS as STAGE1_FIELDS
from methods.volumefusion.stage2 import ARCH_FIELDS as STAGE2_FIELDS
from methods.volumefusion.volume import VoxelGrid, chunks, scene_grid

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
DEFAULT_CONFIG = "volumefusion/cpu.yaml"
VARIANTS: dict[str | None, dict] = {
    None: {},
    "conv3d": {"rotation": "none"},
    "rot-interp": {"rotation": "interp"},
    "no-mask": {"use_mask": False},
    "no-depth": {"use_depth": False},
}


VARIANT_FIELDS = tuple(sorted({k for ov in VARIANTS.values() for k in ov}))  # stage2 fields a variant sets


def variant_label(variant: str | None) -> str:
    return "volumefusion" if variant is None else f"volumefusion:{variant}"


def trained_variant(saved_config: dict) -> tuple[str | None, str]:
    """(the variant a VolumeFusion checkpoint was trained as, its stage-2 settings as
    'stage2.rotation=none, ...'), read from the config saved in it: the variant whose
    overrides of Stage2Config's defaults give exactly its rotation / use_mask /
    use_depth. A combination no variant names raises CheckpointError."""
    from methods.checkpoint import CheckpointError

    default = Stage2Config()
    saved = (saved_config or {}).get("stage2", {}) or {}
    actual = {k: saved.get(k, getattr(default, k)) for k in VARIANT_FIELDS}
    settings = ", ".join(f"stage2.{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in actual.items())
    for variant, overrides in VARIANTS.items():
        if actual == {**{k: getattr(default, k) for k in VARIANT_FIELDS}, **overrides}:
            return variant, settings
    raise CheckpointError(f"it was trained with {settings}, which no variant of volumefusion names "
                          f"({', '.join(variant_label(v) for v in VARIANTS)})")


def check_trained_variant(path, saved_config: dict, variant: str | None) -> None:
    """A checkpoint runs only under the variant it was trained as (its saved config says
    which): `volumefusion` with a conv3d checkpoint is an error naming the right one."""
    from methods.checkpoint import CheckpointError

    try:
        trained, settings = trained_variant(saved_config)
    except CheckpointError as e:
        raise CheckpointError(f"checkpoint {path}: {e}") from None
    if trained != variant:
        raise CheckpointError(
            f"checkpoint {path} was trained as {variant_label(trained)} ({settings}), not as "
            f"{variant_label(variant)}: run it with --methods {variant_label(trained)}")


def default_checkpoint(stem: str) -> Path:
    return CHECKPOINT_DIR / f"{stem}_cpu.pt"


def _variant_stem(variant: str | None) -> str:
    return "volumefusion" if variant is None else f"volumefusion_{variant.replace('-', '_')}"


def resolve_config_and_checkpoint(method, checkpoint, config, config_path, options: dict):
    """(config, checkpoint path or None, model state or None) of a learned method.

    The config is, in order: `config` when given (a VolumeFusionConfig, or a YAML path);
    else the checkpoint's own; else `config_path` / the cpu config. Variant overrides of
    Stage2Config apply on top and must agree with a checkpoint's architecture; a
VolumeFusion checkpoint must have been trained as the method's variant."""
    from methods.checkpoint import check_config, load_checkpoint
    from methods.config import load_config

    if options:
        raise ValueError(f"{method.name}: unknown options {sorted(options)}")
    path = Path(checkpoint) if checkpoint else default_checkpoint(getattr(method, "checkpoint_stem", None) or _variant_stem(method.variant))
    ckpt = load_checkpoint(path, task=method.task) if (checkpoint or path.is_file()) else None
    if isinstance(config, VolumeFusionConfig):
        cfg = config
    elif isinstance(config, (str, Path)):
        cfg = load_config(VolumeFusionConfig, config)
    elif ckpt is not None:
        cfg = saved_config(ckpt["config"], where=str(path))
    else:
        cfg = load_config(VolumeFusionConfig, config_path or DEFAULT_CONFIG)
    if ckpt is not None and method.task == "volumefusion":
        check_trained_variant(path, ckpt["config"], method.variant)
    overrides = VARIANTS.get(method.variant, {}) if method.task == "volumefusion" else {}
    if overrides:
        cfg = replace(cfg, stage2=replace(cfg.stage2, **overrides))
    if ckpt is not None:
        from dataclasses import asdict

        check_config(path, ckpt["config"], asdict(cfg), method.arch_fields)
    return cfg, (str(path) if ckpt is not None else None), (ckpt["model"] if ckpt is not None else None)


@dataclass
class Views:
    """The reference views of a scene at the network's input size: images V x 3 x H x W in
    [0, 1], K V x 3 x 3 at H x W (torch and numpy), cam_to_world V x 4 x 4 (float64)."""

    frame_ids: list[str]
    images: torch.Tensor
    K: torch.Tensor
    K_np: np.ndarray
    cam_to_world: torch.Tensor
    hw: tuple[int, int]


def load_views(scene: Scene, cfg: VolumeFusionConfig, device: str, stride: int | None = None) -> Views:
    stride = stride or cfg.stage2.frames_stride
    idx = list(range(0, len(scene), max(stride, 1)))
    if len(idx) < 1 + len(cfg.stage1.neighbours):
        raise ValueError(f"scene {scene.name}: {len(idx)} frames, VolumeFusion needs at least {1 + len(cfg.stage1.neighbours)}")
    hw = (cfg.stage1.image_height, cfg.stage1.image_width)
    imgs, Ks, poses, ids = [], [], [], []
    for i in idx:
        f = scene.frame(i)
        img, K = f.color_at(hw)
        imgs.append(torch.tensor(np.asarray(img)).permute(2, 0, 1).float() / 255.0)
        Ks.append(K)
        poses.append(f.cam_to_world)
        ids.append(f.frame_id)
    K_np = np.stack(Ks)
    return Views(ids, torch.stack(imgs).to(device), torch.from_numpy(K_np).float().to(device), K_np,
                 torch.from_numpy(np.stack(poses)).to(device), hw)


def scene_chunks(grid: VoxelGrid, s2: Stage2Config):
    return chunks(grid.shape, s2.chunk_voxels, s2.chunk_overlap)


def frustum_grid(cam_to_world: np.ndarray, K: np.ndarray, hw, s2: Stage2Config) -> VoxelGrid:
    """A grid without depth (Atlas): the cameras' frusta to s2.depth_max, capped at test_volume."""
    h, w = hw
    depths = []
    for T, k in zip(cam_to_world, K):
        d = np.zeros((h, w), np.float32)
        d[:: max(h // 8, 1), :: max(w // 8, 1)] = s2.depth_max * 0.999
        depths.append((d, k, T))
    return scene_grid(cam_to_world, depths, s2.voxel_size, s2.bounds_margin, s2.depth_max, s2.test_volume)


def finish(grid: VoxelGrid, out: dict, info: dict, depths: dict | None = None) -> Reconstruction:
    """TSDFVolume (weight = views per voxel) and its marching-cubes mesh. The 2D columns score
    depth rendered from the mesh (the evaluator renders it at the GT cameras: the paper's
    "after fusion"); `depths` (VolumeFusion's stage-1 Z~, "before fusion") are scored beside."""
    vol = TSDFVolume(np.asarray(grid.origin), grid.voxel_size, out["tsdf"].numpy(), out["count"].numpy())
    info = {**info, "grid": list(grid.shape), "voxel_size": grid.voxel_size}
    return Reconstruction(mesh=tsdf_to_mesh(vol), depths=depths or {}, tsdf=vol, info=info, depth_from="mesh")


EMBEDDED_DEPTHS = ("stage1", "gt", "zeros")


class VolumeFusion(Method):
    name = "volumefusion"
    description = "VolumeFusion (ICCV 2021): stage-1 MVS with overlap mask, PosedConv volumetric fusion to a TSDF"
    takes_precision = True
    task = "volumefusion"
    arch_fields = {"stage1": STAGE1_FIELDS, "stage2": STAGE2_FIELDS}  # a checkpoint must match these
    variant_names = tuple(v for v in VARIANTS if v)

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None, config_path=None, precision="auto",
                 **options):
        if variant not in VARIANTS:
            raise ValueError(f"volumefusion: unknown variant {variant!r}; known: {', '.join(v for v in VARIANTS if v)}")
        self.variant = variant
        cfg, ckpt_path, state = resolve_config_and_checkpoint(self, checkpoint, config, config_path, options)
        super().__init__(variant, device, ckpt_path, cfg)
        self._state = state
        self.precision = resolve_precision(precision, device)

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        path = default_checkpoint("volumefusion")
        if not path.is_file():
            return False, f"no checkpoint: train one (`reconbench train --method volumefusion`) and pass --checkpoint, or ship {path}"
        return True, ""

    def build(self):
        from methods.checkpoint import load_model_state
        from methods.volumefusion.model import VolumeFusionNet

        if self._state is None:
            raise ValueError(f"{self.display_name}: no checkpoint ({default_checkpoint(_variant_stem(self.variant))} is absent); pass one")
        net = VolumeFusionNet(self.config)
        load_model_state(net, self._state, self.checkpoint)
        return net.to(self.device).eval()

    @torch.no_grad()
    def reconstruct(self, scene: Scene, progress: bool = False, embed: str = "stage1") -> Reconstruction:
        """embed: the depth stage 2 embeds: "stage1" (the method), or for diagnostics only
        (`reconbench perf depth-use`) "gt" (the scene's GT depth) or "zeros" (none)."""
        if embed not in EMBEDDED_DEPTHS:
            raise ValueError(f"embed must be one of {EMBEDDED_DEPTHS}, got {embed!r}")
        with autocast(self.device, self.precision):
            return self._reconstruct(scene, progress, embed)

    def _reconstruct(self, scene: Scene, progress: bool, embed: str) -> Reconstruction:
        from methods.volumefusion.stage1 import neighbour_indices

        cfg = self.config
        net = self.build()
        views = load_views(scene, cfg, self.device)
        V = len(views.frame_ids)
        feats, K_feat, depths, masked, stage1_depth = [], [], [], [], []
        for n in range(V):
            nb = neighbour_indices(n, V, tuple(cfg.stage1.neighbours))
            imgs = views.images[[n] + nb].unsqueeze(0)
            poses = views.cam_to_world[[n] + nb].unsqueeze(0)
            s1 = net.run_stage1(imgs, views.K[n : n + 1], poses)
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
        out = net.stage2.infer(feats, K_feat, views.cam_to_world.to(feats.dtype), depths, grid, scene_chunks(grid, cfg.stage2), progress)
        # stage 1's own depth Z~ at the feature resolution: the paper's "before fusion"
        before = {fid: DepthPrediction(d, k) for fid, d, k in zip(views.frame_ids, torch.cat(stage1_depth).float().cpu().numpy(), kf)}
        return finish(grid, out, info={"frames": V, "stage1_masked_fraction": float((masked > 0).float().mean())}, depths=before)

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
