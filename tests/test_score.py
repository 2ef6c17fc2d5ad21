"""`reconbench score`: outside meshes, point clouds and depth maps give the rows a built-in
method's outputs give; what is missing, empty or garbage ends as the one policy says."""
import shutil

import numpy as np
import pytest
import trimesh

from bench.cli import main
from bench.evaluate import EvalConfig
from bench.external import ExternalResults
from bench.runner import run_benchmark
from methods.base import DepthPrediction, Method, Reconstruction

CFG = EvalConfig(frame_stride=4)


class Rooms:
    """Two in-memory rendered rooms (8 frames, 60 x 80), as a reader would give them."""

    name = "rooms"

    def __init__(self):
        from bench.synthetic import make_scene

        self.scenes = {f"room{i}": make_scene(seed=i, n_frames=8, hw=(60, 80), name=f"room{i}") for i in range(2)}
        self.scene_names = list(self.scenes)

    def load_scene(self, name):
        return self.scenes[name]


class OwnDepth(Method):
    """The GT mesh and the GT depth 3 cm too far, in whole millimetres (as its PNGs store it)."""

    name = "own-depth"
    description = "test method"

    def __init__(self, **kw):
        super().__init__(config={"v": 1}, **kw)

    def reconstruct(self, scene, progress=False):
        depths = {}
        for f in scene:
            d = np.where(f.depth > 0, np.round((f.depth + 0.03) * 1000) / 1000, 0).astype(np.float32)
            depths[f.frame_id] = DepthPrediction(d, f.K_depth)
        return Reconstruction(mesh=scene.mesh(), depths=depths, tsdf=scene.gt_tsdf)


@pytest.fixture(scope="module")
def rooms():
    return Rooms()


@pytest.fixture(scope="module")
def built_in(rooms, tmp_path_factory):
    out = tmp_path_factory.mktemp("built_in")
    rows = run_benchmark(rooms, [OwnDepth()], out, CFG, progress=False).rows
    return out, {r["scene"]: r for r in rows}


def _numbers(row):
    skip = {"seconds", "peak_mb", "gpu_peak_mb", "frames", "split_scenes"}
    return {k: v for k, v in row.items() if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in skip}


def test_a_built_in_methods_stored_output_scored_from_its_folder_gives_the_same_row(rooms, built_in, tmp_path):
    out, rows = built_in
    got = run_benchmark(rooms, [ExternalResults(out / "own-depth", "mine")], tmp_path, CFG, progress=False).rows
    for r in got:
        want = rows[r["scene"]]
        assert r["status"] == "ok" and r["external"] is True and r["label"] == "mine (external)"
        assert r["depth_from"] == want["depth_from"] == "own" and r["empty"] == ""
        assert r["l1_source"] == want["l1_source"] == "tsdf"  # its tsdf.npz, read back
        a, b = _numbers(r), _numbers(want)
        assert set(a) == set(b)
        for k in b:
            assert a[k] == pytest.approx(b[k], abs=1e-9, nan_ok=True), k


def test_meshes_named_by_scene_and_npy_depth_in_metres_score_the_same(rooms, built_in, tmp_path):
    out, rows = built_in
    flat = tmp_path / "flat"
    for s in rooms.scene_names:
        (flat / s / "depth").mkdir(parents=True)
        shutil.copy(out / "own-depth" / s / "mesh.ply", flat / f"{s}.ply")
        for png in (out / "own-depth" / s / "depth").glob("*.png"):
            from store.files import read_depth_png

            np.save(flat / s / "depth" / f"{int(png.stem):06d}.npy", read_depth_png(png))  # ids by number
    got = run_benchmark(rooms, [ExternalResults(flat, "flat")], tmp_path / "o", CFG, progress=False).rows
    for r in got:
        want = rows[r["scene"]]
        for k in ("fscore", "acc", "mesh_abs_rel", "own_abs_rel", "own_abs_diff", "own_completeness"):
            assert r[k] == pytest.approx(want[k], abs=1e-6), k
        assert r["own_abs_diff"] == pytest.approx(0.03, abs=1e-3)


def test_missing_empty_and_nan_results_end_as_the_policy_says(rooms, tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    trimesh.Trimesh().export(res / "room0.ply")  # room0: an empty file of a mesh; room1: nothing
    rows = {r["scene"]: r for r in run_benchmark(rooms, [ExternalResults(res, "x")], tmp_path / "a", CFG,
                                                 progress=False).rows}
    for s in rows:
        r = rows[s]
        assert r["status"] == "ok" and (r["fscore"], r["prec"], r["recall"]) == (0.0, 0.0, 0.0) and r["acc"] == 1.0
    assert rows["room0"]["empty"] == "empty mesh"
    assert rows["room1"]["empty"].startswith("missing: no room1.ply")
    bad = rooms.scenes["room1"].mesh().copy()
    bad.vertices[3] = np.nan
    bad.export(res / "room1.ply")
    r1 = [r for r in run_benchmark(rooms, [ExternalResults(res, "y")], tmp_path / "b", CFG, progress=False).rows
          if r["scene"] == "room1"][0]
    assert r1["status"] == "failed" and "non-finite" in r1["error"] and r1["fscore"] == 0.0


def test_a_point_cloud_is_scored_by_both_protocols(rooms, tmp_path):
    res = tmp_path / "pc"
    res.mkdir()
    for s, scene in rooms.scenes.items():
        pts, _ = trimesh.sample.sample_surface(scene.mesh(), 200_000, seed=0)
        trimesh.PointCloud(pts).export(res / f"{s}.ply")
        (res / "shifted").mkdir(exist_ok=True)
        trimesh.PointCloud(pts + [0.08, 0.08, 0.08]).export(res / "shifted" / f"{s}.ply")
    for protocol in ("culled", "atlas"):
        cfg = EvalConfig(frame_stride=4, protocol=protocol)
        good = run_benchmark(rooms, [ExternalResults(res, "pc")], tmp_path / protocol, cfg, progress=False).rows
        far = run_benchmark(rooms, [ExternalResults(res / "shifted", "pc8")], tmp_path / f"{protocol}8", cfg,
                            progress=False).rows
        for r in good:
            assert r["status"] == "ok" and r["prec"] > 0.97 and "point cloud" in r["notes"], protocol
            assert r["mesh_completeness"] > 0.5  # its splatted depth covers the frames
        assert all(r["prec"] < 0.5 for r in far), protocol  # 8 cm off every wall: beyond the 5 cm threshold


def test_score_cli_writes_external_rows_that_report_merges_beside_built_in_ones(built_in, tmp_path, monkeypatch, rooms):
    out, _ = built_in
    monkeypatch.setattr("bench.datasets.open_dataset", lambda *a, **k: rooms)
    code = main(["score", "--name", "mine", "--results", str(out / "own-depth"), "--out", str(out),
                 "--eval-stride", "4", "--no-pictures", "--no-progress", "--thresholds", "1,5,20"])
    assert code == 0
    board = (out / "leaderboard.md").read_text()
    assert "| mine (external) |" in board and "| own-depth |" in board
    import pandas as pd

    scenes = pd.read_csv(out / "scenes.csv").set_index("method")
    mine = scenes.loc["mine"]
    assert (mine["fscore_5cm"] == mine["fscore"]).all() and (mine["fscore_1cm"] <= mine["fscore_5cm"]).all()
    assert (mine["fscore_20cm"] >= mine["fscore_5cm"]).all()
    lb = pd.read_csv(out / "leaderboard.csv").set_index("method")
    assert lb.loc["mine", "fscore_20cm"] == pytest.approx(mine["fscore_20cm"].mean())
    assert (out / "plots" / "fscore_threshold.png").stat().st_size > 1000
    assert "fscore_threshold.png" in (out / "report.md").read_text()
    code = main(["score", "--name", "own-depth", "--results", str(tmp_path), "--out", str(out)])
    assert code == 2  # would overwrite a built-in method's rows
    assert main(["score", "--name", "z", "--results", str(tmp_path / "nowhere"), "--out", str(out)]) == 2


def _sim3():
    from metrics.align import similarity

    a = np.deg2rad(25.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ \
        np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]])
    return similarity(0.4, R, [3.0, -1.0, 0.5])


def test_umeyama_recovers_a_known_similarity_exactly():
    from metrics.align import apply, scale_of, umeyama

    pts = np.random.default_rng(0).normal(size=(20, 3))
    T, residual = umeyama(pts, apply(_sim3(), pts))
    np.testing.assert_allclose(T, _sim3(), atol=1e-12)
    assert residual < 1e-12 and scale_of(T) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="degenerate"):
        umeyama(np.zeros((5, 3)), np.zeros((5, 3)))


def test_a_mesh_moved_by_a_known_sim3_and_realigned_scores_as_the_original(rooms, built_in, tmp_path):
    """With its cameras (poses/): within 1e-3 F of the original; from its surface alone, after
    a small rotation, within 0.02 (ICP's own accuracy); the fitted scale is in the row."""
    from metrics.align import apply, similarity

    out, rows = built_in
    moved = tmp_path / "moved"
    small = similarity(1.7, trimesh.transformations.rotation_matrix(np.deg2rad(4), [0, 0, 1])[:3, :3], [0.2, 0.1, 0])
    for s, scene in rooms.scenes.items():
        mesh = trimesh.load(out / "own-depth" / s / "mesh.ply", process=False)
        (moved / "cams" / s / "poses").mkdir(parents=True)
        trimesh.Trimesh(apply(_sim3(), mesh.vertices), mesh.faces).export(moved / "cams" / s / "mesh.ply")
        for fid, pose in zip(scene.frame_ids, scene.poses):
            p = _sim3() @ pose  # the camera in the moved frame (rotation part scaled: only its centre is read)
            np.savetxt(moved / "cams" / s / "poses" / f"{fid}.txt", p)
        trimesh.Trimesh(apply(small, mesh.vertices), mesh.faces).export(moved / f"{s}.ply")
    for folder, align, tol in ((moved / "cams", "sim3", 1e-3), (moved, "sim3+icp", 0.02)):
        got = run_benchmark(rooms, [ExternalResults(folder, f"m-{align}", align=align)], tmp_path / align, CFG,
                            progress=False).rows
        for r in got:
            want = rows[r["scene"]]
            assert r["status"] == "ok" and r["align"] == align, r.get("error")
            assert r["fscore"] == pytest.approx(want["fscore"], abs=tol), (align, r["align_from"])
        if align == "sim3":
            assert all(r["align_scale"] == pytest.approx(1 / 0.4) and r["align_from"] == "cameras (8)" for r in got)
        else:
            assert all(r["align_scale"] == pytest.approx(1 / 1.7, rel=0.01) and r["align_from"] == "surface" for r in got)
    unaligned = run_benchmark(rooms, [ExternalResults(moved, "raw")], tmp_path / "raw", CFG, progress=False).rows
    assert all(r["fscore"] < 0.5 and r["align"] == "none" for r in unaligned)  # the check can fail
