"""Training of the learned methods: one generic loop (`loop.Trainer`) and one task per
trainable network.

A task says how to build the model, its datasets and its loss; the loop does everything
else (seeding, Adam with the paper's lr halving, DDP, checkpoints, resume, validation,
the CSV log and the loss curves). Tasks are found by name in `TASKS`
("module:Class", imported on first use), e.g. `reconbench train --method volumefusion-stage1`.

The contract every task implements::

    class TrainTask(Protocol):
        name: str                                        # e.g. "volumefusion-stage1"
        def build_model(self, cfg) -> torch.nn.Module
        def build_datasets(self, cfg, data: DataArgs) -> tuple[Dataset, Dataset]
        def compute_loss(self, model, batch, cfg) -> tuple[torch.Tensor, dict[str, float]]

- `cfg` is the typed config (`methods.volumefusion.config.VolumeFusionConfig`).
- `build_datasets` returns (train, val) map-style datasets, deterministic given
  `cfg.train.seed`; items are dicts of tensors (the default collate stacks them).
- `compute_loss` receives the batch already moved to the model's device and returns the
  total loss (a scalar tensor to back-propagate) and its named parts as floats (the
  columns of `log.csv`). It must not call `backward`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import torch


@dataclass
class DataArgs:
    """Where the training data comes from.

    dataset: a name for `bench.datasets.open_dataset` ("synthetic", "scannet", ...);
    root: the dataset root (None for synthetic: its data_dir is used); split_train /
    split_val: split names; data_dir: where generated synthetic data lives (None = the
    package default); scenes: how many scenes per split (0 = all); max_frames: frames per
    scene (0 = all); extra: free-form options of a task; "quick": True selects the
    synthetic benchmark's quick variant.
    """

    dataset: str = "synthetic"
    root: str | Path | None = None
    split_train: str = "train"
    split_val: str = "val"
    data_dir: str | Path | None = None
    scenes: int = 0
    max_frames: int = 0
    extra: dict = field(default_factory=dict)


@runtime_checkable
class TrainTask(Protocol):
    name: str

    def build_model(self, cfg) -> torch.nn.Module: ...

    def build_datasets(self, cfg, data: DataArgs) -> tuple[torch.utils.data.Dataset, torch.utils.data.Dataset]: ...

    def compute_loss(self, model: torch.nn.Module, batch: dict, cfg) -> tuple[torch.Tensor, dict[str, float]]: ...


# task name -> "module:Class" (imported on first use)
TASKS: dict[str, str] = {
    "volumefusion-stage1": "bench.training.stage1_task:Stage1Task",
    "volumefusion": "bench.training.stage2_task:Stage2Task",
    "atlas": "bench.training.atlas_task:AtlasTask",
}


def get_task(name: str) -> TrainTask:
    """The task registered as `name`, instantiated."""
    if name not in TASKS:
        raise KeyError(f"unknown training task {name!r}; known: {', '.join(sorted(TASKS))}")
    module, _, cls = TASKS[name].partition(":")
    return getattr(importlib.import_module(module), cls)()


__all__ = ["DataArgs", "TrainTask", "TASKS", "get_task"]
