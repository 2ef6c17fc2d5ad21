"""AbsRel on the pixels every own-depth method covers (store.shared_depth): an analytic case.

The plane z = 2 m seen by five cameras (60 x 80 depth, tests/test_runner.PlaneDataset).
`wide` predicts columns 0-59 of every frame, 2.02 m on the upper half and 2.04 m on the
lower; `top` predicts the upper half of frames 0-3 only, at 1.95 m; `gt-mesh` returns a
mesh (its 2D columns score the mesh: it takes no part). Shared pixels: the upper half,
columns 0-59, of frames 0-3: 4 x 30 x 60 = 7200; there `wide` errs by 2 cm and `top` by
5 cm everywhere, so their shared AbsRel (supplement: over the prediction) is exactly
0.02 / 2.02 and 0.05 / 1.95, while wide's own AbsRel also counts its lower half.
"""
import json

import numpy as np
import pandas as pd
import pytest

from bench.evaluate import EvalConfig
from bench.runner import run_benchmark
from methods.base import DepthPrediction, Reconstruction
from helpers import GTMesh, PlaneDataset

SHARED_PIXELS = 4 * 30 * 60


class Wide(GTMesh):
    name = "wide"

    def reconstruct(self, scene, progress=False):
        d = np.zeros(scene.depth_hw, np.float32)
        d[:30, :60], d[30:, :60] = 2.02, 2.04
        return Reconstruction(depths={f: DepthPrediction(d.copy(), scene.K_depth) for f in scene.frame_ids})


class Top(GTMesh):
    name = "top"

    def reconstruct(self, scene, progress=False):
        d = np.zeros(scene.depth_hw, np.float32)
        d[:30, :] = 1.95
        return Reconstruction(depths={f: DepthPrediction(d.copy(), scene.K_depth) for f in scene.frame_ids[:4]})


def _methods():
    return [Wide(), Top(), GTMesh()]


def test_shared_abs_rel_is_scored_on_the_pixels_every_own_depth_method_covers(tmp_path):
    from store.results import load_rows
    from reports.leaderboard import write_leaderboard

    rows = {r["method"]: r for r in run_benchmark(PlaneDataset(), _methods(), tmp_path, progress=False).rows}
    assert {m: r["depth_from"] for m, r in rows.items()} == {"wide": "own", "top": "own", "gt-mesh": "mesh"}
    # wide's own AbsRel is over its whole coverage: both halves, every frame
    assert rows["wide"]["own_abs_rel"] == pytest.approx((0.02 / 2.02 + 0.04 / 2.04) / 2, rel=1e-6)

    doc = json.loads((tmp_path / "shared" / "plane" / "plane" / "shared_depth.json").read_text())
    assert set(doc["methods"]) == {"wide", "top"}
    assert doc["methods"]["wide"]["shared_abs_rel"] == pytest.approx(0.02 / 2.02, rel=1e-6)
    assert doc["methods"]["top"]["shared_abs_rel"] == pytest.approx(0.05 / 1.95, rel=1e-6)
    assert {m["shared_pixels"] for m in doc["methods"].values()} == {SHARED_PIXELS}
    assert {m["shared_methods"] for m in doc["methods"].values()} == {2}

    # a report rebuilds the columns from the stored results alone (no dataset)
    write_leaderboard(load_rows(tmp_path), tmp_path)
    board = pd.read_csv(tmp_path / "leaderboard.csv").set_index("method")
    assert board.loc["wide", "shared_abs_rel"] == pytest.approx(0.02 / 2.02, rel=1e-6)
    assert board.loc["top", "shared_abs_rel"] == pytest.approx(0.05 / 1.95, rel=1e-6)
    assert board.loc["wide", "shared_pixels"] == SHARED_PIXELS and board.loc["top", "shared_pixels"] == SHARED_PIXELS
    assert np.isnan(board.loc["gt-mesh", "shared_abs_rel"])
    scenes = pd.read_csv(tmp_path / "scenes.csv").set_index("method")
    assert scenes.loc["top", "shared_abs_rel"] == pytest.approx(0.05 / 1.95, rel=1e-6)
    assert scenes.loc["top", "shared_pixels"] == SHARED_PIXELS and np.isnan(scenes.loc["gt-mesh", "shared_pixels"])


def test_a_rerun_method_makes_the_shared_file_stale_and_the_next_run_remakes_it(tmp_path):
    from store.results import load_rows

    run_benchmark(PlaneDataset(), _methods(), tmp_path, progress=False)
    path = tmp_path / "shared" / "plane" / "plane" / "shared_depth.json"
    made = path.stat().st_mtime_ns
    again = run_benchmark(PlaneDataset(), _methods(), tmp_path, progress=False)
    assert again.skipped == 3 and path.stat().st_mtime_ns == made  # nothing changed: nothing redone

    # a metrics.json that changed after the file was made: a report shows no shared figures
    f = tmp_path / "top" / "plane" / "metrics.json"
    f.write_text(f.read_text().replace('"status": "ok"', '"status": "ok" '))
    by_method = {r["method"]: r for r in load_rows(tmp_path)}
    assert "shared_abs_rel" not in by_method["top"] and "shared_abs_rel" not in by_method["wide"]

    # top runs again on frames 0-1 only: the next run remakes the file over the new coverage
    class TopTwo(Top):
        def reconstruct(self, scene, progress=False):
            rec = super().reconstruct(scene, progress)
            rec.depths = {f: rec.depths[f] for f in scene.frame_ids[:2]}
            return rec

    run_benchmark(PlaneDataset(), [Wide(), TopTwo(config={"version": 2}), GTMesh()], tmp_path, progress=False)
    doc = json.loads(path.read_text())
    assert {m["shared_pixels"] for m in doc["methods"].values()} == {2 * 30 * 60}
    by_method = {r["method"]: r for r in load_rows(tmp_path)}
    assert by_method["top"]["shared_pixels"] == by_method["wide"]["shared_pixels"] == 2 * 30 * 60


def test_the_atlas_convention_divides_by_the_ground_truth_on_the_shared_pixels(tmp_path):
    run_benchmark(PlaneDataset(), _methods(), tmp_path, EvalConfig(convention="atlas"), progress=False)
    doc = json.loads((tmp_path / "shared" / "plane" / "plane" / "shared_depth.json").read_text())
    assert doc["methods"]["wide"]["shared_abs_rel"] == pytest.approx(0.02 / 2.0, rel=1e-6)
    assert doc["methods"]["top"]["shared_abs_rel"] == pytest.approx(0.05 / 2.0, rel=1e-6)
