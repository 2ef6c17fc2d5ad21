"""Recipes: every shipped checkpoint's training as a file that `reconbench train` runs."""
import dataclasses
import json

import pytest

from bench.training import get_task, training_tasks
from bench.training.recipes import load_recipe, stage_config
from helpers import TINY_STAGE1
from methods.checkpoint import load_checkpoint
from methods.config import ConfigError, shipped_config_names, upgraded
from methods.learned import CHECKPOINT_DIR
from methods.volumefusion.config import translate_saved

RECIPES = [n for n in shipped_config_names() if n.startswith("recipes/")]
CHECKPOINTS = sorted(p.name for p in CHECKPOINT_DIR.glob("*.pt"))

# The fields of a shipped config that may differ from what its recipe produces, and why
# they cannot matter: train.init of a stage that starts from the stage before names where
# that stage's best.pt was when it was trained (copied to methods/checkpoints/), the recipe
# names where it trains it (OUT/<stage>/best.pt): the same weights. Older checkpoints'
# stage1.fusion_* are vf-stage1-tsdf's inference settings, not training ones
# (methods.volumefusion.config.translate_saved drops them). stage1.neighbour_selection and
# stage1.neighbour_rule choose stage 1's neighbours at inference (added after these were
# trained; their training triplets were consecutive key frames either way), so a checkpoint
# saved before them lacks them.
CANNOT_MATTER = {"train.init"}
INFERENCE_ONLY = ("stage1.neighbour_selection", "stage1.neighbour_rule.")
# training fields added after the shipped checkpoints were trained, with the value that does
# what their training did: a saved config without the field was trained so
# (a scratch 2D encoder; with no pretrained encoder its lr scale applies to nothing)
ADDED_SINCE = {"train.triplet_neighbours": "index", "stage1.feature_backbone": "scratch",
               "image.feature_backbone": "scratch", "train.encoder_lr_scale": 0.1,
               "train.photometric": "basic",  # exposure and colour balance only, as augment did then
               # the test-time surface rules (methods.volumetric.surface): no training reads them
               "stage2.min_views": 2, "stage2.surface_evidence_voxels": 2, "volume.min_views": 2}


def leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", list(v) if isinstance(v, tuple) else v


def test_every_shipped_checkpoint_has_one_recipe_and_every_recipe_one_checkpoint():
    made = sorted(load_recipe(n).checkpoint for n in RECIPES)
    assert made == CHECKPOINTS


@pytest.mark.parametrize("name", RECIPES)
def test_a_shipped_checkpoint_was_trained_with_what_its_recipe_produces(name, tmp_path):
    recipe = load_recipe(name)
    task = get_task(recipe.task)
    saved = load_checkpoint(CHECKPOINT_DIR / recipe.checkpoint, task=recipe.task)["config"]
    last = recipe.stages[-1]
    produced = dataclasses.asdict(stage_config(recipe, last, task.config_cls, tmp_path / "out"))
    want = dict(leaves(upgraded(task.config_cls, translate_saved(saved))))  # Atlas's old layout in its own
    got = dict(leaves(json.loads(json.dumps(produced))))
    differ = {k: (want.get(k), got.get(k)) for k in set(want) | set(got)
              if want.get(k) != got.get(k)
              and not (k not in want and (k.startswith(INFERENCE_ONLY) or ADDED_SINCE.get(k, want) == got.get(k)))}
    assert set(differ) <= CANNOT_MATTER, f"{name}: {differ}"
    if last.init_from:  # the one difference: where the stage before left its weights
        assert got["train.init"] == str(tmp_path / "out" / last.init_from / "best.pt")
        assert want["train.init"].startswith("methods/checkpoints/")
    else:
        assert "train.init" not in differ


def test_the_shipped_yaml_next_to_a_checkpoint_is_the_config_inside_it():
    import yaml

    for ckpt in CHECKPOINTS:
        inside = load_checkpoint(CHECKPOINT_DIR / ckpt)["config"]
        beside = yaml.safe_load((CHECKPOINT_DIR / ckpt.replace(".pt", "_config.yaml")).read_text())
        assert inside == beside, ckpt


def test_training_tasks_come_from_the_methods_that_declare_them():
    from methods.base import available_methods

    declared = {t: n for n, cls in available_methods().items() for t in getattr(cls, "training_tasks", {})}
    assert declared == {"volumefusion-stage1": "vf-stage1-tsdf", "volumefusion": "volumefusion", "atlas": "atlas"}
    assert set(training_tasks()) == set(declared)


def test_a_plug_in_method_brings_its_own_training_task():
    import bench.training as training
    from bench.training.stage1_task import Stage1Task
    from methods.base import Method, Reconstruction, registered_methods

    class Mine(Method):
        name = "mine"
        training_tasks = {"mine": "bench.training.stage1_task:Stage1Task"}

        def reconstruct(self, scene, progress=False):
            return Reconstruction()

    with registered_methods({"mine": Mine}, only=True):
        assert isinstance(training.get_task("mine"), Stage1Task)
        with pytest.raises(KeyError, match="unknown training task 'atlas'; known: mine"):
            training.get_task("atlas")


def test_a_bad_recipe_is_a_one_line_error_naming_the_file(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("task: volumefusion\nstages:\n  - name: a\n    init_from: b\n")
    with pytest.raises(ConfigError, match=f"{bad}: stage 1: init_from 'b' is not an earlier stage"):
        load_recipe(bad)
    bad.write_text("task: volumefusion\nstages:\n  - name: a\n    config: {train: {epochs: many}}\n")
    recipe = load_recipe(bad)
    with pytest.raises(ConfigError, match=f"{bad}: stage a.*train.epochs: expected int"):
        stage_config(recipe, recipe.stages[0], get_task("volumefusion").config_cls, tmp_path)


def test_train_runs_every_stage_of_a_recipe_in_order_each_from_the_one_before(tmp_path):
    from bench.cli import main
    from methods.checkpoint import load_checkpoint

    tiny = TINY_STAGE1 + ["train.epochs=1", "train.val_samples=0", "train.warmup_steps=0"]
    args = ["train", "--config", "recipes/vf_stage1_cpu.yaml", "--dataset", "synthetic-memory", "--scenes", "1",
            "--max-frames", "4", "--threads", "1", "--no-progress", "--out", str(tmp_path)]
    for item in tiny:
        args += ["--set", item]
    assert main(args) == 0
    stages = [s.name for s in load_recipe("recipes/vf_stage1_cpu.yaml").stages]
    for before, stage in zip([None] + stages, stages):
        cfg = load_checkpoint(tmp_path / stage / "best.pt")["config"]
        assert cfg["train"]["init"] == ("" if before is None else str(tmp_path / before / "best.pt"))
    # the command line's data (1 room, 4 frames: 2 triplets, 2 steps an epoch) over the first
    # stage's own (40 rooms, 30 frames)
    assert load_checkpoint(tmp_path / stages[0] / "last.pt")["step"] == 2
    # each stage's own settings, under the command line's
    first = load_checkpoint(tmp_path / stages[0] / "best.pt")["config"]["train"]
    last = load_checkpoint(tmp_path / stages[-1] / "best.pt")["config"]["train"]
    assert (first["lr"], first["lr_schedule"], last["lr"], last["lr_schedule"]) == (1e-3, "halve", 2e-4, "cosine")
    assert main(["train", "--config", "recipes/vf_stage1_cpu.yaml", "--method", "atlas", "--out", str(tmp_path)]) == 2


def test_max_steps_smokes_every_stage_and_a_stage_without_the_one_before_is_a_clear_error(tmp_path, capsys):
    from bench.cli import main

    tiny = TINY_STAGE1 + ["train.val_samples=0"]
    args = ["train", "--config", "recipes/vf_stage1_cpu.yaml", "--dataset", "synthetic-memory", "--scenes", "1",
            "--max-frames", "4", "--threads", "1", "--no-progress"]
    for item in tiny:
        args += ["--set", item]
    assert main(args + ["--max-steps", "1", "--out", str(tmp_path / "smoke")]) == 0  # one step a stage
    for stage in ("s96x128", "s192x256", "finetune"):
        assert load_checkpoint(tmp_path / "smoke" / stage / "last.pt")["step"] == 1
    capsys.readouterr()
    assert main(args + ["--stage", "finetune", "--out", str(tmp_path / "fresh")]) == 2
    assert f"starts from {tmp_path / 'fresh' / 's192x256' / 'best.pt'}, which is absent: run stage s192x256 first" in \
        " ".join(capsys.readouterr().err.split())


def test_every_data_key_of_a_recipe_stage_reaches_the_run_the_command_line_winning():
    import argparse

    from bench.commands.train import _data_args, add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    stage = {"dataset": "7scenes", "scenes": 3, "key_frames": "0.1,15", "repeat": 2,
             "mix": [{"dataset": "synthetic", "scenes": 4}]}
    data = _data_args(p.parse_args(["--out", "x"]), stage)
    assert (data.dataset, data.scenes, data.key_frames, data.repeat) == ("7scenes", 3, "0.1,15", 2)
    assert [(m.dataset, m.scenes) for m in data.mix] == [("synthetic", 4)]
    assert _data_args(p.parse_args(["--out", "x", "--scenes", "5", "--quick"]), stage).scenes == 5
    assert _data_args(p.parse_args(["--out", "x", "--quick"]), stage).extra == {"quick": True}
