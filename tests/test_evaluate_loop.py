"""The evaluation is one pass over the frames feeding 2D, 3D and TSDF scorers, and a failed
scene's empty row is made from the GT alone (bench.evaluate.empty_metrics)."""
import math

import numpy as np
import pytest

from bench.evaluate import EvalConfig, empty_metrics, evaluate
from bench.gt import GTConfig, fuse_gt_tsdf
from methods.base import DepthPrediction, Reconstruction


@pytest.fixture(scope="module")
def room(tiny_synthetic_scene):
    scene = tiny_synthetic_scene.subset(range(len(tiny_synthetic_scene)))
    scene.gt_tsdf = fuse_gt_tsdf(scene, GTConfig(voxel_sizes=(0.04,)))[0.04]
    return scene


def _counting(scene):
    """The scene, with a list of the frame ids it reads."""
    reads, load = [], scene.load_frame
    counted = scene.subset(range(len(scene)))
    counted.load_frame = lambda fid: reads.append(fid) or load(fid)
    return counted, reads


def _gt_mesh_recon(scene):
    return Reconstruction(mesh=scene.mesh())


def test_each_frame_is_read_once_and_only_the_frames_a_scorer_needs(room):
    cfg = EvalConfig(frame_stride=4)
    evaluated = room.frame_ids[::4]
    # a mesh without a TSDF: its L1 fuses the depth rendered at every frame, so all are read, once
    scene, reads = _counting(room)
    ev = evaluate(_gt_mesh_recon(room), scene, cfg)
    assert sorted(reads) == sorted(room.frame_ids) and ev.metrics["l1_source"] == "mesh-fused"
    assert ev.metrics["frames_evaluated"] == len(evaluated) == ev.metrics["mesh_n_frames"]
    # own depth only: nothing is fused, only the evaluated frames are read
    own = {f: DepthPrediction(room.load_frame(f).depth * 1.1, room.K_depth) for f in room.frame_ids}
    scene, reads = _counting(room)
    ev = evaluate(Reconstruction(depths=own), scene, cfg)
    assert reads == evaluated and ev.metrics["own_n_frames"] == len(evaluated)
    assert ev.metrics["own_abs_rel"] == pytest.approx(0.1 / 1.1, rel=1e-5)  # supplement: |z~ - z| / z~


def test_the_three_scorers_score_the_gt_mesh_as_the_ceiling(room):
    ev = evaluate(_gt_mesh_recon(room), room, EvalConfig(frame_stride=4))
    m = ev.metrics
    assert m["depth_from"] == "mesh" and m["mesh_abs_rel"] < 1e-3 and m["mesh_completeness"] > 0.95  # 2D
    assert m["fscore"] > 0.95  # 3D
    assert m["l1"] < 0.1  # TSDF: its rendered depth fused on the GT grid is the GT fusion again


def _same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(
        (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k] for k in a)


@pytest.mark.parametrize("protocol", ["atlas", "culled"])
def test_a_failed_scenes_empty_row_is_made_from_the_gt_alone_and_equals_scoring_nothing(room, protocol):
    cfg = EvalConfig(protocol=protocol, frame_stride=4)
    scene, reads = _counting(room)
    m = empty_metrics(scene, cfg)
    assert reads == room.frame_ids[::4]  # only the evaluated frames' GT, read once
    assert _same(m, evaluate(Reconstruction(), room, cfg).metrics)
    n_gt = sum(int(((d := room.load_frame(f).depth) > 0).sum() - (d >= cfg.max_depth).sum()) for f in reads)
    assert (m["mesh_completeness"], m["mesh_n_valid"], m["mesh_n_gt"]) == (0.0, 0, n_gt)
    assert (m["fscore"], m["acc"], m["n_pred"], m["depth_from"]) == (0.0, 1.0, 0, "none")
    observed = room.gt_tsdf.tsdf < 1
    assert m["l1_source"] == "empty"
    assert m["l1"] == pytest.approx(np.mean(1 - room.gt_tsdf.tsdf[observed]))


def test_a_crashed_method_counts_as_the_empty_reconstruction_of_its_scene(room, tmp_path):
    from bench.runner import run_scene
    from methods.base import Method

    class Crash(Method):
        name = "crash"
        description = "raises"

        def reconstruct(self, scene, progress=False):
            raise RuntimeError("boom")

    cfg = EvalConfig(frame_stride=4)
    row = run_scene(Crash(), room, "synthetic", tmp_path, cfg)
    assert row["status"] == "failed" and row["error"] == "RuntimeError: boom"
    empty = empty_metrics(room, cfg)
    assert _same({k: row[k] for k in empty}, empty)


def test_the_atlas_trim_fed_by_the_frame_loop_equals_rendering_the_mesh_again(room, monkeypatch):
    # the frame loop renders the mesh at every evaluated camera for the 2D columns; the trim
    # re-fuses those same depths instead of rendering them a second time: the same scores
    import bench.evaluate as evaluation
    from metrics.mesh import mesh_metrics

    shifted = room.mesh().copy()
    shifted.apply_translation([0.03, 0.0, 0.0])  # a room 3 cm off: scores below 1 that could move
    cfg = EvalConfig(frame_stride=3)
    ev = evaluate(Reconstruction(mesh=shifted), room, cfg)
    cams = [(f.K_depth, f.cam_to_world, f.depth.shape) for f in (room.frame(i) for i in range(0, len(room), 3))]
    alone = mesh_metrics(shifted, room.mesh(), protocol="atlas", cameras=cams, threshold=cfg.threshold,
                         seed=cfg.seed, curve=cfg.thresholds)
    for key in ("prec", "recall", "fscore", "acc", "comp", "n_pred", "n_gt"):
        assert ev.metrics[key] == alone[key], key
    assert 0.3 < ev.metrics["fscore"] < 0.99
    # and the loop renders each evaluated camera once for the trim and the 2D columns together
    casts = []
    real = evaluation.surface_renderer

    def counting(mesh):
        r = real(mesh)
        depth = r.depth
        r.depth = lambda *a, **k: casts.append(1) or depth(*a, **k)
        return r

    monkeypatch.setattr(evaluation, "surface_renderer", counting)
    import metrics.visibility
    monkeypatch.setattr(metrics.visibility, "surface_renderer", counting)
    evaluate(Reconstruction(mesh=shifted), room, cfg)
    assert len(casts) == len(room)  # every frame once (the mesh-only L1 fuses all), none twice
