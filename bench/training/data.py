"""Training data: scenes of a dataset split (and of the sources mixed in), and the
stage-1 triplet dataset over them.

Triplets are (n-1, n, n+1) of consecutive frames of a scene (more generally n + each of
`Stage1Config.neighbours`; `train.triplet_neighbours: index`), the frame spacing being the
dataset's key-frame spacing, and only references whose neighbours all exist are used; or
(`pose`) every frame with the neighbours stage-1 inference chooses by pose
(`stage1.scene_neighbours`), which gives a sequence at any frame rate (a real 30 Hz
recording) triplets at the trained baseline.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from bench.training import DataArgs
from geometry.camera import reproject_depth, scale_intrinsics
from geometry.types import Scene
from methods.volumefusion.stage1 import scene_neighbours

SOURCE_KEY = "training_source"  # Scene.meta: which source of a mixed split a scene came from

# "synthetic-memory": procedural rooms rendered in memory (no files; smoke tests, overfit
# runs). Train rooms use seeds 0, 1, ...; validation rooms seeds from this offset.
MEMORY_VAL_SEED = 1000
MEMORY_DEFAULT_FRAMES = 12


def open_scenes(data: DataArgs, split: str, hw: tuple[int, int]) -> list[Scene]:
    """The scenes of one split, frames capped by data.max_frames (0 = all) and scenes by
    data.scenes (0 = all). `hw` is only used by "synthetic-memory" (render size)."""
    if data.dataset == "synthetic-memory":
        from bench.synthetic import make_scene

        n = data.scenes or 1
        base = 0 if split == data.split_train else MEMORY_VAL_SEED
        frames = data.max_frames or MEMORY_DEFAULT_FRAMES
        return [make_scene(seed=base + i, n_frames=frames, hw=hw) for i in range(n)]
    from bench.datasets import open_dataset  # the harness's readers

    kwargs = {"split": split, "max_frames": data.max_frames or None, "key_frames": data.key_frames}
    if data.root is not None:
        kwargs["root"] = data.root
    if data.data_dir is not None:
        kwargs["data_dir"] = data.data_dir
    if data.extra.get("quick"):  # the synthetic benchmark's small quick variant
        kwargs["quick"] = True
    if data.synthetic_config is not None:
        kwargs["config"] = data.synthetic_config
    ds = open_dataset(data.dataset, **kwargs)
    names = list(ds.scene_names)
    if data.scenes:
        names = names[: data.scenes]
    return [ds.load_scene(name) for name in names]


def training_scenes(data: DataArgs, part: str, hw: tuple[int, int]) -> list[Scene]:
    """The scenes of `part` ("train" or "val") of `data` and of every source it mixes in
    (`DataArgs.mix`), each source's training scenes `repeat` times."""
    if part not in ("train", "val"):
        raise ValueError(f"part must be train or val, got {part!r}")
    out = []
    sources = [data, *data.mix]
    for source, label in zip(sources, source_labels(sources)):
        scenes = open_scenes(source, source.split_train if part == "train" else source.split_val, hw)
        if len(sources) > 1:
            for scene in scenes:
                scene.meta = {**scene.meta, SOURCE_KEY: label}  # a reader may share one meta dict
        out += scenes * (source.repeat if part == "train" else 1)
    return out


def source_labels(sources: list[DataArgs]) -> list[str]:
    """A short distinct name per data source, for the per-source validation columns of
    log.csv: the dataset, the synthetic config's stem where one is given
    (synthetic-wide), a count where two would still share a name (synthetic-2)."""
    names = [s.dataset + (f"-{Path(s.synthetic_config).stem}" if s.synthetic_config else "") for s in sources]
    return [n if names.count(n) == 1 else f"{n}-{names[:i + 1].count(n)}" for i, n in enumerate(names)]


def sample_sources(dataset) -> list[str] | None:
    """The source of each sample of a training dataset (a Subset of one too) drawn from a
    mixed split, or None where its scenes carry no source (one source, or a task's own
    dataset that does not say)."""
    if isinstance(dataset, torch.utils.data.Subset):
        inner = sample_sources(dataset.dataset)
        return None if inner is None else [inner[i] for i in dataset.indices]
    scene_of = getattr(dataset, "scene_of_sample", None)
    if scene_of is None:
        return None
    sources = [dataset.scene_sources[scene_of(i)] for i in range(len(dataset))]
    return None if any(s is None for s in sources) else sources


def ref_to_src_transforms(ref_cam_to_world: np.ndarray, src_cam_to_world: list[np.ndarray]) -> np.ndarray:
    """S x 4 x 4 float64: world_to_src @ ref_to_world for each neighbour."""
    return np.array([np.linalg.inv(T) @ ref_cam_to_world for T in src_cam_to_world], np.float64).reshape(-1, 4, 4)


def stage1_sample(ref, srcs, image_hw: tuple[int, int], stride: int) -> dict[str, torch.Tensor]:
    """One training sample from Frames: ref_img 3 x H x W and src_imgs S x 3 x H x W in
    [0, 1]; K 3 x 3 at H x W (the reference's; neighbours share the camera); ref_to_src
    S x 4 x 4; gt_depth h x w (m, the depth camera's map resampled by nearest into the
    feature-resolution colour camera)."""
    H, W = image_hw
    img, K = ref.color_at((H, W))
    imgs = [img] + [s.color_at((H, W))[0] for s in srcs]
    imgs = torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).float() / 255.0
    h, w = H // stride, W // stride
    K_feat = scale_intrinsics(K, (H, W), (h, w))
    if ref.depth is None:
        raise ValueError(f"frame {ref.frame_id} has no GT depth: stage 1 cannot be trained on it")
    gt = reproject_depth(ref.depth, ref.K_depth, K_feat, (h, w))
    T = ref_to_src_transforms(ref.cam_to_world, [s.cam_to_world for s in srcs])
    return {
        "ref_img": imgs[0],
        "src_imgs": imgs[1:],
        "K": torch.from_numpy(np.asarray(K, np.float32)),
        "ref_to_src": torch.from_numpy(T.astype(np.float32)),
        "gt_depth": torch.from_numpy(np.asarray(gt, np.float32)),
    }


# training augmentation (train.augment): each image's exposure gain is drawn from
# exp(N(0, EXPOSURE_LOG_STD)) (auto-exposure drifts between frames), each sample's
# colour balance per channel from 1 + U(-COLOUR_JITTER, COLOUR_JITTER)
EXPOSURE_LOG_STD = 0.15
COLOUR_JITTER = 0.08
# train.photometric strong: what real cameras add beyond that. One camera takes a sample's
# views, so its tone curve (gamma exp(U(-GAMMA_LOG_RANGE, +))) and its vignetting (brightness
# 1 - k r^2 at normalised radius r, k ~ U(0, VIGNETTE_MAX)) are drawn once a sample; motion
# and focus blur (a Gaussian of sigma U(BLUR_SIGMA) px, with probability BLUR_PROBABILITY) and
# sensor noise (std U(0, NOISE_MAX_STD), plus shot noise growing with the signal) once an image.
GAMMA_LOG_RANGE = 0.3
VIGNETTE_MAX = 0.4
BLUR_PROBABILITY = 0.3
BLUR_SIGMA = (0.3, 1.2)
NOISE_MAX_STD = 0.02


def _uniform(lo: float, hi: float, shape, generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(shape, generator=generator)


def jitter_colours(imgs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """V x 3 x H x W images in [0, 1] with a random exposure gain per image and one random
    colour balance for all, clamped to [0, 1]."""
    v = imgs.shape[0]
    gain = torch.exp(torch.randn(v, 1, 1, 1, generator=generator) * EXPOSURE_LOG_STD)
    balance = 1.0 + (torch.rand(1, 3, 1, 1, generator=generator) * 2 - 1) * COLOUR_JITTER
    return (imgs * gain * balance).clamp(0.0, 1.0)


def vignette(imgs: torch.Tensor, strength: float) -> torch.Tensor:
    """Brightness falling off as 1 - strength * r^2 (r = 1 at the image corners)."""
    h, w = imgs.shape[-2:]
    y = torch.linspace(-1.0, 1.0, h).view(h, 1)
    x = torch.linspace(-1.0, 1.0, w).view(1, w)
    return imgs * (1.0 - strength * (x * x + y * y) / 2.0)


def gaussian_blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """3 x H x W blurred by a separable Gaussian (replicated borders)."""
    radius = max(1, int(round(3 * sigma)))
    t = torch.arange(-radius, radius + 1, dtype=img.dtype)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    c = img.shape[0]
    x = torch.nn.functional.pad(img[None], (radius, radius, radius, radius), mode="replicate")
    x = torch.nn.functional.conv2d(x, k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    x = torch.nn.functional.conv2d(x, k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)
    return x[0]


def camera_effects(imgs: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """`train.photometric: strong` on V x 3 x H x W images in [0, 1] (before `jitter_colours`):
    one tone curve and vignetting for the sample, blur and sensor noise per image."""
    gamma = float(torch.exp(_uniform(-GAMMA_LOG_RANGE, GAMMA_LOG_RANGE, (), generator)))
    imgs = vignette(imgs.clamp(0.0, 1.0) ** gamma, float(_uniform(0.0, VIGNETTE_MAX, (), generator)))
    out = []
    for img in imgs:
        if float(torch.rand((), generator=generator)) < BLUR_PROBABILITY:
            img = gaussian_blur(img, float(_uniform(*BLUR_SIGMA, (), generator)))
        std = float(_uniform(0.0, NOISE_MAX_STD, (), generator))
        noise_std = torch.sqrt(std**2 + std * img.clamp(min=0.0))  # read noise + shot noise
        out.append(img + noise_std * torch.randn(img.shape, generator=generator))
    return torch.stack(out).clamp(0.0, 1.0)


def augment_sample(sample: dict[str, torch.Tensor], generator: torch.Generator,
                   photometric: str = "basic") -> dict[str, torch.Tensor]:
    """Colour jitter of all views (with `photometric` strong, after `camera_effects`) and,
    with probability 1/2, the neighbours in reverse order (the cost volume stacks them in
    order: the network must not learn which side comes first)."""
    imgs = torch.cat([sample["ref_img"][None], sample["src_imgs"]])
    if photometric == "strong":
        imgs = camera_effects(imgs, generator)
    imgs = jitter_colours(imgs, generator)
    sample = dict(sample, ref_img=imgs[0], src_imgs=imgs[1:])
    if torch.rand((), generator=generator) < 0.5:
        sample["src_imgs"] = sample["src_imgs"].flip(0)
        sample["ref_to_src"] = sample["ref_to_src"].flip(0)
    return sample


class TripletDataset(Dataset):
    """Reference-neighbour samples of `stage1_sample` over scenes (deterministic order:
    scene by scene, frame by frame). cfg: Stage1Config; augment: `augment_sample` on each
    item, drawn from (seed, epoch, item), so a resumed run draws what a straight one does
    (the training loop calls `set_epoch`)."""

    def __init__(self, scenes: list[Scene], cfg, augment: bool = False, seed: int = 0, neighbours: str = "index",
                 photometric: str = "basic"):
        self.scenes = scenes
        self.photometric = photometric
        self.scene_sources = [s.meta.get(SOURCE_KEY) for s in scenes]
        self.cfg = cfg
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        offsets = list(cfg.neighbours)
        self.items: list[tuple[int, int, list[int]]] = []
        for si, scene in enumerate(scenes):
            if neighbours == "pose":  # every frame a reference, its neighbours as inference picks them
                if len(scene) > len(offsets):
                    chosen = scene_neighbours(scene.poses, scene.K_color, scene.color_hw, cfg)
                    self.items += [(si, n, nbrs) for n, nbrs in enumerate(chosen)]
                continue
            for n in range(len(scene)):
                nbrs = [n + o for o in offsets]
                if all(0 <= i < len(scene) for i in nbrs):
                    self.items.append((si, n, nbrs))

    def __len__(self) -> int:
        return len(self.items)

    def scene_of_sample(self, i: int) -> int:
        return self.items[i][0]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        si, n, nbrs = self.items[i]
        scene = self.scenes[si]
        sample = stage1_sample(
            scene.frame(n), [scene.frame(j) for j in nbrs], (self.cfg.image_height, self.cfg.image_width),
            self.cfg.feature_stride,
        )
        if self.augment:
            g = torch.Generator().manual_seed((self.seed * 1_000_003 + self.epoch) * 10_000_019 + i)
            sample = augment_sample(sample, g, self.photometric)
        sample["index"] = torch.tensor([si, n])
        return sample
