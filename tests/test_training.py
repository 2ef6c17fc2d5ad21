"""The shared training loop: seeded, exact resume, lr halving, files written, clear errors."""
import csv
import math

import pytest
import torch
import yaml

from methods.config import load_config
from bench.training import DataArgs, TrainTask, get_task
from bench.training.loop import Trainer, lr_at_epoch
from methods.checkpoint import CheckpointError, load_checkpoint
from helpers import TINY_STAGE1 as TINY
from methods.volumefusion.config import VolumeFusionConfig

DATA = DataArgs(dataset="synthetic-memory", scenes=1, max_frames=4)  # 2 triplets per split


def _train(out, max_steps=0, resume=False, extra=()):
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + list(extra))
    trainer = Trainer(get_task("volumefusion-stage1"), cfg, DATA, out, resume=resume, max_steps=max_steps,
                      progress=False)
    return trainer.run()


def _log(out):
    with open(out / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_stage1_task_follows_the_train_task_protocol():
    assert isinstance(get_task("volumefusion-stage1"), TrainTask)
    with pytest.raises(KeyError, match="unknown training task"):
        get_task("nope")


def test_same_seed_gives_the_same_loss_at_step_k(tmp_path):
    a = _train(tmp_path / "a", max_steps=3)
    b = _train(tmp_path / "b", max_steps=3)
    assert a["steps"] == b["steps"] == 3
    assert [r["train_loss"] for r in _log(tmp_path / "a")] == [r["train_loss"] for r in _log(tmp_path / "b")]
    assert a["digest"] == b["digest"]
    c = _train(tmp_path / "c", max_steps=3, extra=["train.seed=1"])
    assert c["digest"] != a["digest"]


def test_resume_mid_epoch_continues_exactly(tmp_path):
    straight = _train(tmp_path / "s", max_steps=3)
    _train(tmp_path / "r", max_steps=1)  # stops inside the first epoch (2 batches each)
    assert load_checkpoint(tmp_path / "r" / "last.pt")["batch_in_epoch"] == 1
    resumed = _train(tmp_path / "r", max_steps=3, resume=True)
    assert resumed["steps"] == 3 and resumed["digest"] == straight["digest"]


def test_run_writes_checkpoints_log_config_and_curves_and_halves_lr(tmp_path):
    out = tmp_path / "run"
    summary = _train(out, extra=["train.epochs=2"])
    assert summary["steps"] == 4 and summary["epochs_done"] == 2
    rows = _log(out)
    assert [float(r["epoch"]) for r in rows] == [1.0, 2.0]
    assert [float(r["lr"]) for r in rows] == [1e-3, 5e-4]  # cpu.yaml lr, halved after half the epochs
    for key in ("train_loss", "train_loss_depth", "train_loss_mask", "val_loss", "val_loss_mask", "samples_per_s"):
        assert math.isfinite(float(rows[-1][key])), key
    ck = load_checkpoint(out / "last.pt", task="volumefusion-stage1")
    assert ck["epoch"] == 2 and ck["step"] == 4 and ck["config"]["stage1"]["depth_planes"] == 8
    # stage 1's best.pt is chosen by validation depth accuracy, not by the loss
    assert load_checkpoint(out / "best.pt")["best_val"] == min(float(r["val_abs_rel"]) for r in rows)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["stage1"]["image_height"] == 32 and cfg["train"]["epochs"] == 2
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_lr_schedule_of_the_paper():
    cfg = load_config(VolumeFusionConfig, "volumefusion/paper.yaml")
    assert lr_at_epoch(cfg, 0) == 1e-4 and lr_at_epoch(cfg, 49) == 1e-4
    assert lr_at_epoch(cfg, 50) == 5e-5 and lr_at_epoch(cfg, 99) == 5e-5


def test_resume_with_a_config_that_does_not_fit_is_a_clear_error(tmp_path):
    _train(tmp_path / "x", max_steps=1)
    with pytest.raises(CheckpointError, match=r"last.pt does not fit the config: stage1.depth_planes: checkpoint 8, config 16"):
        _train(tmp_path / "x", max_steps=2, resume=True, extra=["stage1.depth_planes=16"])


def test_train_command_line(tmp_path, capsys):
    from bench.cli import main

    args = ["train", "--method", "volumefusion-stage1", "--dataset", "synthetic-memory", "--scenes", "1",
            "--max-frames", "4", "--out", str(tmp_path / "cli"), "--max-steps", "1", "--no-progress", "--threads", "1"]
    for s in TINY:
        args += ["--set", s]
    assert main(args) == 0
    assert (tmp_path / "cli" / "last.pt").is_file()
    # a bad override is a one-line error, no traceback
    assert main(args + ["--set", "stage1.nope=1"]) == 2
    assert "unknown field(s) ['nope']" in capsys.readouterr().err


def test_training_reads_a_synthetic_split_written_on_disk(tmp_path):
    """The real reader path: colour 64 x 96 and depth 32 x 48 (its own K), ScanNet layout."""
    from bench.synthetic import SyntheticConfig, generate_split

    scfg = SyntheticConfig(train_scenes=1, val_scenes=1, test_scenes=0, frames=4, color_hw=(64, 96),
                           depth_hw=(32, 48), gt_ray_hw=(16, 24))
    for split in ("train", "val"):
        generate_split(tmp_path / "synth", split, scfg, progress=False)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    task = get_task("volumefusion-stage1")
    train, val = task.build_datasets(cfg, DataArgs(dataset="synthetic", root=tmp_path / "synth"))
    assert len(train) == len(val) == 2  # 4 frames: references 1 and 2
    s = train[0]
    assert s["ref_img"].shape == (3, 32, 48) and s["src_imgs"].shape == (2, 3, 32, 48)
    assert s["gt_depth"].shape == (8, 12) and float((s["gt_depth"] > 0).float().mean()) > 0.9
    # ref_to_src maps the reference camera centre to the neighbour's position seen from it
    assert float(s["ref_to_src"][0, :3, 3].norm()) > 0.01
    torch.set_num_threads(1)
    summary = Trainer(task, cfg, DataArgs(dataset="synthetic", root=tmp_path / "synth"), tmp_path / "out",
                      max_steps=2, progress=False).run()
    assert summary["steps"] == 2 and math.isfinite(summary["val_loss"])


def test_warm_start_copies_stage1_weights_into_volumefusion_and_the_backbone_into_atlas(tmp_path):
    from methods.checkpoint import load_matching_state, save_checkpoint
    from methods.atlas import AtlasNet
    from methods.volumefusion.model import VolumeFusionNet
    from methods.volumefusion.stage1 import Stage1Net

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(5)
    s1 = Stage1Net(cfg.stage1)
    path = save_checkpoint(tmp_path / "s1.pt", task="volumefusion-stage1", config={}, model=s1.state_dict())
    state = load_checkpoint(path)["model"]
    torch.manual_seed(6)
    vf = VolumeFusionNet(cfg)
    n, prefix = load_matching_state(vf, state, path)
    assert (n, prefix) == (len(s1.state_dict()), "stage1.")
    for k, v in s1.state_dict().items():
        assert torch.equal(vf.state_dict()["stage1." + k], v)
    atlas = AtlasNet(load_config(get_task("atlas").config_cls, "volumefusion/cpu.yaml", TINY))  # read in Atlas's layout
    n, prefix = load_matching_state(atlas, state, path)
    feats = {k: v for k, v in s1.state_dict().items() if k.startswith("features.")}
    assert prefix == "" and n == len(feats) > 0
    for k, v in feats.items():
        assert torch.equal(atlas.state_dict()[k], v)
    with pytest.raises(CheckpointError, match="none of its tensors"):
        load_matching_state(torch.nn.Linear(2, 2), state, path)


def test_train_init_warm_starts_the_run_and_is_recorded_in_its_config(tmp_path):
    _train(tmp_path / "a", max_steps=1)
    src = load_checkpoint(tmp_path / "a" / "last.pt")["model"]
    _train(tmp_path / "b", max_steps=1, extra=[f"train.init={tmp_path / 'a' / 'last.pt'}"])
    # the saved config says where the weights came from; with lr 0 they stay where they start
    saved = yaml.safe_load((tmp_path / "b" / "config.yaml").read_text())
    assert saved["train"]["init"] == str(tmp_path / "a" / "last.pt")
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + [f"train.init={tmp_path / 'a' / 'last.pt'}",
                                                                          "train.lr=0"])
    Trainer(get_task("volumefusion-stage1"), cfg, DATA, tmp_path / "c", max_steps=1, progress=False).run()
    after = load_checkpoint(tmp_path / "c" / "last.pt")["model"]
    assert all(torch.equal(after[k], v) for k, v in src.items())  # lr 0: still exactly the initial weights



def test_train_init_applies_a_list_of_checkpoints_in_order_a_later_one_overwriting(tmp_path):
    _train(tmp_path / "a", max_steps=1)
    _train(tmp_path / "b", max_steps=1, extra=["train.seed=1"])  # other initial weights
    a, b = (load_checkpoint(tmp_path / n / "last.pt")["model"] for n in "ab")
    assert any(not torch.equal(a[k], b[k]) for k in a)
    for order, want in (("a,b", b), ("b,a", a)):
        paths = [str(tmp_path / n / "last.pt") for n in order.split(",")]
        cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + [f"train.init=[{paths[0]}, {paths[1]}]",
                                                                              "train.lr=0"])
        assert cfg.train.init == tuple(paths)
        out = tmp_path / order.replace(",", "")
        Trainer(get_task("volumefusion-stage1"), cfg, DATA, out, max_steps=1, progress=False).run()
        after = load_checkpoint(out / "last.pt")["model"]
        assert all(torch.equal(after[k], v) for k, v in want.items())  # lr 0: the last one's weights

STAGE2_TINY = TINY + ["stage2.hourglass_stacks=1", "stage2.hourglass_channels=4", "stage2.train_volume=[16,16,16]",
                      "stage2.views_per_volume=2", "train.epochs=1"]


@pytest.mark.parametrize("task", ["volumefusion", "atlas"])
def test_stage2_and_atlas_training_give_the_same_loss_at_step_k_with_one_seed(tmp_path, task):
    torch.set_num_threads(1)
    cfg = load_config(get_task(task).config_cls, "volumefusion/cpu.yaml", STAGE2_TINY)  # Atlas reads it in its own layout
    data = DataArgs(dataset="synthetic-memory", scenes=1, max_frames=6, extra={"samples_per_scene": 3})
    runs = []
    for name in ("a", "b"):
        Trainer(get_task(task), cfg, data, tmp_path / name, max_steps=3, progress=False).run()
        runs.append(load_checkpoint(tmp_path / name / "last.pt"))
    assert runs[0]["step"] == runs[1]["step"] == 3
    for k, v in runs[0]["model"].items():
        assert torch.equal(v, runs[1]["model"][k]), k


def test_cosine_schedule_runs_from_lr_to_lr_min_after_warm_up():
    from bench.training.loop import lr_at_step
    from methods.volumefusion.config import TrainConfig, VolumeFusionConfig

    cfg = VolumeFusionConfig(train=TrainConfig(lr=1e-3, lr_min=1e-5, lr_schedule="cosine", warmup_steps=10))
    lrs = [lr_at_step(cfg, 0, k, 111) for k in range(111)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3)  # linear warm-up
    assert lrs[10] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(1e-5)
    assert lrs[60] == pytest.approx((1e-3 + 1e-5) / 2)  # half way down the cosine
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:]))


def test_ema_checkpoint_holds_the_averaged_weights_and_resumes_exactly(tmp_path):
    ema = ["train.ema_decay=0.5", "train.lr_schedule=cosine", "train.augment=true"]
    straight = _train(tmp_path / "s", max_steps=3, extra=ema)
    _train(tmp_path / "r", max_steps=1, extra=ema)
    resumed = _train(tmp_path / "r", max_steps=3, resume=True, extra=ema)
    assert resumed["digest"] == straight["digest"]
    ck = load_checkpoint(tmp_path / "s" / "last.pt")
    raw, avg = ck["train_model"], ck["model"]
    moved = [k for k in raw if raw[k].is_floating_point() and not torch.equal(raw[k], avg[k])]
    assert moved, "the EMA weights equal the trained ones: no averaging happened"


@pytest.mark.parametrize("field, value", [("epochs", "-1"), ("lr", ".inf"), ("lr", "-0.001"),
                                          ("precision", "fp8"), ("ema_decay", "1.0")])
def test_a_bad_training_value_is_refused_when_the_config_loads(field, value):
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig

    with pytest.raises(ValueError, match=f"train: {field}"):
        load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", [f"train.{field}={value}"])


def test_a_frozen_stage_keeps_its_initial_weights_while_the_rest_trains(tmp_path):
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml",
                      TINY + ["stage2.voxel_size=0.32", "stage2.train_volume=[8,8,8]", "stage2.views_per_volume=2",
                              "train.freeze=[stage1]"])
    data = DataArgs(dataset="synthetic-memory", scenes=1, max_frames=6, extra={"samples_per_scene": 1})
    task = get_task("volumefusion")
    torch.manual_seed(cfg.train.seed)
    before = task.build_model(cfg).state_dict()
    trainer = Trainer(task, cfg, data, tmp_path / "run", max_steps=2, progress=False)
    trainer.run()
    after = trainer.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before if k.startswith("stage1."))
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("stage2."))
    with pytest.raises(ValueError, match="not modules"):
        bad = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + ["train.freeze=[stage3]"])
        Trainer(task, bad, data, tmp_path / "bad", max_steps=1, progress=False).run()


@pytest.mark.parametrize("method, part", [("volumefusion", "stage1"), ("atlas", "features")])
def test_a_frozen_stage_is_computed_once_per_frame_and_the_cache_changes_no_loss(method, part):
    from torch.utils.data import default_collate

    from bench.training.loop import freeze_modules

    torch.set_num_threads(1)
    task = get_task(method)
    cfg = load_config(task.config_cls, "volumefusion/cpu.yaml",  # Atlas reads it in its own layout
                      TINY + ["stage2.voxel_size=0.32", "stage2.train_volume=[8,8,8]", "stage2.views_per_volume=2",
                              f"train.freeze=[{part}]"])
    data = DataArgs(dataset="synthetic-memory", scenes=1, max_frames=6, extra={"samples_per_scene": 1})
    train, _ = task.build_datasets(cfg, data)
    torch.manual_seed(0)
    model = task.build_model(cfg)
    freeze_modules(model, [part])
    first = default_collate([train[0]])
    assert first["images"].abs().sum() > 0 and len(task.cache) == 0
    loss1, _ = task.compute_loss(model, first, cfg)
    assert len(task.cache) == first["refs"].numel()  # one entry per reference frame
    again = default_collate([train[0]])
    assert again["images"].abs().sum() == 0  # cached frames are not read again
    loss2, _ = task.compute_loss(model, again, cfg)
    assert torch.equal(loss1.detach(), loss2.detach())


def test_training_crops_change_every_epoch_and_validation_crops_never():
    from bench.training.stage2_task import volume_datasets

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml",
                      TINY + ["stage2.voxel_size=0.32", "stage2.train_volume=[8,8,8]", "stage2.views_per_volume=2"])
    data = DataArgs(dataset="synthetic-memory", scenes=1, max_frames=6, extra={"samples_per_scene": 2})
    train, val = volume_datasets(cfg, data)
    a = [train[i]["grid_origin"] for i in range(2)]
    assert all(torch.equal(x, train[i]["grid_origin"]) for i, x in enumerate(a))  # same epoch, same crop
    v = val[0]["grid_origin"]
    train.set_epoch(1)
    val.set_epoch(1)
    assert not all(torch.equal(x, train[i]["grid_origin"]) for i, x in enumerate(a))
    assert torch.equal(v, val[0]["grid_origin"])


def test_a_mixed_source_joins_its_train_and_val_scenes_and_repeats_its_training_ones():
    from bench.training import DataArgs
    from bench.training.data import training_scenes

    data = DataArgs.from_mapping({"dataset": "synthetic-memory", "scenes": 1, "max_frames": 3,
                                  "mix": [{"dataset": "synthetic-memory", "scenes": 2, "max_frames": 4, "repeat": 2}]})
    train = training_scenes(data, "train", (24, 32))
    val = training_scenes(data, "val", (24, 32))
    assert [len(s) for s in train] == [3, 4, 4, 4, 4] and [len(s) for s in val] == [3, 4, 4]
    assert train[1] is train[3]  # repeated, not re-read
    with pytest.raises(ValueError, match="unknown data key"):
        DataArgs.from_mapping({"mix": [{"datasett": "x"}]})


def test_a_metric_nan_on_some_samples_is_averaged_over_the_others_and_still_chooses_best_pt(tmp_path):
    # a sample with no valid GT pixel (a far open-plan view, a time-of-flight frame with no
    # return) has no AbsRel; one such sample made the whole epoch's AbsRel NaN and best.pt was never written
    class SomeWithoutDepth:
        def __init__(self, task):
            self.task, self.calls = task, 0

        def __getattr__(self, name):
            return getattr(self.task, name)

        def compute_loss(self, model, batch, cfg):
            loss, parts = self.task.compute_loss(model, batch, cfg)
            self.calls += 1
            if self.calls % 2:
                parts = {**parts, "abs_rel": math.nan}
            else:
                parts = {**parts, "abs_rel": 0.25}
            return loss, parts

    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    out = tmp_path / "run"
    Trainer(SomeWithoutDepth(get_task("volumefusion-stage1")), cfg, DATA, out, progress=False).run()
    row = _log(out)[-1]
    assert float(row["val_abs_rel"]) == 0.25 and float(row["train_abs_rel"]) == 0.25
    assert load_checkpoint(out / "best.pt")["best_val"] == 0.25


def test_a_mixed_validation_split_is_also_scored_per_source_each_as_if_alone(tmp_path):
    # choices are made on synthetic val plus a real block: log.csv shows each apart
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    task = get_task("volumefusion-stage1")
    a = {"dataset": "synthetic-memory", "scenes": 1, "max_frames": 4}
    b = {"dataset": "synthetic-memory", "scenes": 2, "max_frames": 5}
    mixed = DataArgs.from_mapping({**a, "mix": [b]})
    torch.manual_seed(0)
    model = task.build_model(cfg)
    trainer = Trainer(task, cfg, mixed, tmp_path / "run", progress=False)
    val = trainer.validate(model, task.build_datasets(cfg, mixed)[1], 0)
    alone, sizes = {}, {}
    for label, source in (("synthetic-memory-1", a), ("synthetic-memory-2", b)):
        ds = task.build_datasets(cfg, DataArgs.from_mapping(source))[1]
        alone[label], sizes[label] = trainer.validate(model, ds, 0), len(ds)
        assert "loss" in alone[label] and not any(k.startswith("synthetic") for k in alone[label])  # one source
        for k, v in alone[label].items():
            assert val[f"{label}_{k}"] == pytest.approx(v, rel=1e-6)
    assert sizes == {"synthetic-memory-1": 2, "synthetic-memory-2": 6}
    first, second = (alone[k]["loss"] for k in sizes)
    assert first != pytest.approx(second)
    assert val["loss"] == pytest.approx((2 * first + 6 * second) / 8, rel=1e-6)  # the mix: every sample once


def test_curves_draw_each_validation_source(tmp_path):
    from bench.training.curves import loss_curves, plot_curves

    rows = [{"epoch": e, "train_loss": 1.0 / e, "val_loss": 1.2 / e, "val_loss_depth": 0.5,
             "val_synthetic_loss": 1.0 / e, "val_7scenes_loss": 2.0 / e, "val_7scenes_loss_depth": 0.7} for e in (1, 2)]
    assert [(k, label) for k, label, _ in loss_curves(rows)] == [
        ("train_loss", "train"), ("val_loss", "validation"),
        ("val_synthetic_loss", "validation, synthetic"), ("val_7scenes_loss", "validation, 7scenes")]
    plot_curves(tmp_path / "c.png", rows)
    assert (tmp_path / "c.png").stat().st_size > 0
