"""Plane-sweep depth maps of a whole scene: one sweep per reference frame, then the
geometric-consistency pass against the neighbours' depth maps."""
from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from geometry.types import Scene
from methods.base import REUSED_SECONDS
from methods.stereo.zncc import (
    StereoConfig,
    consistency_count,
    select_neighbours,
    sweep_reference,
    to_gray,
)


class _GrayCache:
    """Frames as 1 x H x W grey tensors at the stereo resolution, read once each and held
    only while a later reference still needs them (`release`)."""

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

    def release(self, last_use: dict[int, int], step: int) -> None:
        """Drop the images no step after `step` uses."""
        for i in [i for i in self.images if last_use[i] <= step]:
            del self.images[i]


def _last_use(refs: Sequence[int], neighbours: dict[int, list[int]]) -> dict[int, int]:
    """Frame -> the last step (position in refs) that needs it, as the reference or a neighbour."""
    last = {}
    for step, i in enumerate(refs):
        for j in (i, *neighbours[i]):
            last[j] = step
    return last


def scene_depth_maps(
    scene: Scene,
    cfg: StereoConfig,
    device: str = "cpu",
    references: Sequence[int] | None = None,
    progress: bool = False,
) -> tuple[dict[int, np.ndarray], np.ndarray, dict]:
    """Plane-sweep depth of the reference frames (default: all) of a scene.

    Returns (depths: frame index -> H x W float32 metres (0 = invalid), K: 3 x 3 at the
    stereo resolution (cfg.height x cfg.width), info: counts worth recording). Memory
    stays flat in the frame count beyond the depth maps returned: an image or raw depth
    map is held only while a later reference still needs it.

    The sweep is computed once a scene object for each (cfg, device, references) and kept
    in `scene.derived`: planesweep-tsdf and COLMAP's CPU stereo run the same sweep on the
    same frames. A caller given a kept sweep gets copies, and `info[REUSED_SECONDS]` says
    what computing it took (the runner counts it in that method's seconds too)."""
    refs = list(range(len(scene))) if references is None else list(references)
    key = ("plane sweep", dataclasses.astuple(cfg), str(device), tuple(refs))
    kept = scene.derived.get(key)
    if kept is not None:
        depths, K, info, seconds = kept
        return ({i: d.copy() for i, d in depths.items()}, K.copy(),
                {**info, "stereo_reused": True, REUSED_SECONDS: seconds})
    start = time.perf_counter()
    depths, K, info = _sweep_scene(scene, cfg, device, refs, progress)
    scene.derived[key] = ({i: d.copy() for i, d in depths.items()}, K.copy(), dict(info), time.perf_counter() - start)
    return depths, K, info


def _sweep_scene(scene: Scene, cfg: StereoConfig, device: str, refs: list[int],
                 progress: bool) -> tuple[dict[int, np.ndarray], np.ndarray, dict]:
    hw = (cfg.height, cfg.width)
    images = _GrayCache(scene, hw, device)
    neighbours = {i: select_neighbours(scene.poses, i, cfg) for i in refs}
    last_image = _last_use(refs, neighbours)
    raw: dict[int, torch.Tensor] = {}
    raw_valid = []
    with torch.no_grad():
        for step, i in enumerate(tqdm(refs, desc=f"plane sweep {scene.name}", disable=not progress, leave=False)):
            ref = images[i]
            K = torch.from_numpy(images.K)  # set by the first image read
            nb = neighbours[i]
            depth, _ = sweep_reference(ref, K, scene.poses[i], [images[j] for j in nb], [scene.poses[j] for j in nb], cfg)
            raw[i] = depth
            raw_valid.append((depth > 0).float().mean().item())
            images.release(last_image, step)
        depths = _checked_depths(raw, refs, neighbours, K, scene.poses, cfg) if cfg.geometric_check else {
            i: raw.pop(i).cpu().numpy().astype(np.float32) for i in refs}
    info = {
        "stereo_frames": len(refs),
        "frames_without_neighbours": sum(1 for i in refs if not neighbours[i]),
        "valid_fraction_raw": float(np.mean(raw_valid)) if refs else 0.0,
        "valid_fraction": float(np.mean([(d > 0).mean() for d in depths.values()])) if depths else 0.0,
    }
    K = images.K if images.K is not None else np.eye(3)
    return depths, K, info


def _checked_depths(raw: dict[int, torch.Tensor], refs: list[int], neighbours: dict[int, list[int]], K: torch.Tensor,
                    poses: np.ndarray, cfg: StereoConfig) -> dict[int, np.ndarray]:
    """The geometric-consistency pass: each raw depth kept where cfg.min_consistent of its
    swept neighbours confirm it, as float32 numpy; `raw` is emptied as it goes (a map
    leaves once no later reference needs it)."""
    kept = {i: [j for j in neighbours[i] if j in raw] for i in refs}
    last_raw = _last_use(refs, kept)
    depths = {}
    for step, i in enumerate(refs):
        nb = kept[i]
        if nb:
            count = consistency_count(raw[i], K, poses[i], [raw[j] for j in nb], [poses[j] for j in nb], cfg)
            checked = torch.where(count >= cfg.min_consistent, raw[i], torch.zeros_like(raw[i]))
        else:
            checked = torch.zeros_like(raw[i])
        depths[i] = checked.cpu().numpy().astype(np.float32)
        for j in [j for j in raw if last_raw[j] <= step]:
            del raw[j]
    return depths
