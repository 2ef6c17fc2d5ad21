"""VolumeFusion as benchmark methods.

`vf-stage1-tsdf` (Stage1TSDF): stage-1 masked depth maps of every frame, fused by the
shared TSDF integration (geometry.tsdf: 4 cm voxels, 3-voxel truncation, bounds from the
predicted depth points, never GT), then marching cubes: the paper's "TSDF integration of
learned MVS depth" row. Frame n uses its neighbours n-1 and n+1; the first and last
frames, which lack one, use their two nearest frames (stage1.neighbour_indices).
"""
from __future__ import annotations

import dataclasses
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from geometry.tsdf import fuse_depth_maps, tsdf_to_mesh
from geometry.types import Scene
from methods.base import DepthPrediction, Method, Reconstruction
from methods.checkpoint import check_config, load_checkpoint, load_model_state
from methods.config import from_dict
from methods.precision import autocast, resolve_precision
from methods.volumefusion.config import Stage1Config, VolumeFusionConfig
from methods.volumefusion.stage1 import ARCH_FIELDS, Stage1Net, neighbour_indices

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
STAGE1_CHECKPOINT = CHECKPOINT_DIR / "vf_stage1_cpu.pt"
STAGE1_TASK = "volumefusion-stage1"


def load_stage1(checkpoint: str | Path, config: Stage1Config | None, device: str) -> tuple[Stage1Net, Stage1Config]:
    """Stage1Net with the checkpoint's weights, on `device`, in eval mode. Without `config`
    the checkpoint's own stage-1 config is used; with one, it must agree with the
    checkpoint on every architecture field (a clear CheckpointError otherwise)."""
    ckpt = load_checkpoint(checkpoint, task=STAGE1_TASK, map_location="cpu")
    saved = ckpt["config"]
    if config is None:
        config = from_dict(Stage1Config, saved.get("stage1", {}), f"{checkpoint}: stage1")
    else:
        check_config(checkpoint, saved, {"stage1": dataclasses.asdict(config)}, {"stage1": ARCH_FIELDS})
    net = Stage1Net(config)
    load_model_state(net, ckpt["model"], checkpoint)
    return net.to(device).eval(), config


@torch.no_grad()
def predict_stage1(net: Stage1Net, scene: Scene, cfg: Stage1Config, device: str, progress: bool = False,
                   desc: str = "stage 1") -> list[dict]:
    """Stage 1 on every frame of `scene`, one reference at a time. Returns per frame a dict:
    frame_id, masked_depth and depth (h x w float32 m), mask_prob (h x w), K (3 x 3 at
    h x w), cam_to_world (4 x 4)."""
    n_frames = len(scene)
    offsets = tuple(cfg.neighbours)
    if n_frames < 1 + len(offsets):
        raise ValueError(f"scene {scene.name}: {n_frames} frames, stage 1 needs at least {1 + len(offsets)}")
    hw = (cfg.image_height, cfg.image_width)
    cache: dict[int, tuple[torch.Tensor, np.ndarray]] = {}

    def image(i: int):
        if i not in cache:
            img, K = scene.frame(i).color_at(hw)
            cache[i] = (torch.from_numpy(np.array(img)).permute(2, 0, 1).float().div(255.0), K)
        return cache[i]

    out = []
    for n in tqdm(range(n_frames), desc=desc, unit="frame", leave=False, disable=not progress):
        nbrs = neighbour_indices(n, n_frames, offsets)
        for i in [i for i in cache if i < min([n] + nbrs) - 1]:
            del cache[i]  # frames are visited in order: keep the few still needed
        ref, K = image(n)
        srcs = torch.stack([image(i)[0] for i in nbrs])
        T = np.stack([np.linalg.inv(scene.poses[i]) @ scene.poses[n] for i in nbrs])
        res = net(
            ref[None].to(device), srcs[None].to(device), torch.from_numpy(K).float()[None].to(device),
            torch.from_numpy(T).float()[None].to(device),
        )
        out.append({
            "frame_id": scene.frame_ids[n],
            "masked_depth": res["masked_depth"][0].float().cpu().numpy(),
            "depth": res["depth"][0].float().cpu().numpy(),
            "mask_prob": res["mask_prob"][0].float().cpu().numpy(),
            "K": res["K_feat"][0].double().cpu().numpy(),
            "cam_to_world": scene.poses[n],
        })
    return out


class Stage1TSDF(Method):
    name = "vf-stage1-tsdf"
    description = "VolumeFusion stage-1 masked MVS depth (learned), fused by TSDF integration at 4 cm"
    takes_precision = True

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None, precision="auto", **options):
        if variant is not None:
            raise ValueError(f"vf-stage1-tsdf has no variants (got {variant!r})")
        path = Path(checkpoint) if checkpoint else STAGE1_CHECKPOINT
        if not path.is_file():
            raise FileNotFoundError(self._no_checkpoint(path))
        if isinstance(config, VolumeFusionConfig):
            config = config.stage1
        self.net, cfg = load_stage1(path, config, device)
        if options:
            unknown = set(options) - {f.name for f in dataclasses.fields(Stage1Config)}
            if unknown:
                raise ValueError(f"vf-stage1-tsdf: unknown options {sorted(unknown)}")
            clash = set(options) & set(ARCH_FIELDS)
            if clash:
                raise ValueError(f"vf-stage1-tsdf: {sorted(clash)} are fixed by the checkpoint")
            cfg = replace(cfg, **options)
            self.net.cfg = cfg
        super().__init__(None, device, str(path), cfg)
        self.precision = resolve_precision(precision, device)

    @staticmethod
    def _no_checkpoint(path: Path) -> str:
        return (f"no checkpoint: {path} is absent; train one with `reconbench train --method volumefusion-stage1 "
                f"--config volumefusion/cpu.yaml --dataset synthetic --out ckpt/stage1` (then copy ckpt/stage1/best.pt "
                f"there) or pass --checkpoint")

    @classmethod
    def availability(cls, device: str = "cpu") -> tuple[bool, str]:
        if device.startswith("cuda") and not torch.cuda.is_available():
            return False, "no CUDA device here"
        if not STAGE1_CHECKPOINT.is_file():
            return False, cls._no_checkpoint(STAGE1_CHECKPOINT)
        return True, ""

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: Stage1Config = self.config
        with autocast(self.device, self.precision):
            preds = predict_stage1(self.net, scene, cfg, self.device, progress, desc=f"{self.name} {scene.name}")
        frames = [(p["masked_depth"], p["K"], p["cam_to_world"]) for p in preds]
        masked = np.mean([float((p["masked_depth"] > 0).mean()) for p in preds])
        info = {"frames": len(preds), "masked_fraction": float(masked)}
        depths = {p["frame_id"]: DepthPrediction(p["masked_depth"], p["K"]) for p in preds}
        if not any((d[0] > 0).any() for d in frames):
            info["warning"] = "the overlap mask rejected every pixel: nothing to fuse"
            return Reconstruction(depths=depths, info=info)
        volume = fuse_depth_maps(frames, cfg.fusion_voxel_size, cfg.fusion_trunc_voxels, cfg.fusion_depth_max,
                                 device=self.device, bounds_margin=cfg.fusion_bounds_margin)
        return Reconstruction(mesh=tsdf_to_mesh(volume), depths=depths, tsdf=volume, info=info)
