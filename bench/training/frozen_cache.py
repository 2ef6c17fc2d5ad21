"""Outputs of a frozen 2D stage, computed once per frame and reused by every later crop.

Stage 2 and Atlas train on a fixed stage 1 (`train.freeze`): its outputs for a frame
never change, yet each training crop would recompute them for its references and
neighbours (and decode their images). `FrozenFrameCache` keeps them per (scene, frame);
each frame is computed alone (batch 1), so a cached value equals a recomputed one and a
resumed run sees what a straight one saw.
"""
from __future__ import annotations

from typing import Callable

import torch


class FrozenFrameCache:
    """(scene name, frame index) -> dict of CPU tensors, filled on first use."""

    def __init__(self):
        self._store: dict[tuple[str, int], dict[str, torch.Tensor]] = {}

    def __contains__(self, key: tuple[str, int]) -> bool:
        return key in self._store

    def __len__(self) -> int:
        return len(self._store)

    def gather(self, scene: str, frames: list[int], compute: Callable[[int], dict[str, torch.Tensor]],
               device: torch.device) -> dict[str, torch.Tensor]:
        """The outputs of `frames`, stacked along a new first axis, on `device`.
        compute(i): the outputs of the i-th of `frames` (batch 1, leading axis 1)."""
        rows = []
        for i, n in enumerate(frames):
            key = (scene, int(n))
            if key not in self._store:
                with torch.no_grad():
                    self._store[key] = {k: v[0].detach().float().cpu() for k, v in compute(i).items()}
            rows.append(self._store[key])
        return {k: torch.stack([r[k] for r in rows]).to(device) for k in rows[0]}


def frozen(model: torch.nn.Module, name: str) -> bool:
    """Whether child module `name` of `model` (or of its DDP wrapper's module) is frozen."""
    from bench.training.volume_data import bare_model

    child = getattr(bare_model(model), name, None)
    return child is not None and not any(p.requires_grad for p in child.parameters())
