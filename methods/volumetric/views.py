"""The views of a scene a volumetric network reads: every `stride`-th frame at the
network's input size."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from geometry.types import Scene


@dataclass
class Views:
    """The reference views of a scene at the network's input size: images V x 3 x H x W
    uint8 (a quarter of the float32 images' memory on a long capture; `image(i)` gives one in
    [0, 1]), K V x 3 x 3 at H x W (torch and numpy), cam_to_world V x 4 x 4 (float64)."""

    frame_ids: list[str]
    images: torch.Tensor
    K: torch.Tensor
    K_np: np.ndarray
    cam_to_world: torch.Tensor
    hw: tuple[int, int]

    def image(self, i: int) -> torch.Tensor:
        """View i as 1 x 3 x H x W float32 in [0, 1] on the views' device."""
        return self.images[i : i + 1].float().div_(255.0)


def load_views(scene: Scene, image, device: str, stride: int = 1, min_frames: int = 1, method: str = "the method") -> Views:
    """Every `stride`-th frame of `scene` at a FeatureConfig's (`image`) input size
    image_height x image_width; fewer than `min_frames` of them is an error naming `method`."""
    idx = list(range(0, len(scene), max(stride, 1)))
    if len(idx) < min_frames:
        raise ValueError(f"scene {scene.name}: {len(idx)} frames, {method} needs at least {min_frames}")
    hw = (image.image_height, image.image_width)
    imgs = torch.empty((len(idx), 3, *hw), dtype=torch.uint8)  # filled in place: no list of copies to stack
    pixels = imgs.numpy()
    Ks, poses, ids = [], [], []
    for n, i in enumerate(idx):
        f = scene.frame(i)
        img, K = f.color_at(hw)
        pixels[n] = np.asarray(img).transpose(2, 0, 1)  # copied into place (the reader's array may be read-only)
        Ks.append(K)
        poses.append(f.cam_to_world)
        ids.append(f.frame_id)
    K_np = np.stack(Ks)
    return Views(ids, imgs.to(device), torch.from_numpy(K_np).float().to(device), K_np,
                 torch.from_numpy(np.stack(poses)).to(device), hw)
