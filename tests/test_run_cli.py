import pytest

from bench.commands.run import parse_checkpoints


def test_a_bare_checkpoint_belongs_to_the_one_named_method():
    assert parse_checkpoints("a.pt", ["volumefusion"]) == {"volumefusion": "a.pt"}
    with pytest.raises(ValueError, match="one method"):
        parse_checkpoints("a.pt", ["volumefusion", "atlas"])
    with pytest.raises(ValueError, match="one method"):
        parse_checkpoints("a.pt", None)


def test_checkpoints_by_method_name_cover_several_methods():
    got = parse_checkpoints("volumefusion=a.pt, atlas=b.pt", ["volumefusion", "atlas", "gt-tsdf"])
    assert got == {"volumefusion": "a.pt", "atlas": "b.pt"}
    with pytest.raises(ValueError, match="does not run"):
        parse_checkpoints("colmap=c.pt", ["volumefusion"])
    with pytest.raises(ValueError, match="NAME=PATH"):
        parse_checkpoints("volumefusion=", ["volumefusion"])


TINY = ["stage1.image_height=48", "stage1.image_width=64", "stage1.depth_planes=8", "stage1.hourglass_stacks=1",
        "stage2.hourglass_stacks=1", "stage2.voxel_size=0.16", "stage2.test_volume=[40,20,40]"]


def _tiny_vf_checkpoint(path, *overrides):
    from dataclasses import asdict

    from methods.checkpoint import save_checkpoint
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig
    from methods.volumefusion.model import VolumeFusionNet

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + list(overrides))
    return save_checkpoint(path, task="volumefusion", config=asdict(cfg), model=VolumeFusionNet(cfg).state_dict())


def test_a_checkpoint_runs_only_as_the_variant_it_was_trained_as(tmp_path):
    from methods.base import load_method
    from methods.checkpoint import CheckpointError

    conv3d = _tiny_vf_checkpoint(tmp_path / "conv3d.pt", "stage2.rotation=none")
    with pytest.raises(CheckpointError, match=r"trained as volumefusion:conv3d \(.*stage2.rotation=none"):
        load_method("volumefusion", checkpoint=str(conv3d))
    assert load_method("volumefusion:conv3d", checkpoint=str(conv3d)).config.stage2.rotation == "none"
    no_mask = _tiny_vf_checkpoint(tmp_path / "no_mask.pt", "stage2.use_mask=false")  # not an architecture field
    with pytest.raises(CheckpointError, match="trained as volumefusion:no-mask"):
        load_method("volumefusion", checkpoint=str(no_mask))
    plain = _tiny_vf_checkpoint(tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match="trained as volumefusion "):
        load_method("volumefusion:no-mask", checkpoint=str(plain))
    mixed = _tiny_vf_checkpoint(tmp_path / "mixed.pt", "stage2.rotation=none", "stage2.use_mask=false")
    with pytest.raises(CheckpointError, match="no variant of volumefusion names"):
        load_method("volumefusion:conv3d", checkpoint=str(mixed))


def test_the_shipped_checkpoints_name_their_own_variants():
    from methods.checkpoint import load_checkpoint
    from methods.volumefusion.volumefusion import VARIANTS, VolumeFusion, trained_variant

    for variant in VARIANTS:
        path = VolumeFusion.default_checkpoint(variant)
        if path.is_file():
            assert trained_variant(load_checkpoint(path)["config"])[0] == variant, path


def test_cli_refuses_a_variants_checkpoint_under_the_plain_name(tmp_path, capsys):
    from bench.cli import main

    conv3d = _tiny_vf_checkpoint(tmp_path / "conv3d.pt", "stage2.rotation=none")
    code = main(["run", "--methods", "volumefusion", "--checkpoint", f"volumefusion={conv3d}", "--out",
                 str(tmp_path / "out"), "--dataset", "scannet", "--root", str(tmp_path / "none")])
    assert code == 2
    err = capsys.readouterr().err
    assert "was trained as volumefusion:conv3d" in err and "run it with --methods volumefusion:conv3d" in err


def test_docs_harness_lists_every_option_of_run():
    import argparse
    import re
    from pathlib import Path

    from bench.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices["run"]
    options = {o for a in sub._actions for o in a.option_strings if o.startswith("--") and o != "--help"}
    table = (Path(__file__).resolve().parents[1] / "docs" / "harness.md").read_text().split("Options of `run`:")[1]
    table = table.split("\n\n", 2)[1]
    listed = set(re.findall(r"`(--[a-z-]+)", table))
    assert options - listed == set(), f"docs/harness.md's options table lacks {sorted(options - listed)}"


def test_every_command_and_perf_target_prints_its_help():
    """argparse %-formats help strings: a docstring with "10 %" broke `reconbench perf --help`."""
    import argparse

    from bench.cli import build_parser

    def parsers(p):
        yield p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for q in a.choices.values():
                    yield from parsers(q)

    seen = list(parsers(build_parser()))
    assert any(p.prog.endswith("perf parallax") for p in seen)
    for p in seen:
        assert p.prog in p.format_help()
