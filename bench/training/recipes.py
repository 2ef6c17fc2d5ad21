"""Training recipes: how a shipped checkpoint was trained, as one YAML file that
`reconbench train --config recipes/NAME.yaml --out OUT` runs again.

A recipe is one file per checkpoint holding a list of stages (a checkpoint that took
several runs, e.g. a warm start then a fine-tune, keeps them together and in order; a
reader sees the whole history in one place):

    task: volumefusion-stage1          # the training task (declared by a registered method)
    checkpoint: vf_stage1_cpu.pt       # what the last stage's best.pt became (methods/checkpoints/)
    extends: recipes/other.yaml        # optional: that recipe's stages, with `config` below merged into each
    config: {...}                      # optional, with extends
    stages:
      - name: s96x128                  # OUT/<name>/ when the recipe has several stages, else OUT/
        base: volumefusion/cpu.yaml    # the config file the stage starts from (a shipped name or a path)
        data: {scenes: 40, max_frames: 30}   # DataArgs fields (what `--scenes`, `--max-frames` set;
                                       # `mix: [{dataset: 7scenes, root: ..., split_train: ...}]` adds sources)
        init_from: s96x128             # optional: train.init = that earlier stage's best.pt
        config: {train: {epochs: 4}}   # merged over base (the `--set` chain of the command line)

Each stage's config is the task's config class's defaults < base < config < the command
line's `--set`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from bench.training import DataArgs
from methods.config import ConfigError, load_config, merge_config, read_config_file, resolve_config_path

RECIPE_KEYS = {"task", "checkpoint", "extends", "config", "stages"}
STAGE_KEYS = {"name", "base", "data", "init_from", "config"}
DATA_KEYS = {f.name for f in dataclasses.fields(DataArgs)} - {"extra"}  # a stage's `data`: DataArgs' fields


@dataclass
class Stage:
    name: str
    base: str | None
    config: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
    init_from: str | None = None


@dataclass
class Recipe:
    path: str
    task: str
    checkpoint: str | None
    stages: list[Stage]

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise ConfigError(f"{self.path}: no stage {name!r}; its stages: {', '.join(s.name for s in self.stages)}")

    def stage_out(self, out: str | Path, stage: Stage) -> Path:
        """Where `stage` writes: OUT itself for a one-stage recipe, else OUT/<stage name>."""
        return Path(out) if len(self.stages) == 1 else Path(out) / stage.name


def is_recipe(path) -> bool:
    """Whether the config file at `path` is a recipe (has `stages`)."""
    try:
        return "stages" in read_config_file(path)
    except ConfigError:
        return False


def _mapping(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return value


def load_recipe(path) -> Recipe:
    """The recipe at `path` (a path, or a shipped config's name like 'recipes/atlas_cpu.yaml')."""
    where = str(resolve_config_path(path))
    raw = read_config_file(path)
    unknown = sorted(set(raw) - RECIPE_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown recipe key(s) {unknown}; known: {sorted(RECIPE_KEYS)}")
    if "extends" in raw:
        parent = load_recipe(raw["extends"])
        if raw.get("stages"):
            raise ConfigError(f"{where}: a recipe that extends another takes `config`, not `stages`")
        extra = _mapping(raw.get("config"), f"{where}: config")
        stages = [Stage(s.name, s.base, merge_config(s.config, extra), dict(s.data), s.init_from) for s in parent.stages]
        return Recipe(where, raw.get("task", parent.task), raw.get("checkpoint"), stages)
    if "config" in raw:
        raise ConfigError(f"{where}: `config` at the top level goes with `extends`; a stage's config goes in the stage")
    if not isinstance(raw.get("task"), str):
        raise ConfigError(f"{where}: `task` (the training task's name) is missing")
    items = raw.get("stages")
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{where}: `stages` must be a non-empty list")
    stages: list[Stage] = []
    for i, item in enumerate(items):
        at = f"{where}: stage {i + 1}"
        item = _mapping(item, at)
        unknown = sorted(set(item) - STAGE_KEYS)
        if unknown:
            raise ConfigError(f"{at}: unknown key(s) {unknown}; known: {sorted(STAGE_KEYS)}")
        name = item.get("name")
        if not isinstance(name, str) or not name or "/" in name:
            raise ConfigError(f"{at}: `name` must be a folder name, got {name!r}")
        if any(s.name == name for s in stages):
            raise ConfigError(f"{at}: stage name {name!r} is used twice")
        init_from = item.get("init_from")
        if init_from is not None and not any(s.name == init_from for s in stages):
            raise ConfigError(f"{at}: init_from {init_from!r} is not an earlier stage")
        data = _mapping(item.get("data"), f"{at}: data")
        bad = sorted(set(data) - DATA_KEYS)
        if bad:
            raise ConfigError(f"{at}: unknown data key(s) {bad}; known: {sorted(DATA_KEYS)}")
        stages.append(Stage(name, item.get("base"), _mapping(item.get("config"), f"{at}: config"), data, init_from))
    return Recipe(where, raw["task"], raw.get("checkpoint"), stages)


def stage_config(recipe: Recipe, stage: Stage, cls, out: str | Path, overrides=()):
    """The `cls` config `stage` trains with: cls's defaults < its base < its config <
    `overrides`; train.init = the best.pt of its init_from stage under `out`."""
    data = read_config_file(stage.base) if stage.base else {}
    data = merge_config(data, stage.config)
    if stage.init_from:
        init = recipe.stage_out(out, recipe.stage(stage.init_from)) / "best.pt"
        data = merge_config(data, {"train": {"init": str(init)}})
    return load_config(cls, data, overrides, where=f"{recipe.path}: stage {stage.name}")
