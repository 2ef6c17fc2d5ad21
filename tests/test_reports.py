"""Reports are built from stored rows only: leaderboards, intervals, plots, report.md."""
import json

import numpy as np
import pandas as pd
import pytest
import trimesh

from bench.cli import main
from store.files import write_mesh
from store.results import SceneResult
from store.results import load_rows
from reports.leaderboard import bootstrap_ci, leaderboard_frame, scene_frame
from reports.page import write_report


def row(method, scene, **metrics):
    base = dict(dataset="tiny", scene=scene, method=method, label=method, protocol="atlas", convention="supplement",
                status="ok", error="", seconds=2.0, peak_mb=100.0)
    return {**base, **metrics}


def store(out, rows):
    for r in rows:
        SceneResult(out, r["method"], r["scene"]).save_row(r, {"config_hash": "x"})


ROWS = [
    # a method with its own depth maps: the leaderboard reads own_abs_rel, not mesh_abs_rel
    row("own", "s0", own_abs_rel=0.10, own_abs_diff=0.2, own_sq_rel=0.01, own_rmse=0.3, mesh_abs_rel=0.5,
        mesh_abs_diff=0.9, mesh_sq_rel=0.9, mesh_rmse=0.9, depth_from="own", fscore=0.5, prec=0.6, recall=0.4, acc=0.1, comp=0.2, l1=0.3),
    row("own", "s1", own_abs_rel=0.20, own_abs_diff=0.2, own_sq_rel=0.01, own_rmse=0.3, mesh_abs_rel=0.5,
        mesh_abs_diff=0.9, mesh_sq_rel=0.9, mesh_rmse=0.9, depth_from="own", fscore=0.7, prec=0.8, recall=0.6, acc=0.1, comp=0.2, l1=0.3,
        seconds=4.0, peak_mb=300.0),
    # a mesh-only method: its 2D columns come from the mesh-rendered depth
    row("meshy", "s0", mesh_abs_rel=0.04, mesh_abs_diff=0.1, mesh_sq_rel=0.005, mesh_rmse=0.2, depth_from="mesh",
        fscore=0.9, prec=0.9, recall=0.9, acc=0.05, comp=0.05, l1=0.1),
    row("meshy", "s1", status="failed", error="RuntimeError: boom", depth_from="none"),
]


def test_leaderboard_picks_the_depth_source_and_counts_a_failed_scene_as_empty():
    board = leaderboard_frame(scene_frame(ROWS)).set_index("method")
    assert board.loc["own", "abs_rel"] == pytest.approx(0.15)  # own depth, mean over 2 scenes
    assert board.loc["own", "depth_from"] == "own"
    # AbsRel is undefined on the failed scene (no depth): the mean of the one scene it has, counted
    assert board.loc["meshy", "abs_rel"] == pytest.approx(0.04) and board.loc["meshy", "abs_rel_n"] == 1
    assert board.loc["meshy", "depth_from"] == "mesh"
    # the failed scene (stored without scores) counts as the empty reconstruction: F = 0 there
    assert board.loc["meshy", "scenes"] == "1/2" and board.loc["meshy", "fscore"] == pytest.approx(0.45)
    assert board.loc["own", "seconds_per_scene"] == pytest.approx(3.0)
    assert board.loc["own", "peak_mb"] == pytest.approx(300.0)  # the peak over scenes


def test_bootstrap_interval_brackets_the_mean_and_collapses_on_constant_scenes():
    lo, hi = bootstrap_ci(np.full(5, 0.7))
    assert lo == pytest.approx(0.7) and hi == pytest.approx(0.7)
    v = np.random.default_rng(0).uniform(0, 1, 30)
    lo, hi = bootstrap_ci(v)
    assert lo < v.mean() < hi and hi - lo < 0.4
    # a bootstrap of n scenes has the spread of the mean: about 2 x 1.96 x std / sqrt(n)
    assert hi - lo == pytest.approx(2 * 1.96 * v.std() / np.sqrt(len(v)), rel=0.25)
    assert all(np.isnan(bootstrap_ci(np.array([]))))


def test_report_rebuilds_everything_from_stored_rows(tmp_path):
    store(tmp_path, ROWS)
    assert main(["report", str(tmp_path)]) == 0
    md = (tmp_path / "leaderboard.md").read_text()
    assert "mesh protocol `atlas`, depth convention `supplement`" in md
    # meshy failed 1 of 2 scenes: its 0.040 is over the one scene with depth (said so) and not ranked
    # against own's mean over both (issue 13, item 6)
    assert "| meshy | 0.040 (1/2) |" in md and "1/2 †" in md
    assert "| own | **0.150** |" in md  # best AbsRel among the methods that ran every scene
    board = pd.read_csv(tmp_path / "leaderboard.csv")
    for c in ("fscore_ci_low", "fscore_ci_high", "abs_rel_ci_low", "abs_rel_ci_high"):
        assert c in board
    assert (board["fscore_ci_low"] <= board["fscore"]).all() and (board["fscore"] <= board["fscore_ci_high"]).all()
    assert len(pd.read_csv(tmp_path / "scenes.csv")) == 4
    report = (tmp_path / "report.md").read_text()
    assert "meshy on s1: RuntimeError: boom" in report
    for p in ("fscore_absrel.png", "precision_recall.png", "heatmap_fscore.png"):
        assert (tmp_path / "plots" / p).stat().st_size > 1000
    # the report reads rows, it never recomputes: an edited row changes the table
    f = tmp_path / "own" / "s0" / "metrics.json"
    data = json.loads(f.read_text())
    data["row"]["own_abs_rel"] = 0.30
    f.write_text(json.dumps(data))
    assert main(["report", str(tmp_path)]) == 0
    assert "| own | **0.250** |" in (tmp_path / "leaderboard.md").read_text()


def test_report_of_a_folder_without_results_names_it(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "nothing: no such results folder" in capsys.readouterr().err


def test_infinite_distances_survive_the_json_round_trip(tmp_path):
    store(tmp_path, [row("empty", "s0", acc=float("inf"), fscore=0.0, status="failed", error="method returned an empty mesh")])
    rows = write_report(tmp_path)["rows"]
    assert rows[0]["acc"] == float("inf")


def _plane(z):
    return trimesh.Trimesh([[-5, -5, z], [5, -5, z], [5, 5, z], [-5, 5, z]], [[0, 1, 2], [0, 2, 3]])


CAM = {"K": [[80.0, 0, 39.5], [0, 80.0, 29.5], [0, 0, 1]], "cam_to_world": np.eye(4).tolist(), "hw": [60, 80]}


def test_raycast_picture_is_grey_where_the_mesh_is_and_white_elsewhere(tmp_path):
    from reports.render import render_meshes

    m = _plane(2.0)
    m.vertices[:, 0] = np.clip(m.vertices[:, 0], 0, 5)  # the plane covers the right half only
    write_mesh(tmp_path / "p.ply", m)
    (img,), used = render_meshes([tmp_path / "p.ply"], CAM, "raycast")
    assert "raycasting" in used
    h, w, _ = img.shape
    assert (img[:, : w // 2 - 2] == 255).all()
    assert (img[:, w // 2 + 2 :] < 255).all()


def test_offscreen_renderer_failure_falls_back_to_raycasting(tmp_path, monkeypatch):
    import reports.render as render

    write_mesh(tmp_path / "p.ply", _plane(2.0))
    monkeypatch.setattr(render.sys, "executable", "/bin/false")  # the child "crashes"
    monkeypatch.setattr(render, "_FILAMENT_FAILED", {})  # this process has not tried it yet
    (img,), used = render.render_meshes([tmp_path / "p.ply"], CAM, "open3d")
    assert used.startswith("fallback: shaded raycasting") and (img < 255).all()


def _table_lines(md):
    return [line for line in md.splitlines() if line.startswith("|")]


def test_only_methods_that_ran_every_scene_are_ranked_and_the_others_are_marked():
    from reports.leaderboard import PARTIAL_MARK, markdown_tables

    rows = [row("oracle", s, acc=0.02, prec=0.95, fscore=0.95, depth_from="mesh") for s in ("s0", "s1")]
    # ran one of the two scenes (the other failed), and that one was easy: better Acc and Prec
    rows += [row("half", "s0", acc=0.01, prec=0.99, fscore=0.9, depth_from="mesh"),
             row("half", "s1", status="failed", error="boom", depth_from="none")]
    board = leaderboard_frame(scene_frame(rows))
    assert dict(zip(board["method"], board["complete"])) == {"half": False, "oracle": True}
    md = markdown_tables(board)
    half = next(line for line in _table_lines(md) if line.startswith("| half "))
    oracle = next(line for line in _table_lines(md) if line.startswith("| oracle "))
    assert "**" not in half and f"1/2 {PARTIAL_MARK}" in half
    assert "**0.020**" in oracle and "**0.950**" in oracle  # the best Acc and Prec among complete methods
    assert "not ranked" in md


def test_a_shards_tables_say_they_are_a_shard(tiny_rows_shard):
    from reports.leaderboard import markdown_tables

    md = markdown_tables(leaderboard_frame(scene_frame(tiny_rows_shard)))
    assert "partial: 2 of the split's 4 scenes** (shard 1/2)" in md
    merged = tiny_rows_shard + [dict(r, scene=r["scene"] + "b", shard="2/2") for r in tiny_rows_shard]
    assert "partial" not in markdown_tables(leaderboard_frame(scene_frame(merged)))


@pytest.fixture
def tiny_rows_shard():
    return [row("m", s, fscore=0.9, split_scenes=4, shard="1/2", depth_from="mesh") for s in ("s0", "s2")]


def test_a_label_with_a_line_break_and_a_bar_keeps_the_table_whole(tmp_path):
    rows = [row("evil", "s0", label="evil\n| injected | row", fscore=0.5, depth_from="mesh"),
            row("good", "s0", fscore=0.6, depth_from="mesh")]
    store(tmp_path, rows)
    assert main(["report", str(tmp_path)]) == 0
    lines = _table_lines((tmp_path / "leaderboard.md").read_text())
    assert len(lines) == 4  # header, rule, two methods
    cells = {len(line.replace("\\|", "").split("|")) for line in lines}
    assert len(cells) == 1  # every line has as many cells as the header
    assert any(line.startswith("| evil \\| injected \\| row |") for line in lines)


def test_rows_written_before_depth_from_report_their_own_depth_as_before(tmp_path):
    """An old metrics.json: depth_source, the own depth's figures unprefixed."""
    old = row("old", "s0", abs_rel=0.10, completeness=0.3, abs_rel_pooled=0.11, n_valid=7, mesh_abs_rel=0.5,
              depth_source="method", fscore=0.5)
    store(tmp_path, [old])
    (r,) = load_rows(tmp_path)
    assert (r["depth_from"], r["own_abs_rel"], r["own_completeness"]) == ("own", 0.10, 0.3)
    assert (r["own_abs_rel_pooled"], r["own_n_valid"], r["mesh_abs_rel"]) == (0.11, 7, 0.5)
    assert "abs_rel" not in r and "depth_source" not in r
    board = leaderboard_frame(scene_frame([r])).set_index("method")
    assert board.loc["old", "abs_rel"] == pytest.approx(0.10) and board.loc["old", "depth_from"] == "own"


def test_rows_written_when_the_own_depth_was_called_method_report_the_same_numbers(tmp_path):
    """An old metrics.json: depth_from 'method', the own depth's figures as depth_abs_rel, ..."""
    old = row("old", "s0", depth_abs_rel=0.10, depth_completeness=0.3, depth_abs_rel_pooled=0.11, mesh_abs_rel=0.5,
              depth_from="method", fscore=0.5)
    store(tmp_path, [old])
    (r,) = load_rows(tmp_path)
    assert (r["depth_from"], r["own_abs_rel"], r["own_completeness"], r["own_abs_rel_pooled"]) == ("own", 0.10, 0.3, 0.11)
    assert not any(k.startswith("depth_") and k != "depth_from" for k in r)
    board = leaderboard_frame(scene_frame([r])).set_index("method")
    assert board.loc["old", "abs_rel"] == pytest.approx(0.10) and board.loc["old", "completeness"] == pytest.approx(0.3)


def test_the_precision_recall_legend_sits_off_the_data(tmp_path, monkeypatch):
    import reports.plots as plots

    boxes, real = {}, plots._save

    def grab(fig, path):
        fig.canvas.draw()
        ax = fig.axes[0]
        boxes["axes"], boxes["legend"] = ax.get_window_extent(), ax.get_legend().get_window_extent()
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", grab)
    rows = [row(m, s, prec=p, recall=r, fscore=0.5, depth_from="mesh")
            for m, p, r in (("a", 0.1, 0.1), ("b", 0.9, 0.95), ("c", 0.2, 0.9)) for s in ("s0", "s1")]
    assert plots.precision_recall_plot(scene_frame(rows), tmp_path) is not None
    assert boxes["legend"].x0 >= boxes["axes"].x1  # right of the axes: no point can lie under it
    assert plots.threshold_plot(scene_frame(rows), tmp_path) is None  # no threshold curve in these rows


def test_a_failed_row_stored_before_the_missing_policy_counts_as_empty_in_the_means(tmp_path):
    """An old metrics.json of a crash holds no scores: on read it gets an empty
    reconstruction's (F 0, Acc at the 1 m cap), so the method's mean is over both scenes."""
    store(tmp_path, [row("m", "s0", fscore=0.8, acc=0.02, depth_from="mesh"),
                     row("m", "s1", status="failed", error="RuntimeError: boom")])
    rows = {r["scene"]: r for r in load_rows(tmp_path)}
    assert (rows["s1"]["fscore"], rows["s1"]["acc"], rows["s1"]["error"]) == (0.0, 1.0, "RuntimeError: boom")
    board = leaderboard_frame(scene_frame(list(rows.values()))).set_index("method")
    assert board.loc["m", "fscore"] == pytest.approx(0.4) and board.loc["m", "acc"] == pytest.approx(0.51)
    assert board.loc["m", "scenes"] == "1/2" and not board.loc["m", "complete"]


def test_rows_at_two_frame_selections_are_two_tables_titled_by_their_rule():
    from reports.leaderboard import markdown_tables

    rows = [row("m", s, fscore=0.5, depth_from="mesh", key_frames="key frames 0.1 m / 15 deg") for s in ("s0", "s1")]
    rows += [row("m", s, fscore=0.3, depth_from="mesh", key_frames="all frames, stride 5") for s in ("s0", "s1")]
    board = leaderboard_frame(scene_frame(rows))
    assert sorted(board["fscore"]) == pytest.approx([0.3, 0.5])  # never averaged across selections
    md = markdown_tables(board)
    assert "**tiny** (key frames 0.1 m / 15 deg) - mesh protocol" in md and "**tiny** (all frames, stride 5)" in md
    # rows stored before the rule was recorded keep their one table, untitled by it
    assert "**tiny** - mesh protocol" in markdown_tables(leaderboard_frame(scene_frame(ROWS)))
