"""Stage-2 / Atlas training samples: a crop of a scene's GT TSDF and the reference frames
looking into it, each with its neighbours (supplement C: a 160 x 160 x 48 volume and 15
references + 30 neighbours per sample).

GT TSDF: the scene's own `gt_tsdf` when GT preparation attached one, else the one the
evaluation makes (bench.gt.fuse_gt_tsdf: Atlas's fusion of the GT depth up to 3 m, from
every frame of `Scene.reference` when the scene is a key-frame selection) at the config's
voxel size, so the target trained on is the one scored against. Crops are centred on a
random surface voxel; voxels of a crop outside the GT volume are unobserved (1).
Scenes whose world is not z-up are first turned upright (geometry.upright), as inference does.
A frame looks into a crop when the crop's centre projects inside its image, in front of it
and nearer than the volume's `depth_max`; the references are spread evenly over those, each
with the neighbours inference gives it (`stage1.scene_neighbours`: by pose, or by index) for
VolumeFusion, alone for Atlas (which reads no neighbour).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch.utils.data import Dataset

from bench.gt import GTConfig, fuse_gt_tsdf
from bench.training.data import SOURCE_KEY, stage1_sample
from geometry.camera import invert_pose, project_points, scale_intrinsics
from geometry.types import Scene, TSDFVolume
from geometry.upright import upright_scene
from methods.atlas import AtlasConfig
from methods.volumefusion.stage1 import scene_neighbours


def scene_gt_tsdf(scene: Scene, voxel_size: float, trunc_voxels: float) -> TSDFVolume:
    """The scene's GT TSDF at `voxel_size`: its attached one when it matches, else fused as
    the evaluation's GT (bench.gt.fuse_gt_tsdf, GTConfig's depth limit)."""
    gt = scene.gt_tsdf
    if gt is not None and abs(gt.voxel_size - voxel_size) < 1e-9:
        return gt
    fusion = dataclasses.replace(GTConfig().fusion, trunc_voxels=trunc_voxels)
    cfg = GTConfig(voxel_sizes=(float(voxel_size),), fusion=fusion)
    source = scene.reference if scene.reference is not None else scene
    return fuse_gt_tsdf(source, cfg)[float(voxel_size)]


def crop_tsdf(gt: TSDFVolume, start: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """X x Y x Z crop of gt.tsdf from voxel index `start` (may lie outside; filled with 1)."""
    out = np.ones(shape, np.float32)
    src_lo = np.maximum(start, 0)
    src_hi = np.minimum(start + np.asarray(shape), gt.shape)
    if np.any(src_hi <= src_lo):
        return out
    dst_lo = src_lo - start
    dst_hi = dst_lo + (src_hi - src_lo)
    out[dst_lo[0]:dst_hi[0], dst_lo[1]:dst_hi[1], dst_lo[2]:dst_hi[2]] = gt.tsdf[
        src_lo[0]:src_hi[0], src_lo[1]:src_hi[1], src_lo[2]:src_hi[2]
    ]
    return out


def sample_parts(cfg):
    """(image: FeatureConfig, volume: VolumeConfig, stereo: Stage1Config or None) of a
    VolumeFusionConfig (stage1, stage2: references with stage 1's neighbours) or an
    AtlasConfig (image, volume: references alone)."""
    if isinstance(cfg, AtlasConfig):
        return cfg.image, cfg.volume, None
    return cfg.stage1, cfg.stage2, cfg.stage1


def views_into(scene: Scene, point: np.ndarray, depth_max: float) -> list[int]:
    """Frames whose image holds `point` (world xyz) in front of the camera, nearer than depth_max."""
    h, w = scene.depth_hw
    out = []
    for i, T in enumerate(scene.poses):
        uv, z = project_points(point[None], scene.K_depth, invert_pose(T))
        if 0 < z[0] < depth_max and -0.5 <= uv[0, 0] < w - 0.5 and -0.5 <= uv[0, 1] < h - 0.5:
            out.append(i)
    return out


def spread(items: list[int], k: int) -> list[int]:
    """k items spread evenly over a list (all when it has at most k)."""
    if len(items) <= k:
        return list(items)
    idx = np.linspace(0, len(items) - 1, k).round().astype(int)
    return [items[i] for i in idx]


class VolumeDataset(Dataset):
    """`samples_per_scene` crops per scene; item i is the same sample whenever it is read
    in the same epoch (seeded by cfg.train.seed, i and, when `new_crops_each_epoch`, the
    epoch the training loop sets: the training split sees new crops every epoch, the
    validation split the same ones). cfg: VolumeFusionConfig or AtlasConfig (sample_parts).

    Items: images V x (1 + S) x 3 x H x W in [0, 1] (reference then neighbours); K V x 3 x 3
    at H x W; cam_to_world V x (1 + S) x 4 x 4 (float64); gt_depth V x h x w at the
    feature resolution; gt_tsdf X x Y x Z; grid_origin (3,) float64 (voxel (0, 0, 0)'s
    centre); voxel_size () float64; scene (its name) and refs (V,) the reference frames'
    indices. `cached((scene name, frame index))`, when set, names references whose stage-1
    outputs and GT depth a FrozenFrameCache holds: their frames are not read (zeros stand
    in for images and GT depth)."""

    def __init__(self, scenes: list[Scene], cfg, samples_per_scene: int = 4, seed_offset: int = 0,
                 new_crops_each_epoch: bool = False):
        self.cfg = cfg
        self.new_crops_each_epoch = new_crops_each_epoch
        self.epoch = 0
        self.samples_per_scene = samples_per_scene
        self.seed = cfg.train.seed + seed_offset
        self.cached = None
        self.image, self.volume, stereo = sample_parts(cfg)
        volume = self.volume
        turned, fused, nbrs = {}, {}, {}  # a scene listed twice (DataArgs.repeat) is turned and fused once
        for s in scenes:
            if id(s) not in turned:
                # in a z-up world, as inference runs them (methods.learned.reconstruct_upright):
                # crops, GT and PosedConv's camera rotations then mean what they mean on ScanNet
                u = turned[id(s)] = upright_scene(s)[0]
                fused[id(s)] = scene_gt_tsdf(u, volume.voxel_size, volume.trunc_voxels)
                nbrs[id(s)] = (scene_neighbours(u.poses, u.K_color, u.color_hw, stereo) if stereo is not None
                               else [[] for _ in range(len(u))])
        self.scene_sources = [s.meta.get(SOURCE_KEY) for s in scenes]
        self.gt = [fused[id(s)] for s in scenes]
        self.neighbours = [nbrs[id(s)] for s in scenes]
        self.scenes = [turned[id(s)] for s in scenes]
        self.surface = []
        for gt, scene in zip(self.gt, self.scenes):
            idx = np.argwhere((np.abs(gt.tsdf) < 0.5) & gt.observed)
            if len(idx) == 0:
                raise ValueError(f"scene {scene.name}: its GT TSDF has no surface voxel to centre a crop on")
            self.surface.append(idx)

    def __len__(self) -> int:
        return len(self.scenes) * self.samples_per_scene

    def scene_of_sample(self, i: int) -> int:
        return i // self.samples_per_scene

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        si = self.scene_of_sample(i)
        scene, gt, surface = self.scenes[si], self.gt[si], self.surface[si]
        image, volume = self.image, self.volume
        rng = np.random.default_rng([self.seed, self.epoch, i] if self.new_crops_each_epoch else [self.seed, i])
        shape = tuple(int(v) for v in volume.train_volume)
        views: list[int] = []
        for _ in range(20):  # a centre that some frame looks at (always true for surface voxels seen by GT)
            centre_idx = surface[rng.integers(len(surface))]
            centre = gt.origin + centre_idx * gt.voxel_size
            views = views_into(scene, centre, volume.depth_max)
            if views:
                break
        if not views:
            raise ValueError(f"scene {scene.name}: no frame looks into the training crop")
        refs = spread(views, volume.views_per_volume)
        start = centre_idx - np.asarray(shape) // 2
        tsdf = crop_tsdf(gt, start, shape)
        hw = (image.image_height, image.image_width)
        imgs, Ks, poses, depths = [], [], [], []
        for n in refs:
            nbrs = self.neighbours[si][n]
            if self._cached(scene.name, n):  # the cache holds its outputs and GT depth: no decoding
                h, w = hw[0] // image.feature_stride, hw[1] // image.feature_stride
                imgs.append(torch.zeros(1 + len(nbrs), 3, *hw))
                Ks.append(torch.from_numpy(scale_intrinsics(scene.K_color, scene.color_hw, hw).astype(np.float32)))
                depths.append(torch.zeros(h, w))
                poses.append(torch.from_numpy(np.stack([scene.poses[j] for j in [n] + nbrs])))
                continue
            ref, srcs = scene.frame(n), [scene.frame(j) for j in nbrs]
            sample = stage1_sample(ref, srcs, hw, image.feature_stride)
            imgs.append(torch.cat([sample["ref_img"][None], sample["src_imgs"]]))
            Ks.append(sample["K"])
            depths.append(sample["gt_depth"])
            poses.append(torch.from_numpy(np.stack([ref.cam_to_world] + [s.cam_to_world for s in srcs])))
        return {
            "images": torch.stack(imgs),
            "K": torch.stack(Ks),
            "cam_to_world": torch.stack(poses),
            "gt_depth": torch.stack(depths),
            "gt_tsdf": torch.from_numpy(tsdf),
            "grid_origin": torch.from_numpy(gt.origin + start * gt.voxel_size),
            "voxel_size": torch.tensor(gt.voxel_size, dtype=torch.float64),
            "scene": scene.name,
            "refs": torch.tensor(refs, dtype=torch.int64),
        }

    def _cached(self, scene: str, n: int) -> bool:
        return self.cached is not None and self.cached((scene, int(n)))


def batch_grid(batch: dict):
    """The VoxelGrid of a (collated, batch size 1) sample."""
    from methods.volumetric.grid import VoxelGrid

    origin = batch["grid_origin"].reshape(-1, 3)[0]
    vs = batch["voxel_size"].reshape(-1)[0]
    shape = tuple(batch["gt_tsdf"].shape[-3:])
    return VoxelGrid(tuple(float(x) for x in origin), float(vs), shape)


def bare_model(model) -> torch.nn.Module:
    """The model itself, or the module inside its DDP wrapper."""
    return model.module if hasattr(model, "module") else model


def model_dtype(model) -> torch.dtype:
    """The dtype the model (or the module inside its DDP wrapper) computes in."""
    return next(bare_model(model).parameters()).dtype


def unbatch(batch: dict) -> dict:
    """Drop the collate's leading batch dimension of 1 (a sample is one scene volume)."""
    b = batch["gt_tsdf"]
    if b.dim() == 4:
        if b.shape[0] != 1:
            raise ValueError(f"volume training (stage 2, atlas) takes train.batch_size = 1 volume per step, got {b.shape[0]}")
        return {k: v[0] for k, v in batch.items()}
    return batch
