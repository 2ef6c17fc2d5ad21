"""Typed configuration of VolumeFusion: its stages compose the shared parts of
methods.volumetric.config (FeatureConfig, TSDFVolumeConfig, TrainConfig) and add their own.

The defaults are the paper's settings, which the shipped volumefusion/paper.yaml names
(methods/configs/; tested equal): each stage field is `paper(value, the section that gives
it)` or `ours(value, the reason)` (readings of the paper: docs/paper-readings.md). The
shipped volumefusion/cpu.yaml shrinks them for two CPU cores.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from geometry.frame_selection import NeighbourRule
from methods.config import ours, paper
from methods.volumetric.config import (NEIGHBOUR_SELECTIONS, FeatureConfig, TrainConfig, TSDFVolumeConfig,
                                       translate_train)

__all__ = ["NEIGHBOUR_SELECTIONS", "Stage1Config", "Stage2Config", "TrainConfig", "VolumeFusionConfig",
           "saved_config", "translate_saved"]


@dataclass
class Stage1Config(FeatureConfig):
    """Stage 1: the input size and 2D extractor (FeatureConfig's fields) and the stereo."""

    depth_planes: int = paper(48, "D = 48, Sec. 3.1")
    z_min: float = paper(0.5, "z_min (m), plane d at z_min * D / d, Sec. 3.1")
    neighbours: tuple[int, ...] = paper((-1, 1), "views n-1 and n+1 beside the reference n, Sec. 3.1")
    neighbour_selection: str = ours(
        "pose", "how those len(neighbours) views are found: pose (by baseline, view angle and overlap, "
        "neighbour_rule; on key frames the paper's n-1 and n+1 are such frames) | index (n + offset). "
        "By pose the network sees the spacing it was trained at whatever the capture rate or stride")
    neighbour_rule: NeighbourRule = ours(
        factory=NeighbourRule, note="target baseline 0.1 m = the key-frame spacing of the training triplets "
        "(ScanNet's rule)")
    hourglass_channels: int = ours(32, "the cost-aggregation hourglass's width is not given; C")
    hourglass_stacks: int = ours(3, "stacked hourglass (PSMNet style), no count given")
    mask_threshold: float = ours(0.5, "Z^ = Z~ where M~ > threshold; the paper gives no value")
    alpha_depth: float = paper(1.0, "alpha, weight of L_Z, Sec. 3.4")
    beta_mask: float = paper(0.5, "beta, weight of L_M, Sec. 3.4")
    smooth_l1_beta: float = ours(1.0, "smooth L1 of L_Z (Sec. 3.1) has no threshold given: the usual 1.0")

    def __post_init__(self):
        if self.neighbour_selection not in NEIGHBOUR_SELECTIONS:
            raise ValueError(f"neighbour_selection must be one of {NEIGHBOUR_SELECTIONS}, got {self.neighbour_selection!r}")


@dataclass
class Stage2Config(TSDFVolumeConfig):
    """Stage 2: the grid and the TSDF head (TSDFVolumeConfig's fields), PosedConv and the
    depth embedding."""

    kernel_size: int = ours(3, "w, odd (Sec. 3.3 gives no value); 3 as a plain 3D conv")
    rotation: str = paper("discrete", "discrete (Sec. 3.3, supplement D) | interp | none (Rot interp / 3D Conv "
                          "ablations)")
    use_depth: bool = paper(True, "depth embedding channel, Sec. 3.2 (ablation: without depth)")
    use_mask: bool = paper(True, "embed masked depth Z^, Sec. 3.2 (ablation: without overlap mask embeds Z~)")
    depth_splat: str = paper("hard", "hard count, +1 per voxel hit, Sec. 3.2 | trilinear (ours, an option)")
    surface_evidence_voxels: int = ours(
        2, "test time: a surface only within this many voxels of a voxel stage 1's embedded depth hits "
        "(methods.volumetric.surface); -1 = anywhere the views observe")
    view_mean: str = ours("observed", "mean over views: observed (views whose frustum holds the voxel, as Atlas) | "
                          "all (N, Sec. 3.2 literally)")


@dataclass
class VolumeFusionConfig:
    stage1: Stage1Config = field(default_factory=Stage1Config)
    stage2: Stage2Config = field(default_factory=Stage2Config)
    train: TrainConfig = field(default_factory=TrainConfig)


# Stage1Config fields of older checkpoints that belong to vf-stage1-tsdf's fusion
# (methods.volumefusion.stage1_tsdf translates them): no network reads them
LEGACY_STAGE1_PREFIX = "fusion_"


def translate_saved(saved: dict) -> dict:
    """A checkpoint's saved config dict in today's field names: `train.amp` (a CUDA-only
    switch) became `train.precision`; `stage1.fusion_*` left Stage1Config for
    vf-stage1-tsdf's own config and are dropped here."""
    saved = dict(saved)
    if isinstance(saved.get("train"), dict):
        saved["train"] = translate_train(saved["train"])
    if isinstance(saved.get("stage1"), dict):
        saved["stage1"] = {k: v for k, v in saved["stage1"].items() if not k.startswith(LEGACY_STAGE1_PREFIX)}
    return saved


def saved_config(saved: dict, where: str, cls=None):
    """The config (`cls`, default VolumeFusionConfig) a checkpoint was trained with, from
    its saved dict (translate_saved: older checkpoints still load)."""
    from methods.config import from_dict

    return from_dict(cls or VolumeFusionConfig, translate_saved(saved), where=where)
