"""One way to average (reports.means): the leaderboard and the paper's tables give the same
means, count a failed scene as the empty reconstruction, say over how many scenes an
undefined metric is, and bold only methods with an ok row on every scene."""
import math

import numpy as np
import pytest

from bench.runner import run_benchmark
from helpers import GTMesh
from reports.leaderboard import leaderboard_frame, markdown_tables, scene_frame
from reports.means import RULE, Mean, scene_mean
from reports.page import write_report
from reports.paper import paper_markdown
from store.results import load_rows


class ThreeRooms:
    """Three small rendered rooms (8 frames, 60 x 80), r0, r1, r2."""

    name = "rooms"
    scene_names = ["r0", "r1", "r2"]

    def load_scene(self, name):
        from bench.synthetic import make_scene

        return make_scene(seed=int(name[1]), n_frames=8, hw=(60, 80), name=name)


def _cells(md: str, method: str) -> dict[str, str]:
    """header -> cell of `method`'s line in the first markdown table of `md` that has one."""
    lines = md.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"| {method} |"):
            start = max(j for j in range(i) if lines[j].startswith("|---")) - 1
            header = [c.strip() for c in lines[start].strip("|").split("|")]
            return dict(zip(header, (c.strip() for c in line.strip("|").split("|"))))
    raise AssertionError(f"no line of {method} in:\n{md}")


def _number(cell: str) -> float:
    return float(cell.strip("*").split()[0])


def test_a_method_failing_one_scene_of_three_has_the_same_mean_f_in_the_leaderboard_and_the_paper(tmp_path):
    run_benchmark(ThreeRooms(), [GTMesh(fail_on={"r1"})], tmp_path, progress=False)
    rows = load_rows(tmp_path)
    by_scene = {r["scene"]: r for r in rows}
    assert by_scene["r1"]["status"] == "failed" and by_scene["r1"]["fscore"] == 0.0  # scored as empty
    assert by_scene["r0"]["fscore"] > 0.5 and by_scene["r2"]["fscore"] > 0.5
    expected = sum(r["fscore"] for r in rows) / 3

    write_report(tmp_path, pictures=False)
    board_f = _number(_cells((tmp_path / "leaderboard.md").read_text(), "gt-mesh")["F-score"])
    paper_md, _ = paper_markdown(rows, "t")
    paper_f = _number(_cells(paper_md, "gt-mesh")["F-score"])
    assert board_f == paper_f == pytest.approx(expected, abs=5e-4)
    assert _cells(paper_md, "gt-mesh")["scenes"] == "2/3"
    assert RULE in (tmp_path / "leaderboard.md").read_text() and RULE in paper_md


def test_a_metric_undefined_on_a_scene_is_left_out_and_the_cell_says_over_how_many():
    m = scene_mean([0.1, float("nan"), 0.3, float("inf")])
    assert (m.value, m.scenes, m.of) == (pytest.approx(0.2), 2, 4)
    assert m.cell(lambda v: f"{v:.3f}") == "0.200 (2/4)"
    assert Mean(0.5, 3, 3).cell(lambda v: f"{v:.3f}") == "0.500"  # defined everywhere: no count
    assert math.isnan(scene_mean([float("nan")]).value)


def _row(method, scene, status="ok", **cols):
    return dict(dataset="d", scene=scene, method=method, protocol="atlas", convention="supplement", status=status,
                depth_from="mesh", **cols)


def test_the_nan_rule_reads_the_same_in_the_leaderboard_and_the_paper():
    # AbsRel undefined on one scene of two (no depth there): the mean of the other, said so
    rows = [_row("a", "s0", mesh_abs_rel=0.10, fscore=0.5), _row("a", "s1", mesh_abs_rel=np.nan, fscore=0.7)]
    board = markdown_tables(leaderboard_frame(scene_frame(rows)))
    paper_md, _ = paper_markdown(rows, "t")
    assert _cells(board, "a")["AbsRel"] == "**0.100 (1/2)**"
    assert _cells(paper_md, "a")["AbsRel"] == "**.100 (1/2)**"
    assert _cells(board, "a")["F-score"] == "**0.600**" and _cells(paper_md, "a")["F-score"] == "**.600**"


def test_only_a_method_with_an_ok_row_on_every_scene_is_bold_in_every_table():
    # b is better on the scene it finished, but failed the other: a is the best ranked method
    rows = [_row("a", "s0", fscore=0.5), _row("a", "s1", fscore=0.5),
            _row("b", "s0", fscore=0.9), _row("b", "s1", status="failed", fscore=0.95, error="boom")]
    board = markdown_tables(leaderboard_frame(scene_frame(rows)))
    paper_md, _ = paper_markdown(rows, "t")
    assert _cells(board, "a")["F-score"] == "**0.500**" and _cells(board, "b")["F-score"] == "0.925"
    assert _cells(paper_md, "a")["F-score"] == "**.500**" and _cells(paper_md, "b")["F-score"] == ".925"
