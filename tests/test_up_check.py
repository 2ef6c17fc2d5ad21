"""Up checked, not assumed (issue 32.4): a reader's claim of the world's up is compared with
the cameras' estimate; beyond 30 degrees the run says so and uses the estimate, and `--up`
forces one. The case: a scene written in ScanNet's layout (which claims z up) from a y-up world."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.test_volumefusion_scannet import write_scannet_export

Z_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # world z -> y


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    """One synthetic room in ScanNet's layout twice: as generated (z up) and turned y-up."""
    from bench.synthetic import make_scene

    scene = make_scene(seed=0, n_frames=6, hw=(72, 96))
    roots = {}
    for name, T in (("z-up", np.eye(4)), ("y-up", Z_TO_Y_UP)):
        roots[name] = tmp_path_factory.mktemp(name)
        write_scannet_export(scene.transformed(T) if name == "y-up" else scene, roots[name] / "scans" / "scene0707_00")
    return roots


def test_a_claim_the_cameras_contradict_is_replaced_by_their_estimate(twins):
    from bench.datasets import open_dataset

    z_up = open_dataset("scannet", twins["z-up"]).load_scene("scene0707_00")
    assert z_up.meta["world_up"] == [0.0, 0.0, 1.0] and "world_up_from" not in z_up.meta
    assert z_up.meta["up_check_deg"] < 30
    y_up = open_dataset("scannet", twins["y-up"]).load_scene("scene0707_00")
    assert y_up.meta["world_up_from"] == "cameras" and y_up.meta["up_check_deg"] > 60
    assert np.degrees(np.arccos(np.dot(y_up.meta["world_up"], [0, 1, 0]))) < 30
    assert "using the cameras' up (+0.00, +1.00, +0.00)" in y_up.meta["up_check"]  # 1.8 deg off y: snapped
    forced = open_dataset("scannet", twins["y-up"], up="z").load_scene("scene0707_00")
    assert forced.meta["world_up"] == [0.0, 0.0, 1.0] and forced.meta["world_up_from"] == "--up z"


def _volumefusion_row(root, out, capsys, *extra) -> tuple[dict, str]:
    from bench.cli import main

    # fp32 on every CPU: `auto` takes bf16 where the CPU has bf16 units, and this 6-frame room's
    # F-scores move with it (trusting the claim: 0.077 in fp32, 0.145 in bf16 on an AVX-512 BF16 CPU)
    assert main(["run", "--dataset", "scannet", "--root", str(root), "--split", "all", "--methods", "volumefusion",
                 "--precision", "fp32", "--no-pictures", "--no-progress", "--eval-stride", "3", "--out", str(out),
                 *extra]) == 0
    stored = json.loads((out / "volumefusion" / "scene0707_00" / "metrics.json").read_text())
    return {**stored["row"], "info": stored.get("info", {})}, capsys.readouterr().err


def test_a_scannet_layout_scene_turned_y_up_gets_the_row_of_its_z_up_twin(twins, tmp_path, capsys):
    z_row, _ = _volumefusion_row(twins["z-up"], tmp_path / "z", capsys)
    y_row, err = _volumefusion_row(twins["y-up"], tmp_path / "y", capsys)
    first = err.splitlines()[:4]
    assert any(line.startswith("up: scene0707_00: the dataset's up") for line in first), first
    assert y_row["info"]["up_from"] == "cameras"
    assert y_row["info"]["world_up_from"] == "cameras" and "the dataset's up" in y_row["notes"]  # said in the row
    assert "up_check" not in z_row["info"] and "the dataset's up" not in z_row["notes"]
    for key in ("fscore", "prec", "recall"):
        assert abs(y_row[key] - z_row[key]) < 0.01, (key, y_row[key], z_row[key])  # measured: 0.3029 / 0.3031
    trusted, _ = _volumefusion_row(twins["y-up"], tmp_path / "trusted", capsys, "--up", "z")  # the claim, unchecked
    assert trusted["fscore"] < z_row["fscore"] - 0.1, (trusted["fscore"], z_row["fscore"])  # measured: 0.077
