"""`reconbench perf matching`: the winner-take-all sweep finds a textured plane at its depth."""
import torch

from bench.perf.matching import _neighbours, wta_depth


def test_wta_sweep_finds_a_fronto_parallel_plane_at_two_metres():
    torch.manual_seed(0)
    c, h, w, fx, z, tx = 8, 32, 48, 40.0, 2.0, 0.1
    K = torch.tensor([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
    ref = torch.nn.functional.avg_pool2d(torch.randn(1, c, h, w + 8), 3, 1, 1)[0]
    shift = int(fx * tx / z)  # 2 px: a source camera tx to the right sees the plane moved left
    src = torch.roll(ref, -shift, dims=-1)
    T = torch.eye(4)
    T[0, 3] = -tx  # ref_to_src: the source centre at +tx
    depths = 1 / torch.linspace(1 / 6.0, 1 / 0.5, 64)
    d = wta_depth(ref[..., :w], [src[..., :w]], K, [T], depths)
    inner = d[4:-4, 4:-4]
    assert ((inner - z).abs() <= 0.1 * z).float().mean() > 0.95
    # with no parallax to find (the source is the reference itself) the sweep does not find 2 m
    flat = wta_depth(ref[..., :w], [ref[..., :w]], K, [T], depths)[4:-4, 4:-4]
    assert ((flat - z).abs() <= 0.1 * z).float().mean() < 0.5


def test_neighbours_skip_frames_closer_than_the_baseline():
    import numpy as np

    poses = np.stack([np.eye(4)] * 6)
    for i, x in enumerate([0.0, 0.03, 0.05, 0.1, 0.2, 0.21]):
        poses[i, 0, 3] = x
    assert _neighbours(poses, 3, 0.08) == [0, 4]
    assert _neighbours(poses, 0, 0.08) == [3]
