"""Typed configuration of VolumeFusion and the Atlas-style baseline.

Defaults are the paper's values (see ../shared/PAPER.md, configs/volumefusion/paper.yaml);
configs/volumefusion/cpu.yaml shrinks them so that training runs on two CPU cores.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Stage1Config:
    image_height: int = 480  # input resolution, Sec. 4.1
    image_width: int = 640
    feature_stride: int = 4  # features, depth and mask at 1/4 resolution (120 x 160)
    feature_channels: int = 32  # C, Sec. 3.1
    depth_planes: int = 48  # D, Sec. 3.1
    z_min: float = 0.5  # z_min (m): plane d at z_min * D / d, Sec. 3.1
    neighbours: tuple[int, ...] = (-1, 1)  # views n-1 and n+1 beside the reference n
    hourglass_channels: int = 32  # width of the cost-aggregation hourglass
    hourglass_stacks: int = 3  # stacked hourglass (PSMNet style)
    mask_threshold: float = 0.5  # Z^ = Z~ where M~ > 0.5, Sec. 3.1
    alpha_depth: float = 1.0  # alpha, weight of L_Z, Sec. 3.3
    beta_mask: float = 0.5  # beta, weight of L_M, Sec. 3.3
    norm: str = "group"  # BatchNorm has no CPU sync for DDP; GroupNorm works everywhere
    smooth_l1_beta: float = 1.0  # smooth L1 of L_Z, Sec. 3.1 (threshold not given: the usual 1.0)
    fusion_voxel_size: float = 0.04  # vf-stage1-tsdf: TSDF integration at 4 cm, Sec. 4.1
    fusion_trunc_voxels: float = 3.0  # truncation of that integration, in voxels (Atlas)
    fusion_depth_max: float = 5.0  # m; depths beyond are not integrated (as planesweep-tsdf)
    fusion_bounds_margin: float = 0.25  # m around the predicted points (as gt-tsdf: holds the band)


@dataclass
class Stage2Config:
    voxel_size: float = 0.04  # 4 cm, Sec. 4.1
    train_volume: tuple[int, int, int] = (160, 160, 48)  # Vx, Vy, Vz with z up, supplement (Sec. 4.1 prints y up)
    test_volume: tuple[int, int, int] = (416, 416, 128)  # Sec. 4.1 with z up (supplement: 640x640x128)
    views_per_volume: int = 15  # references per training sample (15 refs + 30 neighbours), Sec. 4.1
    kernel_size: int = 3  # w, odd, PosedConv reservoir kernel, Sec. 3.2
    rotation: str = "discrete"  # discrete | interp | none (PosedConv / Rot interp / 3D Conv ablation)
    use_depth: bool = True  # depth embedding channel (ablation: without depth)
    use_mask: bool = True  # embed masked depth Z^ (ablation: without overlap mask embeds Z~)
    depth_splat: str = "hard"  # hard count (paper) | trilinear (option)
    hourglass_channels: int = 32  # TSDF head width
    hourglass_stacks: int = 3  # stacked hourglass TSDF head
    trunc_voxels: float = 3.0  # GT TSDF truncation in voxels (Atlas)
    gamma_tsdf: float = 2.0  # gamma, weight of L_TSDF, Sec. 3.3
    # voxels L_TSDF averages over (the paper is silent): all (every voxel of the crop) | atlas
    # (observed voxels and columns never observed along the vertical z axis, one mean, as
    # Atlas's TSDFHead) | balanced (those two sets averaged apart, then summed with equal weight)
    tsdf_loss_voxels: str = "atlas"
    chunk_voxels: int = 96  # test-time chunk edge (voxels) for bounded memory
    chunk_overlap: int = 8  # overlap between chunks (voxels)
    view_mean: str = "observed"  # mean over views: observed (views whose frustum holds the voxel, as Atlas) | all (N, Sec. 3.2 literally)
    frustum_max_depth: float = 0.0  # back-projection depth limit (m); 0 = the whole frustum, as Sec. 3.2
    bounds_margin: float = 0.2  # test volume: predicted-depth / camera box grown by this (m); not in the paper
    depth_max: float = 5.0  # predicted depth beyond this is left out of the test bounds (m); not in the paper
    frames_stride: int = 1  # test time: every k-th frame is a reference view (1 = all)
    norm: str = "group"


LR_SCHEDULES = ("halve", "cosine")


@dataclass
class TrainConfig:
    epochs: int = 100  # Sec. 4.1
    lr: float = 1e-4  # Sec. 4.1 (the optimiser, Adam, is ours: the paper names none)
    lr_schedule: str = "halve"  # halve: once, at lr_halve_at (Sec. 4.1) | cosine: per step down to lr_min (ours)
    lr_halve_at: float = 0.5  # halved after 50 of 100 epochs (fraction of epochs)
    lr_min: float = 1e-5  # cosine: the last step's lr
    warmup_steps: int = 0  # cosine: linear warm-up from 0 over this many steps
    ema_decay: float = 0.0  # exponential moving average of the weights, evaluated and shipped; 0 = off (ours)
    augment: bool = False  # colour / exposure jitter per image and neighbour-order swaps (ours)
    precision: str = "auto"  # auto | fp32 | bf16 | fp16 (methods.precision): auto = bf16 where it is fast
    batch_size: int = 1
    seed: int = 0
    num_workers: int = 0
    train_scenes: int = 0  # 0 = every scene of the split
    val_every: int = 1
    val_samples: int = 0  # validate on this many evenly spaced samples of the val split; 0 = all
    checkpoint_minutes: float = 5.0  # last.pt is also written mid-epoch at this interval (0 = epoch ends only)
    grad_clip: float = 0.0
    frames_per_scene: int = 0  # 0 = all frames
    init: str = ""  # warm start: a checkpoint whose matching tensors initialise the model (e.g. stage 1); "" = none

    def __post_init__(self):
        import math

        from methods.precision import PRECISIONS

        def bad(msg):
            raise ValueError(f"train: {msg}")

        if self.epochs < 1:
            bad(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            bad(f"batch_size must be >= 1, got {self.batch_size}")
        for name in ("lr", "lr_min"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                bad(f"{name} must be a finite number >= 0, got {v}")
        if not 0.0 <= self.lr_halve_at <= 1.0:
            bad(f"lr_halve_at must be a fraction in [0, 1], got {self.lr_halve_at}")
        if not 0.0 <= self.ema_decay < 1.0:
            bad(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.lr_schedule not in LR_SCHEDULES:
            bad(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        if self.precision not in PRECISIONS:
            bad(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        for name in ("warmup_steps", "val_samples", "num_workers", "train_scenes", "frames_per_scene"):
            if getattr(self, name) < 0:
                bad(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.val_every < 1 or not math.isfinite(self.checkpoint_minutes) or self.checkpoint_minutes < 0:
            bad("val_every must be >= 1 and checkpoint_minutes a finite number >= 0")


@dataclass
class VolumeFusionConfig:
    stage1: Stage1Config = field(default_factory=Stage1Config)
    stage2: Stage2Config = field(default_factory=Stage2Config)
    train: TrainConfig = field(default_factory=TrainConfig)


def saved_config(saved: dict, where: str) -> VolumeFusionConfig:
    """The VolumeFusionConfig a checkpoint was trained with. Checkpoints written before
    `train.precision` replaced `train.amp` (a CUDA-only switch) still load."""
    from methods.config import from_dict

    saved = dict(saved)
    if "amp" in saved.get("train", {}):
        train = dict(saved["train"])
        amp = train.pop("amp")
        train.setdefault("precision", "fp16" if amp else "fp32")
        saved["train"] = train
    return from_dict(VolumeFusionConfig, saved, where=where)
