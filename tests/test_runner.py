"""`reconbench run`: the oracle end to end, resume, shards, failures, the result store."""
import json

import numpy as np
import pandas as pd
import pytest

from bench.cli import main
from bench.evaluate import EvalConfig
from store.files import read_depth_png, write_depth_png
from store.layout import method_dir_name
from bench.runner import PeakMemory, parse_shard, run_benchmark, shard_scenes
from helpers import GTMesh, PlaneDataset
from methods.base import Reconstruction


@pytest.fixture(scope="module")
def oracle_run(quick_data, tmp_path_factory):
    """The oracle through the CLI, scored with the culled protocol (F about 0.98 here).
    Under the atlas protocol it sits near the 0.95 line on these 20-frame scenes (0.93 to
    0.97 depending on geometry.tsdf_to_mesh's max_jump): that protocol's trim re-fuses the
    rendered mesh, which loses a strip at every frustum and depth-range border again."""
    out = tmp_path_factory.mktemp("out")
    code = main(["run", "--methods", "gt-tsdf", "--quick", "--data-dir", str(quick_data), "--out", str(out),
                 "--protocol", "culled", "--no-progress"])
    return code, out


def test_oracle_run_writes_every_artefact(oracle_run):
    code, out = oracle_run
    assert code == 0
    scenes = sorted(p.name for p in (out / "gt-tsdf").iterdir())
    assert scenes == ["synth_test_0000", "synth_test_0001"]
    for s in scenes:
        d = out / "gt-tsdf" / s
        for f in ("mesh.ply", "tsdf.npz", "metrics.json", "frames.csv"):
            assert (d / f).is_file(), f
        pngs = sorted((d / "depth").glob("*.png"))
        assert len(pngs) == 20  # every evaluated frame, mesh-rendered for an oracle
        row = json.loads((d / "metrics.json").read_text())["row"]
        assert row["status"] == "ok" and row["depth_from"] == "mesh" and row["l1_source"] == "tsdf"
        assert row["seconds"] > 0 and np.isfinite(row["peak_mb"])
    for f in ("leaderboard.md", "leaderboard.csv", "scenes.csv", "report.md", "report.html"):
        assert (out / f).is_file(), f
    plots = {p.name for p in (out / "plots").glob("*.png")}
    assert {"fscore_absrel.png", "precision_recall.png", "heatmap_fscore.png"} <= plots
    report = (out / "report.md").read_text()
    assert "mesh protocol `culled`" in report
    for s in scenes:  # every scene: its pictures and the coloured meshes, in the report
        for f in ("top.png", "camera.png", "depth.png", "gt-tsdf.accuracy.ply", "gt-tsdf.completeness.ply"):
            assert (out / "plots" / s / f).is_file(), f
            assert f"plots/{s}/{f})" in report


def test_scenes_csv_holds_each_number_of_metrics_json_under_the_same_name(oracle_run):
    _, out = oracle_run
    scenes = pd.read_csv(out / "scenes.csv").set_index("scene")
    for d in sorted((out / "gt-tsdf").iterdir()):
        row = json.loads((d / "metrics.json").read_text())["row"]
        assert {"depth_from", "mesh_abs_rel", "mesh_completeness"} <= set(row) and "abs_rel" not in row
        extra = [c for c in scenes.columns if c not in row]
        assert scenes.loc[d.name, extra].isna().all(), extra  # columns other methods have stay empty here
        for key, v in row.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v):
                assert scenes.loc[d.name, key] == pytest.approx(v, rel=1e-12), key


def test_every_result_file_has_the_mode_of_a_plain_file(oracle_run):
    """Rows, meshes, TSDFs, depth PNGs, previews, the GT cache, plots and reports: all
    written by geometry.files.atomic_write, all 0o666 less the umask (0644 under 022)."""
    import os
    import stat

    from geometry.files import FILE_MODE

    _, out = oracle_run
    mask = os.umask(0)
    os.umask(mask)
    assert FILE_MODE == 0o666 & ~mask
    files = [p for p in out.rglob("*") if p.is_file()]
    kinds = {p.suffix for p in files}
    assert {".json", ".ply", ".npz", ".png", ".csv", ".md", ".html"} <= kinds, kinds
    assert any("gt" == p.relative_to(out).parts[0] for p in files)  # the GT cache is there too
    modes = {str(p.relative_to(out)): oct(stat.S_IMODE(p.stat().st_mode)) for p in files}
    assert set(modes.values()) == {oct(FILE_MODE)}, {k: v for k, v in modes.items() if v != oct(FILE_MODE)}


def test_oracle_scores_near_perfect_on_the_tiny_split(oracle_run):
    _, out = oracle_run
    board = pd.read_csv(out / "leaderboard.csv")
    r = board[board["method"] == "gt-tsdf"].iloc[0]
    assert r["fscore"] >= 0.95
    assert r["abs_rel"] <= 0.02
    assert r["l1"] < 0.02  # the oracle fuses what the GT TSDF fuses
    assert r["fscore_ci_low"] <= r["fscore"] <= r["fscore_ci_high"]
    assert r["abs_rel_ci_low"] <= r["abs_rel"] <= r["abs_rel_ci_high"]
    assert r["scenes"] == "2/2"


def test_depth_pngs_are_uint16_millimetres(tmp_path):
    d = np.array([[0.0, 1.2344], [2.5, 70.0]], np.float32)
    write_depth_png(tmp_path / "d.png", d)
    from PIL import Image

    assert np.asarray(Image.open(tmp_path / "d.png")).dtype == np.uint16
    np.testing.assert_allclose(read_depth_png(tmp_path / "d.png"), [[0, 1.234], [2.5, 0]], atol=1e-6)


def test_a_method_name_with_a_variant_gets_a_safe_folder():
    assert method_dir_name("volumefusion:conv3d") == "volumefusion+conv3d"
    with pytest.raises(ValueError, match="cannot name a results folder"):
        method_dir_name("a/b")


def test_shards_split_scenes_without_overlap():
    names = [f"s{i}" for i in range(7)]
    parts = [shard_scenes(names, (k, 3)) for k in (1, 2, 3)]
    assert sorted(sum(parts, [])) == names and parts[1] == ["s1", "s4"]
    assert parse_shard("2/3") == (2, 3)
    with pytest.raises(ValueError, match="K/N"):
        parse_shard("3")
    with pytest.raises(ValueError, match="1 <= K <= N"):
        parse_shard("4/3")


def test_peak_memory_sees_an_allocation():
    with PeakMemory() as mem:
        a = np.ones(200 * 2**20 // 8)  # 200 MB, touched
        import time

        time.sleep(0.05)
        del a
    assert 150 < mem.peak_mb < 400


def test_peak_memory_sees_a_block_allocated_after_a_larger_one_was_freed():
    """400 MB of small heap blocks freed (a live block above them keeps the heap from
    shrinking, so the pages stay resident), then 100 MB allocated and freed at once: RSS
    growth over the start (the former measure) saw about 1 MB; the high-water mark after
    the freed memory is handed back sees the 100 MB."""
    chunks = [bytearray(4000) for _ in range(100_000)]
    pin = bytearray(4000)  # noqa: F841 - holds the top of the heap
    del chunks
    with PeakMemory() as mem:
        block = [bytearray(4000) for _ in range(25_000)]
        del block
    assert 80 < mem.peak_mb < 140, mem.how


# ---------------------------------------------------------------- cheap in-memory runs


class TinyDataset:
    """Three in-memory rendered rooms (8 frames, 60 x 80), as a reader would give them."""

    name = "tiny"

    def __init__(self, n=3):
        from bench.synthetic import make_scene

        self.scenes = {f"room{i}": make_scene(seed=i, n_frames=8, hw=(60, 80), name=f"room{i}") for i in range(n)}
        self.scene_names = list(self.scenes)

    def load_scene(self, name):
        return self.scenes[name]


@pytest.fixture(scope="module")
def tiny():
    return TinyDataset()


def test_rerun_skips_finished_scenes_and_a_changed_config_runs_again(tiny, tmp_path):
    cfg = EvalConfig(frame_stride=2)
    first = run_benchmark(tiny, [GTMesh()], tmp_path, cfg, progress=False)
    assert (first.ran, first.skipped, first.failed) == (3, 0, 0)
    stamp = (tmp_path / "gt-mesh" / "room1" / "metrics.json").stat().st_mtime_ns
    GTMesh.calls = 0
    again = run_benchmark(tiny, [GTMesh()], tmp_path, cfg, progress=False)
    assert (again.ran, again.skipped, GTMesh.calls) == (0, 3, 0)
    assert (tmp_path / "gt-mesh" / "room1" / "metrics.json").stat().st_mtime_ns == stamp
    assert [r["fscore"] for r in again.rows] == [r["fscore"] for r in first.rows]
    changed = run_benchmark(tiny, [GTMesh(config={"version": 2})], tmp_path, cfg, progress=False)
    assert (changed.ran, changed.skipped, GTMesh.calls) == (3, 0, 3)
    other_eval = run_benchmark(tiny, [GTMesh(config={"version": 2})], tmp_path, EvalConfig(frame_stride=3), progress=False)
    assert other_eval.ran == 3  # evaluation settings are part of the cache key


def test_a_perfect_mesh_scores_perfectly(tiny, tmp_path):
    rows = run_benchmark(tiny, [GTMesh()], tmp_path, EvalConfig(frame_stride=4), progress=False).rows
    for r in rows:
        assert r["status"] == "ok" and r["depth_from"] == "mesh" and r["frames_evaluated"] == 2
        # the same mesh rendered at the same cameras: only silhouette pixels can differ
        assert r["mesh_abs_rel"] < 1e-4 and r["mesh_abs_diff"] < 1e-3
        # every predicted point lies on the GT (recall is partial: make_scene's GT mesh holds
        # surfaces that no evaluated camera sees)
        assert r["prec"] > 0.99 and r["acc"] < 0.02
        assert r["l1"] < 0.01
        assert r["l1_source"] == "mesh-fused"


def test_shards_run_apart_and_report_merges_them(tiny, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    s1 = run_benchmark(tiny, [GTMesh()], a, EvalConfig(frame_stride=4), shard=(1, 2), progress=False)
    s2 = run_benchmark(tiny, [GTMesh()], b, EvalConfig(frame_stride=4), shard=(2, 2), progress=False)
    assert sorted(r["scene"] for r in s1.rows) == ["room0", "room2"] and [r["scene"] for r in s2.rows] == ["room1"]
    assert main(["report", str(a), str(b)]) == 0
    scenes = pd.read_csv(a / "scenes.csv")
    assert sorted(scenes["scene"]) == ["room0", "room1", "room2"]
    assert pd.read_csv(a / "leaderboard.csv").iloc[0]["scenes"] == "3/3"
    # shards of a job array writing into one folder merge the same way
    run_benchmark(tiny, [GTMesh()], a, EvalConfig(frame_stride=4), shard=(2, 2), progress=False)
    assert main(["report", str(a)]) == 0
    assert len(pd.read_csv(a / "scenes.csv")) == 3


def test_a_method_raising_on_one_scene_is_recorded_and_the_run_goes_on(tiny, tmp_path):
    summary = run_benchmark(tiny, [GTMesh(fail_on={"room1"})], tmp_path, EvalConfig(frame_stride=4), progress=False)
    by_scene = {r["scene"]: r for r in summary.rows}
    assert summary.failed == 1
    assert by_scene["room1"]["status"] == "failed"
    assert by_scene["room1"]["error"] == "RuntimeError: cannot handle room1"
    assert by_scene["room0"]["status"] == by_scene["room2"]["status"] == "ok"
    stored = json.loads((tmp_path / "gt-mesh" / "room1" / "metrics.json").read_text())
    assert "Traceback" in stored["traceback"]
    # a failed scene is tried again on the next run
    again = run_benchmark(tiny, [GTMesh()], tmp_path, EvalConfig(frame_stride=4), progress=False)
    assert (again.ran, again.skipped, again.failed) == (1, 2, 0)


class Empty(GTMesh):
    """An empty mesh on room0, nothing at all on room1, no mesh (only depth) on room2."""

    name = "empty"

    def reconstruct(self, scene, progress=False):
        import trimesh

        from methods.base import DepthPrediction

        if scene.name == "room0":
            return Reconstruction(mesh=trimesh.Trimesh())
        if scene.name == "room1":
            return Reconstruction()
        f = scene.frame(0)
        return Reconstruction(depths={f.frame_id: DepthPrediction(f.depth.copy(), f.K_depth)})


def test_an_empty_reconstruction_scores_zero_at_the_cap_and_counts_in_the_means(tiny, tmp_path):
    summary = run_benchmark(tiny, [Empty(), GTMesh(fail_on={"room1"})], tmp_path, EvalConfig(frame_stride=4),
                            progress=False)
    rows = {(r["method"], r["scene"]): r for r in summary.rows}
    empty = [rows["empty", s] for s in ("room0", "room1", "room2")]
    assert [r["empty"] for r in empty] == ["empty mesh", "no output (no mesh, depth or TSDF)", "no mesh"]
    for r in empty:  # ok rows: an empty reconstruction is a result, not a crash
        assert r["status"] == "ok" and r["error"] == ""
        assert (r["prec"], r["recall"], r["fscore"]) == (0.0, 0.0, 0.0)
        assert r["acc"] == r["comp"] == 1.0  # the protocol's cap, so the mean stays finite
        assert r["l1"] > 0.1 and r["l1_source"] in ("empty", "none")
    assert empty[0]["mesh_completeness"] == empty[1]["mesh_completeness"] == 0.0
    assert empty[2]["own_completeness"] > 0  # its one depth map still scores in 2D
    crashed = rows["gt-mesh", "room1"]  # a crash: failed, with its reason, scored as empty
    assert crashed["status"] == "failed" and crashed["error"].startswith("RuntimeError")
    assert (crashed["fscore"], crashed["acc"], crashed["mesh_completeness"]) == (0.0, 1.0, 0.0)
    assert summary.failed == 1
    from reports.leaderboard import leaderboard_frame, markdown_tables, scene_frame

    frame = leaderboard_frame(scene_frame(summary.rows)).set_index("method")
    assert frame.loc["empty", "fscore"] == 0.0 and frame.loc["empty", "acc"] == 1.0
    assert frame.loc["empty", "scenes"] == "3/3 (3 empty)" and bool(frame.loc["empty", "complete"])
    ok_f = [rows["gt-mesh", s]["fscore"] for s in ("room0", "room2")]
    assert frame.loc["gt-mesh", "fscore"] == pytest.approx((sum(ok_f) + 0.0) / 3)  # the crash counts as F = 0
    md = markdown_tables(leaderboard_frame(scene_frame(summary.rows)))
    line = next(x for x in md.splitlines() if x.startswith("| gt-mesh"))
    assert "**" not in line and "2/3 †" in line  # a method that crashed is never bold
    assert md.count("`depth from`:") == 1 and md.count("†: not every scene") == 1


def test_the_cli_exits_0_when_every_scene_has_a_row_empty_ones_included(tiny, tmp_path, monkeypatch):
    from bench.commands import run as run_cmd

    monkeypatch.setattr(run_cmd, "select_methods", lambda *a, **k: ([Empty()], [], False))
    monkeypatch.setattr("bench.datasets.open_dataset", lambda *a, **k: tiny)
    assert main(["run", "--out", str(tmp_path), "--no-pictures", "--no-progress", "--eval-stride", "4"]) == 0
    assert "## Empty reconstructions" in (tmp_path / "report.md").read_text()
    monkeypatch.setattr(run_cmd, "select_methods", lambda *a, **k: ([GTMesh(fail_on={"room2"})], [], False))
    assert main(["run", "--out", str(tmp_path / "b"), "--no-pictures", "--no-progress", "--eval-stride", "4"]) == 1
    assert (tmp_path / "b" / "report.md").is_file()  # the report is still written


def test_cli_run_exit_code_says_a_scene_failed(quick_data, tmp_path):
    from methods.base import registered_methods

    class Flaky(GTMesh):
        name = "flaky"

        def __init__(self, variant=None, device="cpu", checkpoint=None, config=None):
            super().__init__(variant, device, checkpoint, config, fail_on={"synth_test_0001"})

    class CudaOnly(GTMesh):
        name = "cuda-only"
        needs_cuda = True

    with registered_methods({"flaky": Flaky, "cuda-only": CudaOnly}, only=True):  # the run's default: every method
        code = main(["run", "--quick", "--data-dir", str(quick_data), "--out", str(tmp_path), "--no-progress",
                     "--eval-stride", "5", "--no-pictures"])
    assert code == 1
    rows = pd.read_csv(tmp_path / "scenes.csv")
    assert set(rows["method"]) == {"flaky"}  # the CUDA-only method was skipped on CPU, not run
    failed = rows[rows["status"] == "failed"]
    assert list(failed["scene"]) == ["synth_test_0001"]
    assert "cannot handle synth_test_0001" in (tmp_path / "report.md").read_text()
    assert "skipped cuda-only: needs CUDA" in (tmp_path / "report.md").read_text()


class ShiftedDepth(GTMesh):
    """Depth 3 cm behind the GT, predicted at half resolution, for frames 0-3 only."""

    name = "shifted-depth"

    def reconstruct(self, scene, progress=False):
        from geometry.camera import scale_intrinsics
        from methods.base import DepthPrediction

        K_half = scale_intrinsics(scene.K_depth, scene.depth_hw, (30, 40))
        depths = {fid: DepthPrediction(np.full((30, 40), 2.03, np.float32), K_half) for fid in scene.frame_ids[:4]}
        return Reconstruction(depths=depths)


def test_own_depth_is_resampled_to_the_gt_camera_and_scored_there(tmp_path):
    r = run_benchmark(PlaneDataset(), [ShiftedDepth()], tmp_path, progress=False).rows[0]
    assert r["status"] == "ok" and r["depth_from"] == "own"
    assert r["own_abs_diff"] == pytest.approx(0.03, abs=1e-5)
    assert r["own_abs_rel"] == pytest.approx(0.03 / 2.03, rel=1e-4)  # supplement: over the prediction
    assert r["own_completeness"] == pytest.approx(4 / 5)  # the frame without a prediction scores as empty
    assert "predicted depth for 4 of 5" in r["notes"]
    assert r["fscore"] == 0.0 and r["acc"] == 1.0 and r["empty"] == "no mesh"  # no mesh: scored as empty in 3D
    stored = read_depth_png(tmp_path / "shifted-depth" / "plane" / "depth" / "0.png")
    assert stored.shape == (60, 80) and np.allclose(stored, 2.03)
    atlas = run_benchmark(PlaneDataset(), [ShiftedDepth()], tmp_path / "a", EvalConfig(convention="atlas"),
                          progress=False).rows[0]
    assert atlas["own_abs_rel"] == pytest.approx(0.03 / 2.0, rel=1e-4)  # Atlas: over the GT


class MeshAndDepthBefore(GTMesh):
    """The GT plane as its mesh (after fusion) and depth 3 cm behind it (before fusion),
    with depth_from 'mesh', as VolumeFusion returns them."""

    name = "mesh-and-before"

    def reconstruct(self, scene, progress=False):
        from methods.base import DepthPrediction

        depths = {fid: DepthPrediction(np.full(scene.depth_hw, 2.03, np.float32), scene.K_depth) for fid in scene.frame_ids}
        return Reconstruction(mesh=scene.mesh(), depths=depths, depth_from="mesh")


def test_depth_from_mesh_scores_the_mesh_and_keeps_the_depth_before_fusion(tmp_path):
    from reports.leaderboard import leaderboard_frame, scene_frame

    r = run_benchmark(PlaneDataset(), [MeshAndDepthBefore()], tmp_path, progress=False).rows[0]
    assert r["status"] == "ok" and r["depth_from"] == "mesh"
    assert r["own_abs_diff"] == pytest.approx(0.03, abs=1e-5)  # the depth before fusion, kept in the row
    assert r["mesh_abs_diff"] < 1e-3  # the mesh is the plane
    df = scene_frame([r])  # scenes.csv: the row's columns under the row's names
    assert df["own_abs_diff"].iloc[0] == r["own_abs_diff"] and df["mesh_abs_diff"].iloc[0] == r["mesh_abs_diff"]
    assert "abs_diff" not in df
    assert leaderboard_frame(df)["abs_diff"].iloc[0] == pytest.approx(r["mesh_abs_diff"])  # the board shows the mesh's
    stored = read_depth_png(tmp_path / "mesh-and-before" / "plane" / "depth" / "0.png")
    assert np.allclose(stored[stored > 0], 2.0, atol=1e-3)  # the stored depth is the scored one: the mesh's


def test_cli_paper_runs_the_methods_and_writes_the_tables(quick_data, tmp_path):
    code = main(["paper", "--quick", "--data-dir", str(quick_data), "--out", str(tmp_path), "--no-progress",
                 "--eval-stride", "5", "--methods", "gt-tsdf"])
    assert code == 0
    md = (tmp_path / "paper.md").read_text()
    assert "gt-tsdf (oracle: GT depth fused)" in md and "`volumefusion` (not run)" in md
    assert "**two stage is better than single stage (Atlas)** (`volumefusion` vs `atlas`): **not run**" in md
    page = (tmp_path / "paper.html").read_text()
    assert '<i style="color:grey">' in page and '<img alt="Meshes of synth_test_0000' in page
    assert (tmp_path / "report.md").exists()  # the usual report comes with it
