"""`vf-stage1-tsdf`: stage-1 masked depths of every frame fused by TSDF integration."""
import dataclasses

import numpy as np
import pytest
import torch

from geometry.camera import backproject_depth, scale_intrinsics
from methods.checkpoint import CheckpointError, save_checkpoint
from methods.volumefusion import stage1_tsdf
from methods.volumefusion.config import Stage1Config, VolumeFusionConfig
from methods.volumefusion.stage1_tsdf import FusionCheckConfig, Stage1TSDF, Stage1TSDFConfig
from methods.volumefusion.stage1 import Stage1Net

TINY = Stage1Config(image_height=32, image_width=48, feature_channels=4, depth_planes=8, hourglass_channels=4,
                    hourglass_stacks=1)
# an untrained net's depths agree between frames by chance only: the fusion check is off
# here (its own test is below), so that every masked depth is fused. The checkpoint saves
# these as the Stage1Config fields of older checkpoints (stage1.fusion_*), which load in
# their new place
LEGACY_FUSION = {"fusion_voxel_size": 0.08, "fusion_min_consistent": 0, "fusion_bounds_margin": 0.25}


@pytest.fixture(scope="module")
def confident_checkpoint(tmp_path_factory):
    """An untrained net whose overlap head says 'overlap' everywhere (bias +-10), saved with
    the fusion fields in stage1 as checkpoints before Stage1TSDFConfig were."""
    torch.manual_seed(0)
    net = Stage1Net(TINY)
    head = net.aggregate.heads["overlap"][-1]
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.tensor([-10.0, 10.0]))
    cfg = dataclasses.asdict(VolumeFusionConfig(stage1=TINY))
    cfg = {k: {f: list(v) if isinstance(v, tuple) else v for f, v in s.items()} for k, s in cfg.items()}
    cfg["stage1"].update(LEGACY_FUSION)
    path = tmp_path_factory.mktemp("ckpt") / "s1.pt"
    save_checkpoint(path, task="volumefusion-stage1", config=cfg, model=net.state_dict())
    return path


@pytest.fixture(scope="module")
def scene():
    from bench.synthetic import make_scene

    return make_scene(seed=3, n_frames=5, hw=(64, 96))


def test_the_legacy_stage1_fusion_fields_of_a_checkpoint_land_in_fusion_and_check(confident_checkpoint):
    cfg = Stage1TSDF(checkpoint=str(confident_checkpoint)).config
    assert cfg.stage1 == TINY
    assert (cfg.fusion.voxel_size, cfg.fusion.bounds_margin, cfg.check.min_consistent) == (0.08, 0.25, 0)
    assert cfg.fusion.min_weight == Stage1TSDFConfig().fusion.min_weight  # not saved: this method's default
    over = Stage1TSDF(checkpoint=str(confident_checkpoint), overrides=["fusion.voxel_size=0.16"]).config
    assert over.fusion.voxel_size == 0.16


def test_every_frame_gets_a_masked_depth_at_feature_resolution_and_a_fused_tsdf(confident_checkpoint, scene):
    method = Stage1TSDF(checkpoint=str(confident_checkpoint))
    fusion = method.config.fusion
    rec = method.reconstruct(scene)
    assert list(rec.depths) == scene.frame_ids  # the first and last frames too
    K_feat = scale_intrinsics(scene.K_color, scene.color_hw, (8, 12))
    pts = []
    for fid, pred in rec.depths.items():
        assert pred.depth_m.shape == (8, 12) and pred.depth_m.dtype == np.float32
        np.testing.assert_allclose(pred.K, K_feat, atol=1e-5)
        assert (pred.depth_m > 0).all()  # the mask says overlap everywhere
        pts.append(backproject_depth(pred.depth_m, pred.K, scene.poses[scene.frame_ids.index(fid)]))
    assert rec.tsdf is not None and rec.tsdf.voxel_size == pytest.approx(0.08)
    assert rec.info["masked_fraction"] == pytest.approx(1.0) and rec.info["fused_fraction"] == pytest.approx(1.0)
    # bounds come from the predicted points (within depth_max), not from the GT
    pts = np.concatenate(pts)
    pts = pts[np.concatenate([p.depth_m.ravel() for p in rec.depths.values()]) < fusion.depth_max]
    lo = rec.tsdf.origin
    assert np.all(lo >= pts.min(0) - fusion.bounds_margin - 2 * 0.08 - 1e-6)
    assert np.all(lo <= np.quantile(pts, 0.01, axis=0))
    assert rec.mesh is not None and len(rec.mesh.faces) > 0


def test_a_checkpoint_that_does_not_fit_the_config_is_a_clear_error(confident_checkpoint):
    with pytest.raises(CheckpointError, match="stage1.depth_planes: checkpoint 8, config 16"):
        Stage1TSDF(checkpoint=str(confident_checkpoint), config=dataclasses.replace(TINY, depth_planes=16))
    with pytest.raises(CheckpointError, match="stage1.feature_channels: checkpoint 4, config 8"):
        Stage1TSDF(checkpoint=str(confident_checkpoint), overrides=["stage1.feature_channels=8"])


def test_without_the_default_checkpoint_availability_says_how_to_train(monkeypatch, tmp_path):
    monkeypatch.setattr(stage1_tsdf, "STAGE1_CHECKPOINT", tmp_path / "absent.pt")
    ok, why = Stage1TSDF.availability()
    assert not ok and why.startswith("no checkpoint") and "reconbench train" in why and "--checkpoint" in why
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Stage1TSDF()


def test_the_fusion_check_drops_a_depth_no_neighbour_confirms_and_keeps_the_plane_they_all_see():
    # five cameras sliding 5 cm along x in front of a wall at 2 m: their depth maps agree
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    preds = []
    for n in range(5):
        T = np.eye(4)
        T[0, 3] = 0.05 * n
        preds.append({"masked_depth": np.full((48, 64), 2.0, np.float32), "K": K, "cam_to_world": T})
    preds[2]["masked_depth"][10:20, 10:20] = 1.0  # frame 2 alone puts a patch 1 m in front
    cfg = FusionCheckConfig(min_consistent=2, offsets=(-2, -1, 1, 2))
    kept = stage1_tsdf.confirmed_depths(preds, cfg)
    assert np.all(kept[2][10:20, 10:20] == 0)  # the patch is gone
    interior = (slice(5, 43), slice(8, 56))
    wall = kept[2][interior].copy()
    wall[10 - 5:20 - 5, 10 - 8:20 - 8] = 2.0
    assert np.all(wall == 2.0)  # everything else of frame 2 is confirmed
    # frame 1's view of the patch is still confirmed by frames 0 and 3 (two of three)
    assert np.all(kept[1][interior] == 2.0)
    off = stage1_tsdf.confirmed_depths(preds, dataclasses.replace(cfg, min_consistent=0))
    assert off[2] is preds[2]["masked_depth"]


def test_an_unknown_legacy_fusion_field_of_a_checkpoint_is_a_one_line_error_naming_it():
    from methods.config import ConfigError

    with pytest.raises(ConfigError, match=r"old\.pt: stage1 has unknown fusion field\(s\) \['fusion_spin'\]"):
        stage1_tsdf.saved_stage1_tsdf_config({"stage1": {"fusion_spin": 1}}, "old.pt")
    cfg = stage1_tsdf.saved_stage1_tsdf_config({"stage1": {"fusion_check_offsets": [-1, 1]}}, "old.pt")
    assert cfg.check.offsets == (-1, 1) and cfg.stage1 == Stage1Config()


def test_inference_extracts_each_frames_features_once_and_gives_the_networks_own_outputs(scene):
    torch.manual_seed(1)
    net = Stage1Net(TINY).eval()
    calls = []
    extract = net.features.forward
    net.features.forward = lambda x: calls.append(x.shape[0]) or extract(x)
    preds = stage1_tsdf.predict_stage1(net, scene, TINY, "cpu", keep=("depth", "mask_prob"))
    assert sum(calls) == len(scene)  # one image at a time, each once (not three times: as reference and neighbour)
    neighbours = stage1_tsdf.scene_neighbours(scene.poses, scene.K_color, scene.color_hw, TINY)
    hw = (TINY.image_height, TINY.image_width)
    for n in (0, len(scene) // 2):
        imgs = [torch.from_numpy(np.array(scene.frame(i).color_at(hw)[0])).permute(2, 0, 1).float() / 255.0
                for i in [n, *neighbours[n]]]
        K = torch.from_numpy(scene.frame(n).color_at(hw)[1]).float()[None]
        T = np.stack([np.linalg.inv(scene.poses[i]) @ scene.poses[n] for i in neighbours[n]])
        with torch.no_grad():
            out = net(imgs[0][None], torch.stack(imgs[1:])[None], K, torch.from_numpy(T).float()[None])
        torch.testing.assert_close(torch.from_numpy(preds[n]["depth"]), out["depth"][0], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(torch.from_numpy(preds[n]["mask_prob"]), out["mask_prob"][0], rtol=1e-5, atol=1e-5)
