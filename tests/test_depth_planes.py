"""geometry/depth_planes.py: the inverse-depth planes and the homography warp."""
import numpy as np
import torch

from geometry.camera import invert_pose, project_points
from geometry.depth_planes import (
    depth_to_plane_index,
    plane_depths,
    plane_index_to_depth,
    plane_sample_grid,
    warp_to_planes,
)

K = torch.tensor([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]], dtype=torch.float64)


def test_planes_are_z_min_times_D_over_d_uniform_in_inverse_depth():
    z = plane_depths(0.5, 48, dtype=torch.float64)
    assert z.shape == (48,)
    assert z[0].item() == 24.0 and z[-1].item() == 0.5  # d = 1 is 24 m, d = D is z_min
    assert z[11].item() == 2.0  # d = 12: 0.5 * 48 / 12
    inv = 1 / z
    np.testing.assert_allclose(torch.diff(inv).numpy(), 1 / 24.0, rtol=1e-12)
    idx = depth_to_plane_index(torch.tensor(2.0, dtype=torch.float64), 0.5, 48)
    assert idx.item() == 11.0
    assert plane_index_to_depth(idx, 0.5, 48).item() == 2.0


def test_warping_a_fronto_parallel_textured_plane_aligns_the_neighbour_at_the_right_plane():
    """The source camera sits 0.5 m to the right; a plane at z = 2 m (plane d = 12) has a
    disparity of f b / z = 25 px, so the source image is the reference shifted by 25 px.
    At plane 12 the warped source equals the reference exactly; at every other plane it
    does not."""
    rng = np.random.default_rng(0)
    h, w, shift = 120, 160, 25
    texture = rng.random((h, w + shift)).astype(np.float32)
    ref = texture[:, :w]
    src = texture[:, shift:]  # src[:, u - shift] = texture[:, u] = ref[:, u]
    src_to_world = np.eye(4)
    src_to_world[0, 3] = 0.5
    ref_to_src = torch.tensor(invert_pose(src_to_world))[None]  # world is the ref frame
    depths = plane_depths(0.5, 48)
    warped, mask = warp_to_planes(torch.tensor(src)[None, None], K, K, ref_to_src, depths, return_mask=True)
    assert warped.shape == (1, 1, 48, h, w)
    k = 11  # plane d = 12 at 2 m
    # exact up to the float32 rounding of grid_sample's coordinates (~1e-5 px)
    np.testing.assert_allclose(warped[0, 0, k, :, shift:].numpy(), ref[:, shift:], atol=1e-4)
    assert mask[0, k, :, shift:].all() and not mask[0, k, :, : shift - 1].any()
    err = (warped[0, 0, :, :, shift:] - torch.tensor(ref[:, shift:])).abs().mean(dim=(1, 2))
    assert err.argmin().item() == k
    assert (err[torch.arange(48) != k] > 0.05).all()


def test_plane_points_project_where_the_pinhole_model_puts_them(rng):
    """The homography grid equals projecting the back-projected plane point (numpy), for a
    general rotation and translation; points behind the source camera are masked."""
    R, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    R *= np.sign(np.linalg.det(R))
    ref_to_src = np.eye(4)
    ref_to_src[:3, :3] = R
    ref_to_src[:3, 3] = rng.standard_normal(3)
    depths = torch.tensor([0.7, 3.0])
    uv, z = plane_sample_grid(K, K, torch.tensor(ref_to_src)[None], depths, (12, 16))
    Kn = K.numpy()
    for i, zd in enumerate(depths.tolist()):
        v, u = np.mgrid[0:12, 0:16]
        pts = np.stack([(u - Kn[0, 2]) / Kn[0, 0] * zd, (v - Kn[1, 2]) / Kn[1, 1] * zd, np.full(u.shape, zd)], -1)
        uv_np, z_np = project_points(pts.reshape(-1, 3), Kn, ref_to_src)
        np.testing.assert_allclose(z[0, i].numpy().ravel(), z_np, rtol=1e-5, atol=1e-6)  # float32 points
        front = z_np > 0
        np.testing.assert_allclose(uv[0, i].numpy().reshape(-1, 2)[front], uv_np[front], rtol=1e-5, atol=1e-4)
    # a camera turned around sees nothing of the reference's planes
    behind = np.diag([-1.0, 1.0, -1.0, 1.0])
    out, mask = warp_to_planes(torch.ones(1, 1, 12, 16), K, K, torch.tensor(behind)[None], depths, return_mask=True)
    assert not mask.any() and (out == 0).all()
