"""The config parts the volumetric methods share (VolumeFusion and Atlas): the input
images and their 2D extractor (FeatureConfig), the voxel grid with its bounds, chunks and
training crops (VolumeConfig), the TSDF head and L_TSDF (TSDFHeadConfig), and training
(TrainConfig).

Each method composes them: VolumeFusion's Stage1Config is a FeatureConfig with the stereo
fields added, its Stage2Config a TSDFVolumeConfig with PosedConv's; Atlas holds the parts
themselves. A field is declared once, here, as `paper(value, where the paper gives it)` or
`ours(value, the reason)` (methods.config; readings: docs/paper-readings.md).
"""
from __future__ import annotations

from dataclasses import dataclass

from methods.config import ours, paper

NEIGHBOUR_SELECTIONS = ("pose", "index")


@dataclass
class FeatureConfig:
    """The network's input size and its 2D feature extractor (methods.volumetric.features)."""

    image_height: int = paper(480, "input 480 (H) x 640 (W), Sec. 4.1")
    image_width: int = paper(640, "Sec. 4.1")
    feature_stride: int = paper(4, "features, depth and mask at 1/4 resolution (120 x 160), Sec. 4.1")
    feature_channels: int = paper(32, "C = 32 (cost volume 96 = 3C), supplement C")
    norm: str = ours("group", "BatchNorm has no CPU sync for DDP; GroupNorm works everywhere")
    feature_backbone: str = ours(
        "scratch", "the 2D encoder: scratch (trained from random weights, methods.volumetric.features) | "
        "efficientnet_lite0 (ImageNet-pretrained EfficientNet-Lite0 + FPN, methods.volumetric.pretrained; the paper "
        "names none, Atlas uses an ImageNet ResNet-50-FPN: docs/paper-readings.md)")


@dataclass
class VolumeConfig:
    """The voxel grid: its voxel size, the training crop and the test volume, the test
    bounds from the cameras (and predicted depth), the chunks of test-time inference and
    the GT TSDF's truncation."""

    voxel_size: float = paper(0.04, "4 cm, Sec. 4.1")
    # Vx, Vy, Vz with z up (ScanNet's axes): the supplement's 160 x 160 x 48 (supplement C;
    # Sec. 4.1 prints 160 x 64 x 160, y up); the test volume is Sec. 4.1's 416 x 128 x 416 in
    # the same order (supplement C: 640 x 640 x 128), a cap: test grids follow the scene
    train_volume: tuple[int, int, int] = paper((160, 160, 48), "supplement C (above)")
    test_volume: tuple[int, int, int] = paper((416, 416, 128), "Sec. 4.1 (above)")
    views_per_volume: int = paper(15, "references per training sample (15 refs + 30 neighbours), supplement C")
    trunc_voxels: float = ours(3.0, "GT TSDF truncation in voxels, as Atlas (whom Sec. 4.1 follows)")
    chunk_voxels: int = ours(96, "test-time chunk edge (voxels) for bounded memory")
    chunk_overlap: int = ours(8, "overlap between chunks (voxels)")
    frustum_max_depth: float = ours(0.0, "back-projection depth limit (m); 0 = the whole frustum (the paper sets none)")
    bounds_margin: float = ours(0.2, "test volume: predicted-depth / camera box grown by this (m)")
    depth_max: float = ours(5.0, "predicted depth beyond this is left out of the test bounds, and training views "
                            "see crops nearer (m)")
    frames_stride: int = paper(1, "test time, every k-th frame is a reference view; 1 = \"all images\", supplement C")


TSDF_LOSS_VOXELS = ("all", "atlas", "balanced")


@dataclass
class TSDFHeadConfig:
    """The stacked hourglass 3D CNN that regresses the TSDF (methods.volumetric.tsdf_head)
    and its loss L_TSDF."""

    hourglass_channels: int = ours(32, "TSDF head width, not given")
    hourglass_stacks: int = ours(3, "stacked hourglass TSDF head (Sec. 3.4), no count given")
    norm: str = ours("group", "as FeatureConfig.norm")
    gamma_tsdf: float = paper(2.0, "gamma, weight of L_TSDF, Sec. 3.4")
    min_views: int = ours(2, "test time: a voxel fewer views observe is reported unobserved, no surface there "
                          "(methods.volumetric.surface; 1 = every observed voxel)")
    tsdf_loss_voxels: str = ours(
        "atlas", "voxels L_TSDF averages over (the paper is silent): all (every voxel of the crop) | atlas "
        "(observed voxels and columns never observed along the vertical z axis, one mean, as Atlas's TSDFHead) | "
        "balanced (those two sets averaged apart, then summed with equal weight)")


@dataclass
class TSDFVolumeConfig(VolumeConfig, TSDFHeadConfig):
    """A grid and the head that regresses its TSDF: what a volumetric method's volume
    section holds at least (Atlas's `volume`; VolumeFusion's Stage2Config adds PosedConv)."""

    def __post_init__(self):
        if self.tsdf_loss_voxels not in TSDF_LOSS_VOXELS:
            raise ValueError(f"tsdf_loss_voxels must be one of {', '.join(TSDF_LOSS_VOXELS)}, got {self.tsdf_loss_voxels!r}")


LR_SCHEDULES = ("halve", "cosine")
PHOTOMETRIC = ("basic", "strong")  # TrainConfig.photometric


@dataclass
class TrainConfig:
    epochs: int = 100  # paper: Sec. 4.1
    lr: float = 1e-4  # paper: initial lr, Sec. 4.1 (the optimiser, Adam, is ours: the paper names none)
    lr_schedule: str = "halve"  # paper: halve once, at lr_halve_at (Sec. 4.1) | cosine: per step down to lr_min (ours)
    lr_halve_at: float = 0.5  # paper: halved after 50 of 100 epochs (fraction of epochs), Sec. 4.1
    lr_min: float = 1e-5  # ours: cosine: the last step's lr
    warmup_steps: int = 0  # ours: cosine: linear warm-up from 0 over this many steps
    ema_decay: float = 0.0  # ours: exponential moving average of the weights, evaluated and shipped; 0 = off
    augment: bool = False  # ours: colour / exposure jitter per image and neighbour-order swaps
    # ours: with augment, basic (exposure and colour balance, the shipped models) | strong (also
    # a tone curve, vignetting, blur and sensor noise: bench.training.data.camera_effects)
    photometric: str = "basic"
    # ours: lr multiplier of a pretrained 2D encoder's trainable part (feature_backbone efficientnet_lite0):
    # small steps keep what ImageNet taught it; 1 = the same lr as the rest
    encoder_lr_scale: float = 0.1
    precision: str = "auto"  # ours: auto | fp32 | bf16 | fp16 (methods.precision): auto = bf16 where it is fast
    batch_size: int = 1  # paper: one volume per GPU, supplement C
    seed: int = 0
    num_workers: int = 0
    train_scenes: int = 0  # 0 = every scene of the split
    val_every: int = 1
    val_samples: int = 0  # validate on this many evenly spaced samples of the val split; 0 = all
    checkpoint_minutes: float = 5.0  # last.pt is also written mid-epoch at this interval (0 = epoch ends only)
    grad_clip: float = 0.0
    frames_per_scene: int = 0  # 0 = all frames
    # warm start: a checkpoint whose matching tensors initialise the model (e.g. stage 1), or a
    # list of them applied in order (a later one overwrites: stage 2 of one, stage 1 of another); "" = none
    init: str | tuple[str, ...] = ""
    freeze: tuple[str, ...] = ()  # child modules kept as initialised, e.g. [stage1] (ours: stage 2 on a fixed stage 1)
    # ours: stage-1 triplets: index (n + stage1.neighbours over key frames, the shipped models) |
    # pose (every frame, neighbours as inference chooses them: real sequences at any frame rate)
    triplet_neighbours: str = "index"

    def __post_init__(self):
        import math

        from methods.precision import PRECISIONS

        def bad(msg):
            raise ValueError(msg)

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
        if self.photometric not in PHOTOMETRIC:
            bad(f"photometric must be one of {', '.join(PHOTOMETRIC)}, got {self.photometric!r}")
        if self.triplet_neighbours not in NEIGHBOUR_SELECTIONS:
            bad(f"triplet_neighbours must be one of {', '.join(NEIGHBOUR_SELECTIONS)}, got {self.triplet_neighbours!r}")
        for name in ("warmup_steps", "val_samples", "num_workers", "train_scenes", "frames_per_scene"):
            if getattr(self, name) < 0:
                bad(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.val_every < 1 or not math.isfinite(self.checkpoint_minutes) or self.checkpoint_minutes < 0:
            bad("val_every must be >= 1 and checkpoint_minutes a finite number >= 0")


def translate_train(train: dict) -> dict:
    """A saved `train` section in today's field names: `amp` (a CUDA-only switch) became
    `precision`."""
    if "amp" not in train:
        return train
    train = dict(train)
    amp = train.pop("amp")
    train.setdefault("precision", "fp16" if amp else "fp32")
    return train
