import math

import numpy as np
import pytest

from metrics import fixtures
from metrics.aggregate import dataset_mean, pooled_mean, scene_mean
from metrics.depth import depth_metrics, evaluate_depth_maps

DEPTH_CASES = list(fixtures.cases("depth"))


@pytest.mark.parametrize("case", DEPTH_CASES, ids=[c.name for c in DEPTH_CASES])
def test_depth_metrics_match_the_hand_derived_fixture_values(case):
    got = depth_metrics(**case.inputs, **case.options)
    for key, want in case.expected.items():
        assert case.check(key, got[key]), f"{case.name}: {key} = {got[key]}, expected {want}"


def test_supplement_divides_abs_rel_by_the_prediction_and_atlas_by_the_ground_truth():
    gt = np.full((8, 8), 1.0, np.float32)
    pred = np.full((8, 8), 2.0, np.float32)
    sup = depth_metrics(pred, gt, convention="supplement")
    atl = depth_metrics(pred, gt, convention="atlas")
    assert sup["abs_rel"] == pytest.approx(0.5) and sup["sq_rel"] == pytest.approx(0.5)
    assert atl["abs_rel"] == pytest.approx(1.0) and atl["sq_rel"] == pytest.approx(1.0)
    assert sup["abs_diff"] == atl["abs_diff"] == pytest.approx(1.0)
    assert sup["rmse"] == atl["rmse"] == pytest.approx(1.0)


def test_pixels_without_gt_beyond_max_depth_or_without_prediction_do_not_count():
    gt = np.full((10, 10), 2.0, np.float32)
    pred = gt + 0.5
    gt[0] = 0.0  # no ground truth
    gt[1] = 11.0  # beyond 10 m
    pred[2] = 0.0  # no prediction
    pred[:2] = 100.0  # garbage where the ground truth is not valid
    m = depth_metrics(pred, gt, max_depth=10.0)
    assert m["n_valid"] == 70 and m["n_gt"] == 80
    assert m["abs_diff"] == pytest.approx(0.5) and m["rmse"] == pytest.approx(0.5)
    assert m["completeness"] == pytest.approx(70 / 80)
    # raising max_depth lets the 11 m row in, with its 89 m error
    wide = depth_metrics(pred, gt, max_depth=12.0)
    assert wide["n_valid"] == 80
    assert wide["abs_diff"] == pytest.approx((70 * 0.5 + 10 * 89.0) / 80)


def test_non_finite_values_are_invalid_not_nan_metrics():
    gt = np.full((4, 4), 1.0, np.float32)
    pred = np.full((4, 4), 1.5, np.float32)
    pred[0, 0] = np.nan
    gt[1, 1] = np.inf
    m = depth_metrics(pred, gt)
    assert m["n_valid"] == 14 and m["abs_diff"] == pytest.approx(0.5)


def test_a_frame_without_valid_pixels_gives_nan_and_completeness_zero():
    gt = np.full((4, 4), 1.0, np.float32)
    m = depth_metrics(np.zeros_like(gt), gt)
    assert m["n_valid"] == 0 and m["completeness"] == 0.0
    assert math.isnan(m["abs_rel"]) and math.isnan(m["rmse"])


def test_bad_inputs_give_errors_that_name_the_problem():
    with pytest.raises(ValueError, match="4x4 but ground truth is 8x8"):
        depth_metrics(np.ones((4, 4)), np.ones((8, 8)))
    with pytest.raises(ValueError, match="convention"):
        depth_metrics(np.ones((4, 4)), np.ones((4, 4)), convention="eigen")
    with pytest.raises(ValueError, match="H x W"):
        depth_metrics(np.ones(16), np.ones(16))


def _frames():
    """Frame a: 100 pixels off by 0.1 m; frame b: 300 pixels off by 0.3 m (GT 2 m)."""
    gt_a = np.full((10, 10), 2.0, np.float32)
    gt_b = np.full((10, 30), 2.0, np.float32)
    return {"a": gt_a + 0.1, "b": gt_b + 0.3}, {"a": gt_a, "b": gt_b}


def test_scene_figure_is_the_mean_over_frames_and_pooled_weights_every_pixel():
    pred, gt = _frames()
    scene, rows = evaluate_depth_maps(pred, gt)
    assert [r["frame"] for r in rows] == ["a", "b"]
    assert scene["abs_diff"] == pytest.approx(0.2)  # (0.1 + 0.3) / 2
    assert scene["abs_diff_pooled"] == pytest.approx((100 * 0.1 + 300 * 0.3) / 400)
    assert scene["rmse_pooled"] == pytest.approx(math.sqrt((100 * 0.01 + 300 * 0.09) / 400))
    assert scene["n_frames"] == 2 and scene["n_valid"] == 400


def test_pooling_frames_equals_scoring_their_pixels_together(rng):
    gts = [rng.uniform(0.5, 8, (6, 9)).astype(np.float32) for _ in range(3)]
    preds = [(g * rng.uniform(0.8, 1.3, g.shape)).astype(np.float32) for g in gts]
    preds[1][:3] = 0  # a frame with fewer predicted pixels
    for conv in ("supplement", "atlas"):
        rows = [depth_metrics(p, g, convention=conv) for p, g in zip(preds, gts)]
        together = depth_metrics(np.hstack(preds), np.hstack(gts), convention=conv)
        pooled = pooled_mean(rows)
        for key in ("abs_rel", "abs_diff", "sq_rel", "rmse", "log_rmse", "delta1", "completeness"):
            assert pooled[key] == pytest.approx(together[key], rel=1e-12), key


def test_a_scene_streamed_frame_by_frame_scores_as_the_whole_dict():
    from metrics.depth import SceneDepth, scene_depth

    pred, gt = _frames()
    streamed = SceneDepth()
    row_a = streamed.add("a", pred["a"], gt["a"])
    assert row_a["frame"] == "a" and row_a["abs_diff"] == pytest.approx(0.1)
    streamed.add("b", None, gt["b"])  # no prediction: an empty frame
    del pred["b"]
    scene, rows = evaluate_depth_maps(pred, gt)
    np.testing.assert_equal(streamed.rows, rows)  # NaN equals NaN here: the empty frame's error terms
    np.testing.assert_equal(streamed.scene(), scene)
    np.testing.assert_equal(scene_depth(rows), scene)
    assert scene["completeness"] == pytest.approx(0.5) and scene["n_gt"] == 400
    with pytest.raises(ValueError, match="frame b"):
        SceneDepth().add("b", np.ones((3, 3)), gt["b"])


def test_a_frame_the_method_skipped_scores_as_an_empty_prediction():
    pred, gt = _frames()
    del pred["b"]
    scene, rows = evaluate_depth_maps(pred, gt)
    assert rows[1]["completeness"] == 0.0 and rows[1]["n_valid"] == 0
    assert scene["abs_diff"] == pytest.approx(0.1)  # the skipped frame has no error terms
    assert scene["completeness"] == pytest.approx(0.5)  # but it halves the completeness
    assert scene["completeness_pooled"] == pytest.approx(100 / 400)


def test_evaluate_depth_maps_names_the_frame_of_a_bad_prediction():
    pred, gt = _frames()
    pred["b"] = pred["b"][:, :10]
    with pytest.raises(ValueError, match="frame b"):
        evaluate_depth_maps(pred, gt)
    with pytest.raises(ValueError, match="without ground truth"):
        evaluate_depth_maps({"zz": pred["a"]}, gt)


def test_dataset_figure_is_the_mean_over_scenes_and_keeps_a_failed_scene_visible():
    rows = [{"scene": "s0", "abs_rel": 0.1, "acc": 0.05, "n_valid": 10},
            {"scene": "s1", "abs_rel": 0.3, "acc": float("inf"), "n_valid": 30},
            {"scene": "s2", "abs_rel": float("nan"), "acc": 0.07, "n_valid": 0}]
    d = dataset_mean(rows)
    assert d["abs_rel"] == pytest.approx(0.2)  # NaN (no valid pixel) skipped
    assert d["acc"] == float("inf")
    assert d["n_valid"] == 40 and d["n_scenes"] == 3
    assert scene_mean(rows)["n_frames"] == 3


def test_dataset_pooled_figure_from_scene_rows():
    pred, gt = _frames()
    s1, _ = evaluate_depth_maps(pred, gt)
    s2, _ = evaluate_depth_maps({"a": pred["a"]}, {"a": gt["a"]})
    pooled = pooled_mean([s1, s2], suffix="_pooled")
    assert pooled["abs_diff"] == pytest.approx((100 * 0.1 + 300 * 0.3 + 100 * 0.1) / 500)
    assert pooled["n_valid"] == 500


def test_depth_after_fusion_is_scored_from_depth_rendered_off_the_mesh():
    import trimesh

    from geometry.render import MeshRenderer
    from metrics.depth import evaluate_depth_sources

    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    poses = {f"{i:02d}": np.eye(4) for i in range(2)}
    poses["01"][:3, 3] = [0.1, 0.0, -0.5]  # 0.5 m further from the wall

    def wall(z):
        return trimesh.Trimesh([[-9, -9, z], [9, -9, z], [9, 9, z], [-9, 9, z]], [[0, 1, 2], [0, 2, 3]])

    gt_renderer, pred_renderer = MeshRenderer(wall(2.0)), MeshRenderer(wall(2.03))
    gt = {f: gt_renderer.depth(K, T, (120, 160)) for f, T in poses.items()}
    rendered = {f: pred_renderer.depth(K, T, (120, 160)) for f, T in poses.items()}
    own = {f: d * 1.1 for f, d in gt.items()}
    out = evaluate_depth_sources(gt, own=own, from_mesh=rendered)
    mesh_scene, _ = out["mesh"]
    assert mesh_scene["abs_diff"] == pytest.approx(0.03, abs=1e-5)
    assert mesh_scene["completeness"] == 1.0
    # GT depth 2 m and 2.5 m: AbsRel (supplement) = mean 0.03 / (z + 0.03)
    assert mesh_scene["abs_rel"] == pytest.approx((0.03 / 2.03 + 0.03 / 2.53) / 2, abs=1e-5)
    own_scene, _ = out["own"]
    assert own_scene["abs_rel"] == pytest.approx(0.1 / 1.1, abs=1e-6)
