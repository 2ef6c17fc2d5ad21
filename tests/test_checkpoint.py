"""Checkpoints: versioned, code-free (weights_only), clear errors for files that do not fit."""
import pickle

import pytest
import torch

from methods.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    check_config,
    load_checkpoint,
    load_model_state,
    save_checkpoint,
)


def test_round_trip_keeps_weights_config_and_task(tmp_path):
    model = torch.nn.Linear(3, 2)
    cfg = {"stage1": {"depth_planes": 48, "neighbours": [-1, 1]}}
    p = save_checkpoint(tmp_path / "a.pt", task="volumefusion-stage1", config=cfg, model=model.state_dict(),
                        step=7, rng_cpu=torch.get_rng_state())
    ck = load_checkpoint(p, task="volumefusion-stage1")
    assert ck["format_version"] == FORMAT_VERSION and ck["step"] == 7 and ck["config"] == cfg
    other = torch.nn.Linear(3, 2)
    load_model_state(other, ck["model"], p)
    torch.testing.assert_close(other.weight, model.weight)
    assert not list(tmp_path.glob("*.tmp"))  # written atomically, no temp file left


def test_old_format_version_is_a_clear_error(tmp_path):
    torch.save({"format_version": 0, "task": "t", "config": {}, "model": {}}, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match=r"old.pt has format version 0"):
        load_checkpoint(tmp_path / "old.pt")


def test_wrong_task_is_a_clear_error(tmp_path):
    save_checkpoint(tmp_path / "b.pt", task="atlas", config={}, model={})
    with pytest.raises(CheckpointError, match="belongs to task 'atlas', expected 'volumefusion-stage1'"):
        load_checkpoint(tmp_path / "b.pt", task="volumefusion-stage1")


def test_config_mismatch_names_the_fields(tmp_path):
    saved = {"stage1": {"depth_planes": 32, "feature_channels": 8}}
    current = {"stage1": {"depth_planes": 48, "feature_channels": 8}}
    check_config("x.pt", saved, {"stage1": {"depth_planes": 32, "feature_channels": 8}},
                 {"stage1": ("depth_planes", "feature_channels")})
    with pytest.raises(CheckpointError, match=r"x.pt does not fit the config: stage1.depth_planes: checkpoint 32, config 48"):
        check_config("x.pt", saved, current, {"stage1": ("depth_planes", "feature_channels")})


def test_weights_of_another_shape_are_a_clear_error(tmp_path):
    p = save_checkpoint(tmp_path / "c.pt", task="t", config={}, model=torch.nn.Linear(3, 2).state_dict())
    with pytest.raises(CheckpointError, match=r"c.pt does not fit the model: 2 shape mismatches"):
        load_model_state(torch.nn.Linear(4, 5), load_checkpoint(p)["model"], p)


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > /dev/null",))


def test_a_file_that_would_run_code_is_refused(tmp_path):
    p = tmp_path / "evil.pt"
    with open(p, "wb") as f:
        pickle.dump({"format_version": FORMAT_VERSION, "task": "t", "config": {}, "model": _Evil()}, f, protocol=2)
    with pytest.raises(CheckpointError, match="cannot be read safely"):
        load_checkpoint(p)


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a reconbench checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")


def test_the_refusal_of_a_file_with_code_is_one_line_and_never_suggests_unsafe_loading(tmp_path):
    p = tmp_path / "evil.pt"
    with open(p, "wb") as f:
        pickle.dump({"format_version": FORMAT_VERSION, "task": "t", "config": {}, "model": _Evil()}, f, protocol=2)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(p)
    msg = str(e.value)
    assert "\n" not in msg and "holds code" in msg and "refused" in msg and "weights_only" not in msg
