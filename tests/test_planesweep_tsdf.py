"""Classical plane-sweep stereo (methods/stereo) and the planesweep-tsdf method."""
import numpy as np
import pytest
import torch
from scipy.ndimage import map_coordinates

from geometry.camera import resize_image
from geometry.depth_planes import plane_index_to_depth
from methods.planesweep_tsdf import PlaneSweepTSDF, PlaneSweepTSDFConfig
from methods.stereo.zncc import (
    StereoConfig,
    aggregate_scores,
    consistency_count,
    depth_normals,
    select_neighbours,
    sweep_reference,
    to_gray,
    winner_take_all,
)

H, W = 120, 160
K = np.array([[144.0, 0, 79.5], [0, 144.0, 59.5], [0, 0, 1]])


def rot_y(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def pose(x, y, yaw_deg=0.0):
    T = np.eye(4)
    T[:3, :3] = rot_y(yaw_deg)
    T[:3, 3] = [x, y, 0.0]
    return T


def render_textured_plane(T, z_plane, texture, px_per_m):
    """Grey image (uint8) of a fronto-parallel plane z = z_plane (world) textured by a real
    photograph (`px_per_m` texels per metre, about the image's own sampling)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) @ T[:3, :3].T
    c = T[:3, 3]
    t = (z_plane - c[2]) / rays[..., 2]
    p = c + t[..., None] * rays
    g = map_coordinates(texture, [p[..., 1] * px_per_m + 256, p[..., 0] * px_per_m + 256], order=1, mode="grid-wrap")
    return (np.clip(g, 0, 1) * 255).astype(np.uint8)


def test_plane_sweep_recovers_a_rendered_textured_plane_within_2_percent():
    """A plane at 1.9 m (between the stage-1 planes at 2.0 and 1.85 m) seen by a reference
    and four neighbours 10-12 cm away, two of them turned by 2 degrees: with the paper's
    D = 48 planes, ZNCC, WTA and parabola refinement, 90 % of the valid pixels are within 2 %."""
    from skimage import data

    texture = data.gravel().astype(np.float64) / 255
    z = 1.9
    poses = [pose(0, 0), pose(0.12, 0, -2), pose(-0.12, 0, 2), pose(0, 0.1), pose(0, -0.1, 1)]
    imgs = [to_gray(render_textured_plane(T, z, texture, 80.0)) for T in poses]
    cfg = StereoConfig()
    depth, score = sweep_reference(imgs[0], torch.tensor(K), poses[0], imgs[1:], poses[1:], cfg)
    d = depth.numpy()
    valid = d > 0
    assert valid.mean() > 0.8
    rel = np.abs(d[valid] - z) / z
    assert (rel < 0.02).mean() >= 0.9
    assert score.numpy()[valid].mean() > 0.8


def test_depth_is_refined_between_planes_by_a_parabola_in_inverse_depth():
    """Scores along the planes shaped as a parabola peaking at fractional index 10.3: WTA
    picks plane 10 and the refinement lands on 10.3, i.e. depth z_min D / 11.3."""
    idx = torch.arange(48, dtype=torch.float64)
    score = (1 - 0.01 * (idx - 10.3) ** 2)[:, None, None].expand(48, 2, 3).clone()
    depth, best = winner_take_all(score, 0.5, 48)
    np.testing.assert_allclose(depth.numpy(), 0.5 * 48 / 11.3, rtol=1e-9)
    assert plane_index_to_depth(torch.tensor(10.0), 0.5, 48) > depth[0, 0] > plane_index_to_depth(torch.tensor(11.0), 0.5, 48)
    # at the first plane there is nothing to fit: the plane's own depth
    edge = (1 - 0.01 * idx**2)[:, None, None]
    assert winner_take_all(edge, 0.5, 48)[0].item() == 24.0


def test_best_k_aggregation_ignores_an_occluded_neighbour():
    zncc = torch.zeros(3, 4, 1, 1)
    zncc[0, 2] = zncc[1, 2] = 0.9  # two neighbours agree on plane 2
    zncc[2] = -0.8  # the third sees an occluder
    valid = torch.ones(3, 4, 1, 1, dtype=torch.bool)
    best = aggregate_scores(zncc, valid, "best_k", 2)
    assert best[2, 0, 0].item() == pytest.approx(0.9)
    mean = aggregate_scores(zncc, valid, "mean", 2)
    assert mean[2, 0, 0].item() == pytest.approx((0.9 + 0.9 - 0.8) / 3)
    valid[:, 1] = False  # no neighbour sees plane 1
    assert aggregate_scores(zncc, valid, "best_k", 2)[1, 0, 0].item() == -1.0
    with pytest.raises(ValueError, match="aggregate"):
        aggregate_scores(zncc, valid, "median", 2)


def test_neighbours_are_chosen_by_baseline_and_view_angle_nearest_in_time_first():
    # a camera moving 4 cm per frame along x; frame 6 turned by 60 degrees
    poses = np.stack([pose(0.04 * i, 0, 60 if i == 6 else 0) for i in range(12)])
    cfg = StereoConfig(num_neighbours=3, baseline_min=0.05, baseline_max=0.2, max_view_angle_deg=30)
    # frame 5: frames 4 and 6 are too close (4 cm), 6 is also turned; 3 and 7 (8 cm) first
    assert select_neighbours(poses, 5, cfg) == [3, 7, 2]
    assert select_neighbours(poses, 0, cfg) == [2, 3, 4]
    cfg.baseline_max = 0.01
    assert select_neighbours(poses, 5, cfg) == []


def test_geometric_check_keeps_depth_its_neighbours_confirm():
    """Two cameras 20 cm apart see a plane at 2 m: their true depth maps confirm each other
    everywhere they overlap; a neighbour whose depth is 5 % off confirms nothing."""
    T0, T1 = pose(0, 0), pose(0.2, 0)
    d0 = torch.full((H, W), 2.0)
    d1 = torch.full((H, W), 2.0)
    Kt = torch.tensor(K)
    cfg = StereoConfig()
    count = consistency_count(d0, Kt, T0, [d1], [T1], cfg)
    overlap = torch.zeros(H, W, dtype=torch.bool)
    overlap[:, 15:] = True  # disparity 144 * 0.2 / 2 = 14.4 px
    assert (count[overlap] == 1).all() and (count[:, :14] == 0).all()
    assert (consistency_count(d0, Kt, T0, [d1 * 1.05], [T1], cfg) == 0).all()


def test_normals_of_a_tilted_plane_face_the_camera():
    # plane z = 2 + 0.5 x in the camera frame: normal ~ (0.5, 0, -1) facing the camera
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    x_over_z = (u - K[0, 2]) / K[0, 0]
    z = 2.0 / (1 - 0.5 * x_over_z)
    n = depth_normals(torch.tensor(z, dtype=torch.float32), torch.tensor(K)).numpy()
    expected = np.array([0.5, 0.0, -1.0]) / np.linalg.norm([0.5, 0.0, -1.0])
    np.testing.assert_allclose(n[1:-1, 1:-1].reshape(-1, 3), np.broadcast_to(expected, ((H - 2) * (W - 2), 3)), atol=1e-3)
    holes = z.copy()
    holes[50, 50] = 0
    assert (depth_normals(torch.tensor(holes, dtype=torch.float32), torch.tensor(K))[50, 49:52] == 0).all()


# Middlebury 2014 "motorcycle" (skimage.data.stereo_motorcycle), calibration from its docstring
MB_FOCAL, MB_CX, MB_CY, MB_DOFFS, MB_BASELINE = 994.978, 311.193, 254.877, 31.086, 0.193001


def middlebury_absrel(hw=(120, 178)):
    from skimage import data

    left, right, disp = data.stereo_motorcycle()
    KL = np.array([[MB_FOCAL, 0, MB_CX], [0, MB_FOCAL, MB_CY], [0, 0, 1]])
    KR = KL.copy()
    KR[0, 2] += MB_DOFFS  # doffs = cx_right - cx_left
    gt = np.where(np.isfinite(disp), MB_FOCAL * MB_BASELINE / (disp + MB_DOFFS), 0).astype(np.float32)
    TL, TR = np.eye(4), np.eye(4)
    TR[0, 3] = MB_BASELINE  # the right camera sits at +baseline along x
    l, KLs = resize_image(left, KL, hw)
    r, KRs = resize_image(right, KR, hw)
    g, _ = resize_image(gt, KL, hw, nearest=True)
    cfg = StereoConfig(height=hw[0], width=hw[1])  # the paper's planes: z_min 0.5 m, D = 48
    KLt, KRt = torch.tensor(KLs), torch.tensor(KRs)
    dl, _ = sweep_reference(to_gray(l), KLt, TL, [to_gray(r)], [TR], cfg, K_srcs=[KRt])
    dr, _ = sweep_reference(to_gray(r), KRt, TR, [to_gray(l)], [TL], cfg, K_srcs=[KLt])
    count = consistency_count(dl, KLt, TL, [dr], [TR], cfg, K_srcs=[KRt])  # left-right check
    d = torch.where(count >= 1, dl, torch.zeros_like(dl)).numpy()
    m = (d > 0) & (g > 0)
    err = np.abs(d[m] - g[m])
    return {"supplement": (err / d[m]).mean(), "atlas": (err / g[m]).mean(), "valid": m.sum() / (g > 0).sum()}


def test_real_middlebury_pair_at_stage1_resolution_scores_a_sane_absrel():
    """The real Middlebury pair at about the stage-1 depth resolution (120 x 178) with the
    stage-1 planes. Measured: AbsRel 0.104 (as printed, over the prediction) / 0.063 (Atlas,
    over the GT) on the 33 % of GT pixels that survive the left-right check. The bounds
    leave room for BLAS-level noise only, not for a broken sweep (no check: 0.33)."""
    res = middlebury_absrel()
    assert res["supplement"] < 0.12
    assert res["atlas"] < 0.075
    assert res["valid"] > 0.28


def test_the_defaults_are_the_dataclass_and_overrides_and_config_files_apply(tmp_path):
    assert PlaneSweepTSDF().config == PlaneSweepTSDFConfig()
    cfg = PlaneSweepTSDF(overrides=["stereo.num_planes=32", "fusion.voxel_size=0.08"]).config
    assert cfg.stereo.num_planes == 32 and cfg.fusion.voxel_size == 0.08
    bad = tmp_path / "bad.yaml"
    bad.write_text("stereo:\n  planes: 3\n")
    with pytest.raises(ValueError, match="bad.yaml.*unknown field.*planes"):
        PlaneSweepTSDF(config=bad)
    with pytest.raises(ValueError, match="depth_output"):
        PlaneSweepTSDF(config={"depth_output": "sparse"})


def _blank_scene():
    from geometry.types import Frame, Scene

    poses = np.stack([pose(0.1 * i, 0) for i in range(3)])
    frames = {str(i): Frame(str(i), np.full((H, W, 3), 128, np.uint8), None, K, K, poses[i]) for i in range(3)}
    return Scene("blank", list(frames), frames.__getitem__, poses, (H, W), (H, W), K, K)


def test_a_textureless_scene_gives_an_empty_reconstruction_with_the_reason():
    rec = PlaneSweepTSDF().reconstruct(_blank_scene())
    assert rec.mesh is None and not rec.depths
    assert "no reliable depth" in rec.info["reason"]


def test_planesweep_tsdf_reconstructs_a_tiny_synthetic_room(tiny_synthetic_scene):
    from geometry.render import distance_to_mesh

    scene = tiny_synthetic_scene
    rec = PlaneSweepTSDF().reconstruct(scene)
    assert rec.mesh is not None and rec.tsdf is not None
    dist = distance_to_mesh(scene.mesh(), rec.mesh.vertices)
    assert np.median(dist) < 0.02  # half a voxel
    assert (dist < 0.05).mean() > 0.8  # precision at the 5 cm of the F-score
    # depth rendered from the fused mesh at every frame, at the stereo resolution
    assert set(rec.depths) == set(scene.frame_ids)
    gt, _ = scene.frame(5).depth_at((H, W))
    pred = rec.depths[scene.frame_ids[5]]
    assert pred.depth_m.shape == (H, W)
    m = (gt > 0) & (pred.depth_m > 0)
    assert np.median(np.abs(pred.depth_m[m] - gt[m]) / gt[m]) < 0.03


def test_both_classical_methods_run_end_to_end_through_reconbench_run(quick_data, tmp_path):
    import pandas as pd

    from bench.cli import main

    out = tmp_path / "out"
    rc = main(["run", "--methods", "planesweep-tsdf,colmap", "--quick", "--data-dir", str(quick_data),
               "--scenes", "synth_test_0000", "--out", str(out), "--no-progress"])
    assert rc == 0
    board = pd.read_csv(out / "leaderboard.csv")
    labels = set(board["label"])
    assert "planesweep-tsdf" in labels
    assert labels & {"colmap (planesweep)", "colmap (patchmatch)"}
    assert (board["fscore"] > 0.3).all()


def test_a_scene_is_swept_once_for_every_method_and_each_row_counts_the_sweep(tiny_synthetic_scene, monkeypatch,
                                                                               tmp_path):
    """planesweep-tsdf and COLMAP's CPU stereo sweep the same frames with the same settings:
    the second caller on a scene object gets copies of the first's depth maps (the same
    numbers, its own arrays), told what computing them cost; a copy of the scene, other
    settings or other references sweep afresh; the runner adds the reused seconds to the
    row, so s/scene does not depend on which method ran first."""
    import dataclasses

    from bench.evaluate import EvalConfig
    from bench.runner import run_scene
    from methods.base import REUSED_SECONDS
    from methods.stereo import multiview

    scene = dataclasses.replace(tiny_synthetic_scene)  # a scene object of this test's own
    calls = []
    sweep = multiview._sweep_scene
    monkeypatch.setattr(multiview, "_sweep_scene", lambda *a: calls.append(a[3]) or sweep(*a))
    cfg = StereoConfig()
    first, K1, info1 = multiview.scene_depth_maps(scene, cfg)
    second, K2, info2 = multiview.scene_depth_maps(scene, cfg)
    assert len(calls) == 1 and REUSED_SECONDS not in info1 and info2[REUSED_SECONDS] > 0
    assert set(first) == set(second) and all(np.array_equal(first[i], second[i]) for i in first)
    assert np.array_equal(K1, K2)
    second[0][:] = -1  # the caller's own arrays: the kept sweep is untouched
    assert np.array_equal(multiview.scene_depth_maps(scene, cfg)[0][0], first[0]) and len(calls) == 1
    multiview.scene_depth_maps(scene, cfg, references=[0, 2])
    multiview.scene_depth_maps(scene, StereoConfig(num_planes=32))
    multiview.scene_depth_maps(dataclasses.replace(scene), cfg)
    assert len(calls) == 4

    fresh = dataclasses.replace(tiny_synthetic_scene)
    multiview.scene_depth_maps(fresh, cfg)  # another method swept it first, and (say) that took 100 s
    (key, (depths, K, info, _)), = fresh.derived.items()
    fresh.derived[key] = (depths, K, info, 100.0)
    row = run_scene(PlaneSweepTSDF(), fresh, "synthetic", tmp_path, EvalConfig())
    assert row["status"] == "ok" and len(calls) == 5
    assert 100.0 < row["seconds"] < 200.0  # its own cost: the sweep it reused plus what it did itself
