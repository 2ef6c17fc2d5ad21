"""Scene selection for `run` on a real dataset root: `--split all` reads every scene under
the root, the error for a root without the default split's scenes says so, and a partly
downloaded split runs the scenes present after one warning naming the missing ones."""
from __future__ import annotations

import warnings

import pandas as pd
import pytest

from bench.cli import main
from bench.datasets import DatasetError, DatasetWarning, open_dataset
from helpers import write_scannet_scene, write_sequence


def _scannet(root, *names):
    for name in names:
        write_scannet_scene(root / "scans", name, n=3, bad=None, mesh=True)
    return root


def test_split_all_is_every_scene_under_the_root(tmp_path):
    root = _scannet(tmp_path, "scene0000_00", "scene0707_00")
    assert open_dataset("scannet", root, split="all").scene_names == ["scene0000_00", "scene0707_00"]
    assert open_dataset("scannet", root, split="all", scenes=["scene0000_00"]).scene_names == ["scene0000_00"]
    write_sequence(tmp_path / "7s", "chess/seq-03", n=1)  # a training sequence, outside the test split
    write_sequence(tmp_path / "7s", "heads/seq-02", n=1)
    assert open_dataset("7scenes", tmp_path / "7s", split="all").scene_names == ["chess/seq-03", "heads/seq-02"]


def test_a_root_without_the_default_split_says_which_flag_reads_it(tmp_path, capsys):
    root = _scannet(tmp_path, "scene0000_00")
    assert main(["run", "--dataset", "scannet", "--root", str(root), "--methods", "gt-tsdf",
                 "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "none of the split is there" in err and "--split all to read every scene under the root" in err
    assert "drop --split" not in err  # the user gave none


def test_a_partly_downloaded_split_is_one_warning_naming_the_missing_and_the_present_are_read(tmp_path):
    root = _scannet(tmp_path, "scene0707_00", "scene0708_00")  # 2 of the 100 test scenes
    with pytest.warns(DatasetWarning) as rec:
        ds = open_dataset("scannet", root, split="test", missing="warn")
    msgs = [str(w.message) for w in rec if issubclass(w.category, DatasetWarning)]
    assert len(msgs) == 1 and "98 of 100 scenes of split 'test' are not in" in msgs[0]
    assert "scene0709_00" in msgs[0] and "reading the 2 present" in msgs[0]
    assert ds.scene_names == ["scene0707_00", "scene0708_00"]
    with pytest.raises(DatasetError, match=r"scene0709_00.*--split all for every scene"):
        open_dataset("scannet", root, split="test")  # the readers' default stays strict
    with pytest.raises(DatasetError, match="1 of 2 scenes"):  # scenes named by the user must exist
        open_dataset("scannet", root, split="test", scenes=["scene0707_00", "scene0709_00"], missing="warn")


def test_run_on_a_partial_split_and_with_split_all(tmp_path, capsys):
    root = _scannet(tmp_path / "data", "scene0000_00", "scene0707_00")
    out = tmp_path / "out"
    assert main(["run", "--dataset", "scannet", "--root", str(root), "--methods", "gt-tsdf", "--out", str(out),
                 "--no-progress", "--max-frames", "2"]) == 0
    err = capsys.readouterr().err
    assert err.count("99 of 100 scenes of split 'test' are not in") == 1 and "reading the 1 present" in err
    assert list(pd.read_csv(out / "scenes.csv")["scene"]) == ["scene0707_00"]
    out_all = tmp_path / "out-all"
    assert main(["run", "--dataset", "scannet", "--root", str(root), "--split", "all", "--methods", "gt-tsdf",
                 "--out", str(out_all), "--no-progress", "--max-frames", "2"]) == 0
    assert sorted(pd.read_csv(out_all / "scenes.csv")["scene"]) == ["scene0000_00", "scene0707_00"]


def test_the_real_7scenes_sample_runs_with_split_all(shared_dir):
    root = shared_dir / "data" / "7scenes-sample"
    if not root.is_dir():
        pytest.skip(f"{root} is absent")
    with pytest.raises(DatasetError, match="--split all"):
        open_dataset("7scenes", root, split="test", missing="warn")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert open_dataset("7scenes", root, split="all").scene_names == ["sample/seq-01"]
