"""Stage 2 as a network and as a method: the unified volume, chunked inference, variants."""
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from methods.config import load_config
from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.stage2 import Stage2Net
from methods.volumetric.chunks import chunks
from methods.volumetric.grid import VoxelGrid

torch.set_num_threads(1)

K = torch.tensor([[8.0, 0, 7.5], [0, 8.0, 5.5], [0, 0, 1]]).expand(2, 3, 3)  # 12 x 16 feature maps, 2 views
GRID = VoxelGrid((-1.0, -0.8, 0.2), 0.1, (20, 16, 16))


def small_stage2(**over):
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", ["stage2.hourglass_stacks=1"])
    return replace(cfg.stage2, **over)


def two_cameras():
    T = torch.eye(4, dtype=torch.float64).expand(2, 4, 4).clone()
    T[1, 0, 3] = 0.3  # the second camera 30 cm to the right, same orientation
    return T


def test_unified_volume_is_mean_posedconv_features_and_the_mean_depth_hits():
    torch.manual_seed(0)
    net = Stage2Net(small_stage2(view_mean="all"), 4).double()
    feats = torch.randn(2, 4, 12, 16, dtype=torch.float64)
    depths = torch.zeros(2, 12, 16, dtype=torch.float64)
    depths[0] = 1.0  # view 0 sees a plane at z = 1 m (grid z index 8); view 1 no depth
    vu, count = net.unified_volume(feats, K.double(), two_cameras(), depths, GRID)
    assert vu.shape == (5, 20, 16, 16)  # C + 1 channels
    d = vu[4]
    assert set(torch.unique(d).tolist()) == {0.0, 0.5}  # +1 per hit, divided by N = 2
    assert torch.all(d[..., :8] == 0) and torch.all(d[..., 9:] == 0) and d[..., 8].sum() > 0
    # same orientations: the feature part is Conv3d of the view sum with W, over N
    from methods.volumetric.grid import backproject_features

    vols = torch.stack([backproject_features(feats[n], K[n].double(), two_cameras()[n], GRID)[0] for n in range(2)])
    want = torch.nn.functional.conv3d(vols.sum(0, keepdim=True), net.posed_conv.weight, net.posed_conv.bias * 2, padding=1)[0] / 2
    torch.testing.assert_close(vu[:4], want)


def test_observed_view_mean_divides_by_the_views_whose_frustum_holds_the_voxel():
    net = Stage2Net(small_stage2(view_mean="observed"), 4).double()
    depths = torch.full((2, 12, 16), 1.0, dtype=torch.float64)
    vu, count = net.unified_volume(torch.zeros(2, 4, 12, 16, dtype=torch.float64), K.double(), two_cameras(), depths, GRID)
    assert count.max() == 2 and count.min() == 0
    # a voxel hit by both views' planes has depth channel 2 / 2 = 1
    assert vu[4].max() == 1.0


def test_no_depth_variant_has_only_the_feature_channels():
    net = Stage2Net(small_stage2(use_depth=False), 4)
    vu, _ = net.unified_volume(torch.randn(2, 4, 12, 16), K, two_cameras().float(), torch.ones(2, 12, 16), GRID)
    assert vu.shape[0] == 4


def test_chunked_inference_equals_one_forward_when_one_chunk_covers_the_scene():
    torch.manual_seed(0)
    net = Stage2Net(small_stage2(), 4).eval()
    feats = torch.randn(2, 4, 12, 16)
    depths = torch.full((2, 12, 16), 1.0)
    T = two_cameras().float()
    with torch.no_grad():
        whole = net(feats, K, T, depths, GRID)["tsdf"]
    out = net.infer(feats, K, T, depths, GRID, chunks(GRID.shape, 24, 2))
    torch.testing.assert_close(out["tsdf"], whole)
    # small chunks: every voxel is written, values stay in the TSDF range
    out2 = net.infer(feats, K, T, depths, GRID, chunks(GRID.shape, 12, 2))
    seen = out2["count"] > 0
    assert seen.any() and torch.all(out2["tsdf"][seen].abs() <= 1)
    assert torch.all(out2["count"] == out["count"])


EXPECTED_VARIANT = {None: ("rotation", "discrete"), "conv3d": ("rotation", "none"), "rot-interp": ("rotation", "interp"),
                    "no-mask": ("use_mask", False), "no-depth": ("use_depth", False)}


def test_variants_are_config_overrides_of_stage2(monkeypatch, tmp_path):
    from methods.volumefusion.volumefusion import VolumeFusion

    # each shipped checkpoint runs under its variant, whose override its config holds
    for variant, (field, value) in EXPECTED_VARIANT.items():
        assert getattr(VolumeFusion(variant).config.stage2, field) == value
    # without a checkpoint the variant's override applies to any given config
    monkeypatch.setattr(VolumeFusion, "default_checkpoint", classmethod(lambda cls, v: tmp_path / "absent.pt"))
    cfg = VolumeFusion(None).config
    for variant, (field, value) in EXPECTED_VARIANT.items():
        method = VolumeFusion(variant, config=cfg)
        assert method.state is None and getattr(method.config.stage2, field) == value
        assert method.config.stage1 == cfg.stage1  # nothing else moves
    with pytest.raises(ValueError, match="unknown variant"):
        VolumeFusion("spin", config=cfg)


TINY = ["stage1.image_height=48", "stage1.image_width=64", "stage1.depth_planes=8", "stage1.hourglass_stacks=1",
        "stage2.hourglass_stacks=1", "stage2.voxel_size=0.16", "stage2.test_volume=[40,20,40]",
        "stage2.chunk_voxels=24", "stage2.chunk_overlap=4"]


def test_method_reconstructs_a_scene_from_a_checkpoint_and_refuses_a_mismatched_one(tmp_path):
    from bench.synthetic import make_scene
    from methods.base import load_method
    from methods.checkpoint import CheckpointError, save_checkpoint
    from methods.volumefusion.model import VolumeFusionNet

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "vf.pt", task="volumefusion", config=asdict(cfg), model=VolumeFusionNet(cfg).state_dict())
    scene = make_scene(seed=3, n_frames=5, hw=(48, 64))
    rec = load_method("volumefusion", checkpoint=str(path)).reconstruct(scene)
    assert rec.tsdf is not None and rec.tsdf.voxel_size == pytest.approx(0.16)
    assert tuple(rec.tsdf.shape) == tuple(rec.info["grid"]) and all(s <= c for s, c in zip(rec.tsdf.shape, (40, 20, 40)))
    # stage 1's depth before fusion, at the feature resolution; the 2D columns score the mesh
    assert set(rec.depths) == set(scene.frame_ids) and rec.depth_from == "mesh"
    assert all(d.depth_m.shape == (12, 16) and np.all(d.depth_m >= cfg.stage1.z_min - 1e-4) for d in rec.depths.values())
    # the grid holds every camera (it follows the scene, never the GT)
    lo = rec.tsdf.origin - 1e-6
    hi = rec.tsdf.origin + (np.asarray(rec.tsdf.shape) - 1) * 0.16 + 1e-6
    assert np.all((scene.poses[:, :3, 3] >= lo) & (scene.poses[:, :3, 3] <= hi))
    with pytest.raises(CheckpointError, match="rotation"):
        load_method("volumefusion:conv3d", checkpoint=str(path))


def test_the_depth_use_diagnostic_embeds_gt_depth_or_nothing_in_place_of_stage_1s(tmp_path):
    from bench.synthetic import make_scene
    from geometry.camera import reproject_depth, scale_intrinsics
    from methods.base import load_method
    from methods.checkpoint import save_checkpoint
    from methods.volumefusion.model import VolumeFusionNet
    from methods.volumefusion.volumefusion import VolumeFusion
    from methods.volumetric.views import load_views

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "vf.pt", task="volumefusion", config=asdict(cfg), model=VolumeFusionNet(cfg).state_dict())
    scene = make_scene(seed=3, n_frames=5, hw=(48, 64))
    views = load_views(scene, cfg.stage1, "cpu")
    K_feat = torch.from_numpy(np.stack([scale_intrinsics(k, (48, 64), (12, 16)) for k in views.K_np]))
    stage1 = torch.rand(len(views.frame_ids), 12, 16)
    gt = VolumeFusion._diagnostic_depths(scene, views, K_feat, stage1, "gt")
    frame = scene.frame(2)
    np.testing.assert_array_equal(gt[2].numpy(), reproject_depth(frame.depth, frame.K_depth, K_feat[2].numpy(), (12, 16)))
    assert torch.all(VolumeFusion._diagnostic_depths(scene, views, K_feat, stage1, "zeros") == 0)
    method = load_method("volumefusion", checkpoint=str(path), precision="fp32")
    with_gt, without = (method.reconstruct(scene, embed=e).tsdf.tsdf for e in ("gt", "zeros"))
    assert not np.array_equal(with_gt, without)  # the depth channel reaches the TSDF
    with pytest.raises(ValueError, match="embed"):
        method.reconstruct(scene, embed="lidar")


def test_tsdf_loss_averages_over_the_voxels_each_reading_names():
    from methods.volumetric.tsdf_head import tsdf_loss

    # a 2 x 1 x 4 crop (z last): column 0 observed (free space -1, then the surface), column 1 never observed
    gt = torch.tensor([[[-1.0, -1.0, 0.0, 1.0]], [[1.0, 1.0, 1.0, 1.0]]])
    pred = torch.zeros_like(gt)  # errors: column 0 -> 1, 1, 0, 1; column 1 -> 1 each
    # all: 7 / 8. atlas: observed (3 voxels, error 2) + outside column (4 voxels, error 4) -> 6 / 7;
    # the unobserved voxel of column 0 (behind the surface) is left out
    assert tsdf_loss(pred, gt, "all").item() == pytest.approx(7 / 8)
    assert tsdf_loss(pred, gt, "atlas").item() == pytest.approx(6 / 7)
    assert tsdf_loss(pred, gt, "balanced").item() == pytest.approx(2 / 3 + 1.0)
    with pytest.raises(ValueError, match="tsdf_loss_voxels"):
        tsdf_loss(pred, gt, "some")


@pytest.mark.parametrize("name", ["volumefusion", "volumefusion:conv3d", "volumefusion:rot-interp",
                                  "volumefusion:no-mask", "volumefusion:no-depth", "atlas"])
def test_every_learned_method_ships_a_checkpoint_of_its_own_variant(name):
    from methods.base import load_method

    m = load_method(name)  # the default checkpoint: a shipped file whose architecture fits the variant
    assert m.checkpoint is not None and m.checkpoint.endswith("_cpu.pt")
    if name.startswith("volumefusion"):
        from methods.checkpoint import load_checkpoint

        trained = load_checkpoint(m.checkpoint)["config"]["stage2"]
        for field in ("rotation", "use_mask", "use_depth"):
            assert trained[field] == getattr(m.config.stage2, field), field  # trained as the variant it plays


def test_chunked_inference_agrees_with_one_chunk_when_normalisation_does_not_depend_on_the_chunk():
    # BatchNorm at test time uses its running statistics, the same in every chunk; with
    # GroupNorm each chunk normalises by its own content and 13 % of the signs flipped here
    torch.manual_seed(0)
    grid = VoxelGrid((-1.6, -1.2, 0.2), 0.1, (40, 32, 24))
    net = Stage2Net(small_stage2(norm="batch", hourglass_stacks=2), 4)
    feats, depths, T = torch.randn(2, 4, 12, 16), torch.full((2, 12, 16), 1.5), two_cameras().float()
    with torch.no_grad():
        for _ in range(3):  # running statistics of something
            net.train()(feats, K, T, depths, grid)
    net.eval()
    whole = net.infer(feats, K, T, depths, grid, chunks(grid.shape, 64, 0))
    many = chunks(grid.shape, 24, 8)
    assert len(many) > 8
    split = net.infer(feats, K, T, depths, grid, many)
    seen = whole["count"] > 0
    agree = (torch.sign(whole["tsdf"][seen]) == torch.sign(split["tsdf"][seen])).double().mean()
    assert agree >= 0.99
    assert (whole["tsdf"] - split["tsdf"]).abs()[seen].max() < 1e-2


def test_a_grid_that_fits_in_one_chunk_is_one_chunk_and_chunk_starts_are_aligned():
    assert len(chunks((96, 96, 48), 96, 16)) == 1
    for ch in chunks((200, 97, 48), 96, 16):
        assert all(b.start % 4 == 0 for b in ch.box)


def test_total_loss_is_one_l_z_plus_half_l_m_plus_two_l_tsdf():
    from methods.volumefusion.model import volumefusion_loss

    cfg = load_config(VolumeFusionConfig, "volumefusion/paper.yaml")
    torch.manual_seed(0)
    Kf = torch.tensor([[[4.0, 0, 2.5], [0, 4.0, 1.5], [0, 0, 1]]])  # 4 x 6 feature maps
    out = {"depth": 2 + torch.rand(1, 4, 6), "mask_prob": torch.rand(1, 4, 6), "K_feat": Kf,
           "ref_to_src": torch.eye(4).expand(1, 2, 4, 4),  # neighbours at the reference: all overlap
           "tsdf": torch.rand(3, 3, 4) * 2 - 1}
    total, parts = volumefusion_loss(out, torch.full((1, 4, 6), 2.5), torch.rand(3, 3, 4) * 2 - 1, cfg)
    assert min(parts["loss_depth"], parts["loss_mask"], parts["loss_tsdf"]) > 0.01
    # alpha, beta, gamma = 1.0, 0.5, 2.0 (Sec. 3.4): dropping any weight moves the total
    want = 1.0 * parts["loss_depth"] + 0.5 * parts["loss_mask"] + 2.0 * parts["loss_tsdf"]
    assert total.item() == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("use_mask, embedded", [(True, "masked_depth"), (False, "depth")])
def test_stage2_embeds_the_masked_depth_and_the_no_mask_ablation_the_unmasked_one(use_mask, embedded):
    from methods.volumefusion.model import VolumeFusionNet

    torch.manual_seed(0)
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", [
        "stage1.image_height=32", "stage1.image_width=48", "stage1.feature_channels=4", "stage1.depth_planes=8",
        "stage1.hourglass_channels=4", "stage1.hourglass_stacks=1", "stage2.hourglass_stacks=1",
        f"stage2.use_mask={str(use_mask).lower()}"])
    net = VolumeFusionNet(cfg).eval()
    images = torch.rand(2, 3, 3, 32, 48)
    K = torch.tensor([[40.0, 0, 23.5], [0, 40.0, 15.5], [0, 0, 1]]).expand(2, 3, 3)
    T = torch.eye(4, dtype=torch.float64).expand(2, 3, 4, 4).clone()
    T[:, 1, 0, 3], T[:, 2, 0, 3] = -0.1, 0.1  # neighbours 10 cm left and right
    with torch.no_grad():
        s1 = net.run_stage1(images, K, T)
        # a threshold at the median of M~ masks half the pixels out: Z^ and Z~ differ
        cfg.stage1.mask_threshold = float(s1["mask_prob"].median())
        s1 = net.run_stage1(images, K, T)
        assert 0 < int((s1["masked_depth"] == 0).sum()) < s1["depth"].numel()
        seen = {}

        def stage2(features, K_feat, cam_to_world, depths, grid):
            seen["depths"] = depths
            return {"tsdf": torch.zeros(grid.shape), "count": torch.zeros(grid.shape)}

        net.stage2.forward = stage2
        net(images, K, T, GRID)
    torch.testing.assert_close(seen["depths"], s1[embedded], rtol=0, atol=0)
