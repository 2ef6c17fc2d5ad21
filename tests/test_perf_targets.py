"""`reconbench perf frames / stages / memory` on tiny cases: each prints its table (timings
are never asserted), the TUM-layout capture reads back as written, the stage timer is
exclusive and leaves the project's functions as they were."""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

from bench.cli import main as cli
from bench.perf.capture import read_capture, walk, write_tum_capture
from bench.perf.stages import StageTimer, timed_stages

NUMBER = r"\d+\.\d{3}"


def test_perf_frames_prints_a_row_per_method_and_a_column_per_size(capsys):
    assert cli(["perf", "frames", "--sizes", "48x64,60x80", "--frames", "3", "--methods", "gt-tsdf,planesweep-tsdf"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"48x64\s+60x80", out)
    for name in ("gt-tsdf", "planesweep-tsdf"):
        assert re.search(rf"^{name}\s+{NUMBER} \({NUMBER}\)\s+{NUMBER} \({NUMBER}\)$", out, re.M), out


def test_perf_stages_prints_every_stage_and_the_stages_add_up(capsys):
    assert cli(["perf", "stages", "--size", "48x64", "--frames", "3", "--methods", "planesweep-tsdf"]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("method"))
    for stage in ("reading", "resizing", "features", "cost volume", "fusion", "meshing", "evaluation", "other"):
        assert stage in header
    row = next(line for line in out.splitlines() if line.startswith("planesweep-tsdf"))
    values = [float(x) for x in row.split()[1:]]
    frames, stages, total = values[0], values[1:-1], values[-1]
    assert frames == 3 and stages[3] > 0 and stages[6] > 0  # the sweep and the evaluation were timed
    assert sum(stages) == pytest.approx(total, abs=0.01)


def test_perf_memory_measures_each_method_in_its_own_process(capsys):
    assert cli(["perf", "memory", "--size", "48x64", "--frames", "3,5", "--unique", "2", "--dwell", "1", "--methods", "gt-tsdf"]) == 0
    out = capsys.readouterr().out
    for name in ("reader", "gt-tsdf"):
        rows = [line.split() for line in out.splitlines() if line.startswith(name)]
        assert [int(r[1]) for r in rows] == [3, 5], out  # one row per capture length
        assert all(float(r[3]) > 50 for r in rows), out  # a Python process with torch loaded
        assert all(0 < float(r[4]) <= float(r[3]) for r in rows), out  # the run's own high-water mark, reset after start-up


def test_a_tum_layout_capture_reads_back_its_poses_and_depth(tmp_path):
    assert walk(7, 3) == [0, 1, 2, 1, 0, 1, 2]
    assert walk(7, 3, dwell=2) == [0, 0, 1, 1, 2, 2, 1]
    root, calibration, views = write_tum_capture(tmp_path, (48, 64), 5, seed=3, unique=3)
    scene = read_capture(root, calibration, key_frames="all")
    assert len(scene) == 5
    for k, i in enumerate(walk(5, 3)):
        np.testing.assert_allclose(scene.poses[k], views.poses[i], atol=1e-6)
        f, v = scene.frame(k), views.frame(i)
        assert np.array_equal(f.color, v.color)
        np.testing.assert_allclose(f.depth, np.nan_to_num(v.depth), atol=1 / 5000)
    np.testing.assert_allclose(scene.K_color, views.K_color, rtol=1e-9)


def _burn(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_the_stage_timer_counts_a_stage_without_the_stages_it_calls():
    timer = StageTimer()
    inner = timer.wrap("inner", lambda: _burn(0.05))

    def outer():
        _burn(0.05)
        inner()
        _burn(0.05)

    timer.wrap("outer", outer)()
    assert timer.seconds["inner"] == pytest.approx(0.05, abs=0.02)
    assert timer.seconds["outer"] == pytest.approx(0.10, abs=0.03)


def test_timed_stages_wraps_every_module_holding_a_stage_and_restores_them():
    import geometry.fusion
    import geometry.tsdf

    original = geometry.tsdf.tsdf_to_mesh
    with timed_stages(StageTimer()):
        assert geometry.fusion.tsdf_to_mesh is geometry.tsdf.tsdf_to_mesh is not original
        assert geometry.tsdf.tsdf_to_mesh.__wrapped_stage__ is original
    assert geometry.fusion.tsdf_to_mesh is original and geometry.tsdf.tsdf_to_mesh is original
