"""Training of the learned methods: one generic loop (`loop.Trainer`) and one task per
trainable network.

A task says how to build the model, its datasets and its loss; the loop does everything
else (seeding, Adam with one lr schedule of TrainConfig's, `halve` as the paper or
`cosine` as the shipped models, DDP, checkpoints, resume, validation, the CSV log and the
loss curves). Tasks are found by name through the method registry: a method declares the
tasks that train its checkpoints in `training_tasks` ({name: "module:Class"}, imported on
first use), so a plug-in method brings its own, e.g. `reconbench train --method
volumefusion-stage1` (declared by vf-stage1-tsdf).

The contract every task implements::

    class TrainTask(Protocol):
        name: str                                        # e.g. "volumefusion-stage1"
        config_cls: type                                 # its typed config (a dataclass)
        def build_model(self, cfg) -> torch.nn.Module
        def build_datasets(self, cfg, data: DataArgs) -> tuple[Dataset, Dataset]
        def compute_loss(self, model, batch, cfg) -> tuple[torch.Tensor, dict[str, float]]

- `cfg` is an instance of `config_cls` (VolumeFusionConfig, methods.atlas.AtlasConfig).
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
    synthetic benchmark's quick variant. synthetic_config: the generated synthetic
    benchmark's config file in place of the defaults (a path or a shipped name such as
    synthetic/wide.yaml; generated into its own folder, bench.synthetic.ensure_split). mix: more sources (each a DataArgs, e.g. real
    sequences beside the synthetic rooms) whose train and val scenes join this one's;
    repeat: this source's training scenes appear this many times (a small real source
    beside many synthetic rooms). key_frames: the frames kept, as `--key-frames` spells
    them ("0.1,15", "all", "default" = the dataset's default; None = every frame): stage 2
    and Atlas train on the key frames the benchmark gives them, their GT fused from every
    frame (`Scene.reference`).
    """

    dataset: str = "synthetic"
    root: str | Path | None = None
    split_train: str = "train"
    split_val: str = "val"
    data_dir: str | Path | None = None
    scenes: int = 0
    max_frames: int = 0
    synthetic_config: str | None = None
    extra: dict = field(default_factory=dict)
    mix: list["DataArgs"] = field(default_factory=list)
    repeat: int = 1
    key_frames: str | None = None

    @classmethod
    def from_mapping(cls, values: dict, where: str = "data") -> "DataArgs":
        """A DataArgs from a recipe's `data` mapping (its `mix` a list of such mappings)."""
        import dataclasses

        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        bad = sorted(set(values) - known)
        if bad:
            raise ValueError(f"{where}: unknown data key(s) {bad}; known: {sorted(known)}")
        mix = [cls.from_mapping(m, f"{where}.mix[{i}]") for i, m in enumerate(values.get("mix") or [])]
        out = cls(**{**values, "mix": mix})
        if out.repeat < 1:
            raise ValueError(f"{where}: repeat must be >= 1, got {out.repeat}")
        return out


@runtime_checkable
class TrainTask(Protocol):
    name: str
    config_cls: type

    def build_model(self, cfg) -> torch.nn.Module: ...

    def build_datasets(self, cfg, data: DataArgs) -> tuple[torch.utils.data.Dataset, torch.utils.data.Dataset]: ...

    def compute_loss(self, model: torch.nn.Module, batch: dict, cfg) -> tuple[torch.Tensor, dict[str, float]]: ...


def training_tasks() -> dict[str, str]:
    """Every training task the registered methods declare: name -> "module:Class". Two
    methods declaring one name with different classes is an error."""
    from methods.base import available_methods

    out: dict[str, str] = {}
    for method, cls in available_methods().items():
        for name, ref in getattr(cls, "training_tasks", {}).items() if isinstance(cls, type) else ():
            if out.get(name, ref) != ref:
                raise ValueError(f"training task {name!r} is declared twice: {out[name]} and {ref} ({method})")
            out[name] = ref
    return out


def get_task(name: str) -> TrainTask:
    """The task registered as `name`, instantiated."""
    tasks = training_tasks()
    if name not in tasks:
        raise KeyError(f"unknown training task {name!r}; known: {', '.join(sorted(tasks))}")
    module, _, cls = tasks[name].partition(":")
    return getattr(importlib.import_module(module), cls)()


__all__ = ["DataArgs", "TrainTask", "get_task", "training_tasks"]
