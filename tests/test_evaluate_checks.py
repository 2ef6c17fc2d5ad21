"""Every Reconstruction is checked in one place (bench.evaluate.check_reconstruction)
before it is scored: garbage from a method is that scene's failed row with the reason,
never `status: ok` (today NaN depth, inf, negative depth, depth for frames the scene
lacks, a 7x3 depth map and a mesh with NaN vertices all score as ok)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from bench.evaluate import EvalConfig, check_reconstruction
from bench.runner import run_benchmark
from methods.base import DepthPrediction, Method, Reconstruction

K = np.array([[80.0, 0, 39.5], [0, 80.0, 29.5], [0, 0, 1]])
HW = (60, 80)
PLANE = trimesh.Trimesh([[-5, -5, 2], [5, -5, 2], [5, 5, 2], [-5, 5, 2]], [[0, 1, 2], [0, 2, 3]], process=False)


class PlaneDataset:
    """One scene: four cameras facing the plane z = 2 m (60 x 80 depth)."""

    name = "plane"
    scene_names = ["plane"]

    def load_scene(self, name):
        from geometry.render import MeshRenderer
        from geometry.types import Frame, Scene

        r = MeshRenderer(PLANE)
        frames, poses = {}, []
        for i in range(4):
            T = np.eye(4)
            T[0, 3] = 0.1 * i
            frames[str(i)] = Frame(str(i), np.zeros((*HW, 3), np.uint8), r.depth(K, T, HW), K, K, T)
            poses.append(T)
        return Scene("plane", list(frames), frames.__getitem__, np.stack(poses), HW, HW, K, K, gt_mesh=PLANE)


def _depths(value=2.0, hw=HW, K_=K, ids=("0", "1", "2", "3")):
    return {fid: DepthPrediction(np.full(hw, value, np.float32), K_) for fid in ids}


def _nan_mesh():
    v = PLANE.vertices.copy()
    v[1] = np.nan
    return trimesh.Trimesh(v, PLANE.faces, process=False)


def _one_nan_pixel():
    d = _depths()
    d["2"].depth_m[5, 7] = np.nan
    return d


GARBAGE = {
    "nan-depth": (lambda: Reconstruction(depths=_depths(np.nan)), r"frame '0' has 4800 of 4800 pixels NaN or inf"),
    "one-nan-pixel": (lambda: Reconstruction(mesh=PLANE, depths=_one_nan_pixel()), r"frame '2' has 1 of 4800 pixels NaN"),
    "inf-depth": (lambda: Reconstruction(depths=_depths(np.inf)), r"pixels NaN or inf"),
    "negative-depth": (lambda: Reconstruction(depths=_depths(-2.0)), r"4800 negative pixels \(min -2 m\)"),
    "unknown-frames": (lambda: Reconstruction(depths=_depths(ids=("0", "17", "frame-3"))),
                       r"depth for 2 frame ids scene plane does not have \('17', 'frame-3'"),
    "7x3-depth": (lambda: Reconstruction(depths=_depths(hw=(7, 3))), r"frame '0' is 7x3 \(HxW\)"),
    "7x3-depth-scaled-K": (lambda: Reconstruction(depths=_depths(hw=(7, 3), K_=np.diag([3.5, 7.0, 1.0]) + np.array(
        [[0, 0, 1.0], [0, 0, 3.0], [0, 0, 0]]))), r"is 7x3 \(HxW\): too small"),
    "depth-K-of-another-size": (lambda: Reconstruction(depths=_depths(hw=(30, 40), K_=np.array(
        [[160.0, 0, 19.5], [0, 160.0, 14.5], [0, 0, 1]]))), r"field of view 0.25 x 0.25 times"),
    "nan-mesh": (lambda: Reconstruction(mesh=_nan_mesh()), r"mesh has 1 of 4 vertices with a non-finite coordinate"),
    "bad-faces": (lambda: Reconstruction(mesh=trimesh.Trimesh(PLANE.vertices, [[0, 1, 2], [0, 2, 9]], process=False)),
                  r"1 faces indexing vertices outside 0..3 \(e.g. 9\)"),
}


class Garbage(Method):
    """A plug-in that returns one kind of garbage (GARBAGE[variant])."""

    name = "garbage"
    description = "test method"
    variant_names = tuple(GARBAGE)  # the base class accepts only declared variants

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None):
        super().__init__(variant, device, checkpoint, {"kind": variant})

    def reconstruct(self, scene, progress=False):
        return GARBAGE[self.variant][0]()


@pytest.mark.parametrize("kind", sorted(GARBAGE))
def test_garbage_from_a_method_is_a_failed_row_that_says_why(kind, tmp_path):
    row = run_benchmark(PlaneDataset(), [Garbage(kind)], tmp_path, EvalConfig(), progress=False).rows[0]
    assert row["status"] == "failed"
    assert row["error"].startswith("method returned")
    assert __import__("re").search(GARBAGE[kind][1], row["error"]), row["error"]
    # nothing of it was scored: the row holds an empty reconstruction's scores (the missing policy)
    assert (row["fscore"], row["prec"], row["recall"], row["acc"], row["mesh_completeness"]) == (0.0, 0.0, 0.0, 1.0, 0.0)
    assert "own_rmse" not in row and "own_abs_rel" not in row and np.isnan(row["mesh_rmse"])


def test_depth_maps_all_zero_and_no_mesh_are_an_empty_reconstruction_not_garbage(tmp_path):
    class Zeros(Method):
        name = "zeros"
        description = "test method: every depth map 0"

        def reconstruct(self, scene, progress=False):
            return Reconstruction(depths=_depths(0.0))

    row = run_benchmark(PlaneDataset(), [Zeros()], tmp_path, EvalConfig(), progress=False).rows[0]
    assert row["status"] == "ok" and row["empty"] == "no mesh and 4 depth maps without one valid pixel"
    assert (row["fscore"], row["acc"], row["own_completeness"]) == (0.0, 1.0, 0.0)


def test_good_output_passes_the_checks():
    scene = PlaneDataset().load_scene("plane")
    half = np.array([[40.0, 0, 19.75], [0, 40.0, 14.75], [0, 0, 1]])
    assert check_reconstruction(Reconstruction(mesh=PLANE, depths=_depths()), scene) is None
    assert check_reconstruction(Reconstruction(depths=_depths(hw=(30, 40), K_=half, ids=("1",))), scene) is None
    holes = _depths()
    holes["0"].depth_m[:10] = 0.0  # 0 = no depth, the convention
    assert check_reconstruction(Reconstruction(depths=holes), scene) is None
    assert check_reconstruction(Reconstruction(mesh=PLANE, depths=_depths(0.0), depth_from="mesh"), scene) is None
    assert check_reconstruction(None, scene) == "method returned NoneType, not a Reconstruction"


def test_a_nan_mesh_plug_in_is_not_the_best_row_of_the_leaderboard(tmp_path):
    """Through `run` with a plug-in method registered beside the oracle: the NaN mesh used
    to get the bold best RMSE (0.050, above the oracle) with status ok."""
    import pandas as pd

    from bench.cli import main
    from helpers import write_scannet_scene
    from methods.base import registered_methods

    class NanMesh(Method):
        name = "nan-mesh"
        description = "test method: the GT mesh with one vertex NaN"

        def reconstruct(self, scene, progress=False):
            gt = scene.mesh()
            v = np.array(gt.vertices)
            v[0] = np.nan
            return Reconstruction(mesh=trimesh.Trimesh(v, gt.faces, process=False))

    write_scannet_scene(tmp_path / "data" / "scans", "scene0707_00", n=3, bad=None)
    out = tmp_path / "out"
    with registered_methods({"nan-mesh": NanMesh}):
        code = main(["run", "--dataset", "scannet", "--root", str(tmp_path / "data"), "--scenes", "scene0707_00",
                     "--methods", "nan-mesh", "--out", str(out), "--no-progress"])
    assert code == 1
    rows = pd.read_csv(out / "scenes.csv")
    r = rows[rows["method"] == "nan-mesh"].iloc[0]
    assert r["status"] == "failed" and "non-finite coordinate" in r["error"]
    board = (out / "leaderboard.md").read_text()
    line = next(x for x in board.splitlines() if x.startswith("| nan-mesh |"))
    assert line.startswith("| nan-mesh | - | 0.000 |") and "**" not in line and "0/1 †" in line  # scored as empty
