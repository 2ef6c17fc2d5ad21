"""VolumeFusion stage 1 (Sec. 3.1): planes, cost volume warping, soft-argmax, mask, losses."""
import numpy as np
import pytest
import torch

from methods.volumefusion.config import Stage1Config
from geometry.camera import scale_intrinsics
from methods.volumefusion.cost_volume import build_cost_volume
from methods.volumefusion.losses import depth_loss, gt_overlap_mask, mask_loss, stage1_loss
from methods.volumefusion.stage1 import Stage1Net, neighbour_indices, overlap_mask, soft_argmax_depth

TINY = Stage1Config(image_height=32, image_width=48, feature_channels=4, depth_planes=8, hourglass_channels=4,
                    hourglass_stacks=1)


def _K(f, w, h):
    return torch.tensor([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]], dtype=torch.float32)


def _shift(x_m):
    """ref_to_src of a neighbour whose camera sits at +x_m along the reference's x axis."""
    T = torch.eye(4)
    T[0, 3] = -x_m
    return T


def test_plane_hypotheses_are_z_min_D_over_d():
    net = Stage1Net(Stage1Config(feature_channels=4, hourglass_channels=4, hourglass_stacks=1))
    d = torch.arange(1, 49, dtype=torch.float64)
    assert net.depths.shape == (48,)
    torch.testing.assert_close(net.depths.double(), 0.5 * 48 / d, rtol=1e-6, atol=0)
    assert float(net.depths[0]) == pytest.approx(24.0) and float(net.depths[-1]) == pytest.approx(0.5)


def test_depth_is_soft_argmax_over_inverse_depth_planes():
    depths = 0.5 * 8 / torch.arange(1, 9, dtype=torch.float32)
    logits = torch.full((1, 8, 3, 4), -1e4)
    logits[0, 5] = 1e4  # one-hot on plane index 5 (d = 6)
    depth, prob = soft_argmax_depth(logits, depths)
    torch.testing.assert_close(depth, torch.full((1, 3, 4), float(depths[5])))
    # equal logits on two planes: the mean of their depths
    logits = torch.full((1, 8, 1, 1), -1e4)
    logits[0, 2] = logits[0, 3] = 0.0
    depth, _ = soft_argmax_depth(logits, depths)
    assert float(depth) == pytest.approx(float(depths[2] + depths[3]) / 2, rel=1e-6)


def test_overlap_mask_is_max_over_planes_of_the_overlap_softmax():
    logits = torch.zeros(1, 2, 4, 1, 1)
    logits[0, 1, 2] = np.log(3.0)  # P(overlap) = 3 / (1 + 3) = 0.75 on plane 2, 0.5 elsewhere
    mask, p = overlap_mask(logits)
    assert float(mask) == pytest.approx(0.75)
    assert p.shape == (1, 4, 1, 1) and float(p[0, 0]) == pytest.approx(0.5)


def test_warping_aligns_a_fronto_parallel_textured_plane_at_its_plane():
    """The neighbour sits 4 px of disparity away at plane k's depth: its features warped on
    plane k equal the reference's exactly, on every other plane they do not."""
    torch.manual_seed(0)
    h, w, c, D, k = 12, 20, 3, 8, 4
    depths = 0.5 * D / torch.arange(1, D + 1, dtype=torch.float32)
    f = 50.0
    z = float(depths[k])
    baseline = 4 * z / f  # disparity f b / z = 4 px
    src = torch.rand(1, c, h, w)
    ref = torch.zeros(1, c, h, w)
    ref[..., 4:] = src[..., :-4]  # a point at ref column u is seen at source column u - 4
    vol = build_cost_volume(ref, src[:, None], _K(f, w, h)[None], _shift(baseline)[None, None], depths)
    assert vol.shape == (1, 2 * c, D, h, w)
    torch.testing.assert_close(vol[:, :c, 0], ref)  # reference channels repeat on every plane
    warped = vol[:, c:]
    err = (warped[..., 4:] - ref[:, :, None, :, 4:]).abs().mean(dim=(0, 1, 3, 4))
    assert float(err[k]) < 1e-5
    assert int(err.argmin()) == k and float(err[[i for i in range(D) if i != k]].min()) > 0.05
    # a point outside the neighbour image is zero (column 0..3 of the reference)
    assert float(warped[:, :, k, :, :4].abs().max()) == 0.0


def test_K_scaling_keeps_pixel_centres():
    K = _K(100.0, 128, 96)[None]
    Kf = scale_intrinsics(K, (96, 128), (24, 32))
    assert float(Kf[0, 0, 0]) == pytest.approx(25.0)
    assert float(Kf[0, 0, 2]) == pytest.approx(15.5)  # centre of a 32-wide image
    assert float(Kf[0, 1, 2]) == pytest.approx(11.5)


def test_gt_overlap_mask_of_two_shifted_neighbours():
    """Plane at 2 m, neighbours at +-b with 4 px disparity: columns 0-3 leave the right
    neighbour's image, the last 4 the left one's; pixels without depth are unknown."""
    h, w, f, z = 6, 16, 40.0, 2.0
    b = 4 * z / f
    depth = torch.full((1, h, w), z)
    depth[0, 0, 7] = 0.0
    T = torch.stack([_shift(b), _shift(-b)])[None]
    mask, known = gt_overlap_mask(depth, _K(f, w, h)[None], T)
    expected = torch.zeros(1, h, w)
    expected[..., 4 : w - 4] = 1
    expected[0, 0, 7] = 0
    torch.testing.assert_close(mask, expected)
    assert bool(known[0, 0, 7]) is False and int(known.sum()) == h * w - 1
    # a neighbour looking the other way (180 degrees about y) sees nothing: all zero
    R = torch.eye(4)
    R[0, 0] = R[2, 2] = -1
    mask, _ = gt_overlap_mask(depth, _K(f, w, h)[None], torch.stack([_shift(b), R])[None])
    assert float(mask.sum()) == 0.0


def test_depth_loss_is_smooth_l1_on_gt_overlap_pixels_only():
    gt = torch.full((1, 2, 2), 2.0)
    m = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
    pred = torch.tensor([[[2.5, 4.0], [100.0, -50.0]]])  # errors 0.5 (quadratic), 2 (linear)
    lz = depth_loss(pred, gt, m, beta=1.0)
    assert float(lz) == pytest.approx((0.5 * 0.5**2 + (2.0 - 0.5)) / 2)


def test_mask_loss_is_l1_over_known_pixels():
    pred = torch.tensor([[[0.7, 0.2, 1.0]]])
    gt = torch.tensor([[[1.0, 0.0, 0.0]]])
    known = torch.tensor([[[True, True, False]]])
    assert float(mask_loss(pred, gt, known)) == pytest.approx((0.3 + 0.2) / 2)


def test_stage1_loss_weights_alpha_and_beta():
    h, w, f, z = 6, 16, 40.0, 2.0
    T = torch.stack([_shift(4 * z / f), _shift(-4 * z / f)])[None]
    gt = torch.full((1, h, w), z)
    out = {"depth": gt + 0.5, "mask_prob": torch.full((1, h, w), 0.5), "K_feat": _K(f, w, h)[None]}
    cfg = Stage1Config()
    total, parts = stage1_loss(out, gt, T, cfg)
    assert parts["loss_depth"] == pytest.approx(0.125)
    assert parts["loss_mask"] == pytest.approx(0.5)
    assert float(total) == pytest.approx(1.0 * 0.125 + 0.5 * 0.5)


def test_stage1_net_outputs_at_quarter_resolution_and_masks_by_threshold():
    torch.manual_seed(0)
    net = Stage1Net(TINY).eval()
    K = _K(40.0, 48, 32)[None]
    T = torch.stack([_shift(0.1), _shift(-0.1)])[None]
    with torch.no_grad():
        out = net(torch.rand(1, 3, 32, 48), torch.rand(1, 2, 3, 32, 48), K, T)
    assert out["depth"].shape == out["mask_prob"].shape == out["masked_depth"].shape == (1, 8, 12)
    assert out["features"].shape == (1, 4, 8, 12) and out["prob_volume"].shape == (1, 8, 8, 12)
    torch.testing.assert_close(out["prob_volume"].sum(1), torch.ones(1, 8, 12))
    keep = out["mask_prob"] > TINY.mask_threshold
    torch.testing.assert_close(out["masked_depth"], torch.where(keep, out["depth"], torch.zeros_like(out["depth"])))
    d = out["depth"]
    assert float(d.min()) >= 0.5 - 1e-5 and float(d.max()) <= 4.0 + 1e-5  # inside the plane range
    torch.testing.assert_close(out["K_feat"][0, 0, 0], torch.tensor(10.0))


def test_stage1_net_rejects_image_sizes_off_the_stride():
    net = Stage1Net(TINY)
    with pytest.raises(ValueError, match="multiple of the feature stride"):
        net(torch.rand(1, 3, 30, 48), torch.rand(1, 2, 3, 30, 48), _K(40.0, 48, 30)[None], torch.eye(4).repeat(1, 2, 1, 1))


def test_end_frames_use_the_two_nearest_neighbours():
    assert neighbour_indices(5, 10) == [4, 6]
    assert neighbour_indices(0, 10) == [1, 2]
    assert neighbour_indices(9, 10) == [8, 7]
    with pytest.raises(ValueError, match="3 frames"):
        neighbour_indices(0, 2)


def test_under_bf16_autocast_cameras_and_sample_grids_stay_fp32():
    # bf16 keeps 8 bits of mantissa: pixel 60 would be sampled up to 0.25 px off, about the
    # parallax stage 1 has to see (docs/models.md, `perf parallax`)
    from geometry.depth_planes import warp_to_planes

    u = torch.arange(64, dtype=torch.float32).expand(1, 1, 48, 64)  # a ramp: value = u
    K = torch.tensor([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    same_camera = torch.eye(4).expand(1, 4, 4)
    out = warp_to_planes(u.to(torch.bfloat16), K, K, same_camera, torch.tensor([1.0, 2.0]))
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float()[..., 1:-1], u.expand(1, 1, 2, 48, 64)[..., 1:-1], rtol=0, atol=0)
    cfg = Stage1Config(feature_channels=4, depth_planes=4, hourglass_channels=4, hourglass_stacks=1)
    net = Stage1Net(cfg)
    Kb = torch.tensor([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])[None]
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        res = net(torch.rand(1, 3, 48, 64), torch.rand(1, 2, 3, 48, 64), Kb, torch.eye(4).expand(1, 2, 4, 4))
    assert res["K_feat"].dtype == torch.float32
    torch.testing.assert_close(res["K_feat"], scale_intrinsics(Kb, (48, 64), (12, 16)))
