"""Plane-sweep depth maps of a whole scene: one sweep per reference frame, then the
geometric-consistency pass against the neighbours' depth maps."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from geometry.types import Scene
from methods.stereo.zncc import (
    StereoConfig,
    consistency_count,
    select_neighbours,
    sweep_reference,
    to_gray,
)


class _GrayCache:
    """Frames as 1 x H x W grey tensors at the stereo resolution, read once each."""

    def __init__(self, scene: Scene, hw: tuple[int, int], device: str):
        self.scene, self.hw, self.device = scene, hw, device
        self.images: dict[int, torch.Tensor] = {}
        self.K: np.ndarray | None = None

    def __getitem__(self, i: int) -> torch.Tensor:
        if i not in self.images:
            color, K = self.scene.frame(i).color_at(self.hw)
            if self.K is None:
                self.K = K
            elif not np.allclose(K, self.K, atol=1e-6):
                raise ValueError(f"scene {self.scene.name}: frame {self.scene.frame_ids[i]} has other intrinsics; "
                                 "plane-sweep stereo needs one camera")
            self.images[i] = to_gray(color).to(self.device)
        return self.images[i]


def scene_depth_maps(
    scene: Scene,
    cfg: StereoConfig,
    device: str = "cpu",
    references: Sequence[int] | None = None,
    progress: bool = False,
) -> tuple[dict[int, np.ndarray], np.ndarray, dict]:
    """Plane-sweep depth of the reference frames (default: all) of a scene.

    Returns (depths: frame index -> H x W float32 metres (0 = invalid), K: 3 x 3 at the
    stereo resolution (cfg.height x cfg.width), info: counts worth recording)."""
    hw = (cfg.height, cfg.width)
    refs = list(range(len(scene))) if references is None else list(references)
    images = _GrayCache(scene, hw, device)
    neighbours = {i: select_neighbours(scene.poses, i, cfg) for i in refs}
    raw: dict[int, torch.Tensor] = {}
    with torch.no_grad():
        for i in tqdm(refs, desc=f"plane sweep {scene.name}", disable=not progress, leave=False):
            ref = images[i]
            K = torch.from_numpy(images.K)  # set by the first image read
            nb = neighbours[i]
            depth, _ = sweep_reference(ref, K, scene.poses[i], [images[j] for j in nb], [scene.poses[j] for j in nb], cfg)
            raw[i] = depth
        out = {}
        if cfg.geometric_check:
            for i in refs:
                nb = [j for j in neighbours[i] if j in raw]
                if not nb:
                    out[i] = torch.zeros_like(raw[i])
                    continue
                count = consistency_count(raw[i], K, scene.poses[i], [raw[j] for j in nb], [scene.poses[j] for j in nb], cfg)
                out[i] = torch.where(count >= cfg.min_consistent, raw[i], torch.zeros_like(raw[i]))
        else:
            out = raw
    depths = {i: d.cpu().numpy().astype(np.float32) for i, d in out.items()}
    info = {
        "stereo_frames": len(refs),
        "frames_without_neighbours": sum(1 for i in refs if not neighbours[i]),
        "valid_fraction_raw": float(np.mean([(raw[i] > 0).float().mean().item() for i in refs])) if refs else 0.0,
        "valid_fraction": float(np.mean([(d > 0).mean() for d in depths.values()])) if depths else 0.0,
    }
    K = images.K if images.K is not None else np.eye(3)
    return depths, K, info
