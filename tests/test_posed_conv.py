"""PosedConv (Sec. 3.3, supplement Algorithms 1-4; docs/paper-readings.md reads the discrete rotation)."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

from methods.volumefusion.posed_conv import PosedConv, interpolation_matrix, kernel_offsets, sample_points

torch.set_num_threads(1)


def rot_about(axis: int, quarter_turns: int) -> np.ndarray:
    vec = np.zeros(3)
    vec[axis] = quarter_turns * np.pi / 2
    return Rotation.from_rotvec(vec).as_matrix()


def rotate_grid(V: torch.Tensor, R: np.ndarray) -> torch.Tensor:
    """V (... x n x n x n) turned about its centre by R, a signed permutation: out(x) = V(R^T x)."""
    n = V.shape[-1]
    c = (n - 1) / 2
    x = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    src = np.rint((x - c) @ R + c).astype(int)  # rows: (R^T (x - c))^T + c
    return V[..., src[:, 0], src[:, 1], src[:, 2]].reshape(V.shape)


def rotate_kernel(W: np.ndarray, R: np.ndarray, mode: str) -> np.ndarray:
    w = W.shape[-1]
    A = interpolation_matrix(R, w, mode)
    flat = W.reshape(W.shape[0], W.shape[1], -1)
    return (flat @ A.T).reshape(W.shape)


@pytest.mark.parametrize("mode", ["discrete", "interp"])
def test_identity_rotation_returns_the_reservoir_kernel_exactly(mode, rng):
    W = rng.standard_normal((4, 3, 3, 3, 3))
    assert np.array_equal(rotate_kernel(W, np.eye(3), mode), W)


@pytest.mark.parametrize("mode", ["discrete", "interp"])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("turns", [1, 2, 3])
@pytest.mark.parametrize("w", [3, 5])
def test_quarter_turns_permute_the_kernel_like_numpy_rot90(mode, axis, turns, w, rng):
    W = rng.standard_normal((2, 2, w, w, w))
    R = rot_about(axis, turns)
    got = rotate_kernel(W, R, mode)  # got(p) = W(R p): W sampled in reverse
    # np.rot90(m, 1, axes=(a, b)) is out(p) = m(Q p) with Q: e_a -> -e_b, e_b -> e_a
    # (centred kernel coordinates); find the k whose Q^k is R and compare with rot90 by k
    a, b = [d for d in range(3) if d != axis]
    Q = np.eye(3)
    Q[[a, a, b, b], [a, b, a, b]] = [0.0, 1.0, -1.0, 0.0]
    k = next(k for k in range(4) if np.allclose(np.linalg.matrix_power(Q, k), R))
    assert k == turns % 4 or k == (-turns) % 4
    assert np.array_equal(got, np.rot90(W, k, axes=(2 + a, 2 + b)))


def test_discrete_rotation_never_samples_outside_the_kernel():
    rots = Rotation.random(1000, random_state=0).as_matrix()
    for w in (3, 5):
        for R in rots:
            q = sample_points(R, w, "discrete")
            assert q.min() >= 0.0 and q.max() <= w - 1


def test_interp_rotation_leaves_the_kernel_before_clamping():
    # the contrast with `discrete`: a 45 degree turn takes corner voxels outside
    R = Rotation.from_rotvec([0, 0, np.pi / 4]).as_matrix()
    p = np.array([1.0, 1.0, 1.0])
    assert np.abs(R @ p).max() > 1.0
    q = sample_points(R, 3, "interp")
    assert q.min() >= 0 and q.max() <= 2


def test_discrete_maps_cube_to_ball_and_back_where_interp_clamps():
    # a 45 degree turn about z, w = 3; kernel voxel (i, j, k) has offset p = (i, j, k) - 1
    R = Rotation.from_rotvec([0, 0, np.pi / 4]).as_matrix()
    s = np.sqrt(0.5)

    def at(mode, ijk):
        return sample_points(R, 3, mode)[np.ravel_multi_index(ijk, (3, 3, 3))]

    # corner (2, 2, 2): p = (1, 1, 1) -> ball p / sqrt 3 -> turned (0, sqrt 2, 1) / sqrt 3 -> cube (0, 1, s)
    np.testing.assert_allclose(at("discrete", (2, 2, 2)), [1, 2, 1 + s], rtol=0, atol=1e-12)
    # interp: R p = (0, sqrt 2, 1) leaves the kernel; the nearest point inside is (0, 1, 1)
    np.testing.assert_allclose(at("interp", (2, 2, 2)), [1, 2, 2], rtol=0, atol=1e-12)
    # face centre (2, 1, 1): p = (1, 0, 0) turns to (s, s, 0); the ball-to-cube map stretches it
    # to the edge (1, 1, 0), interp leaves it where it is
    np.testing.assert_allclose(at("discrete", (2, 1, 1)), [2, 2, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(at("interp", (2, 1, 1)), [1 + s, 1 + s, 1], rtol=0, atol=1e-12)
    # edges (1, 1, 0) reach the face centre (0, 1, 0) in both modes; the centre stays
    np.testing.assert_allclose(at("discrete", (2, 2, 1)), [1, 2, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(at("discrete", (1, 1, 1)), [1, 1, 1], rtol=0, atol=0)


@pytest.mark.parametrize("mode", ["discrete", "interp"])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("turns", [1, 3])
def test_posedconv_of_the_scene_turned_with_camera_n_is_the_turned_posedconv(mode, axis, turns):
    # camera 1 in any orientation defines the world; camera n is camera 1 turned by R (world
    # frame): R_n = R R_1. A scene seen by camera n as camera 1 sees V is V turned by R, and
    # its PosedConv (kernel W^R_n) must be camera 1's PosedConv (kernel W) turned by R.
    # Half turns are their own inverse, so quarter turns pin the direction of R_(1->n).
    torch.manual_seed(0)
    layer = PosedConv(2, 3, 3, rotation=mode, bias=False).double()
    R1 = Rotation.random(random_state=5).as_matrix()
    R = rot_about(axis, turns)
    cams = np.stack([R1, R @ R1])
    V = torch.randn(2, 7, 7, 7, dtype=torch.float64)
    zero = torch.zeros_like(V)  # an empty view adds nothing: each output is one view's / 2
    by_1 = layer(torch.stack([V, zero]), cams)
    by_n = layer(torch.stack([zero, rotate_grid(V, R)]), cams)
    torch.testing.assert_close(by_n, rotate_grid(by_1, R), rtol=0, atol=1e-12)


def test_interp_posedconv_is_equivariant_under_a_generic_rotation_inside_the_kernels_ball():
    # a linear reservoir kernel W(p) = a . p + b, interpolated exactly wherever interp need not
    # clamp (|p| <= r), and a point feature at the grid centre (turned, it stays): conv(V, W)(x)
    # = W(-x), so the scene turned with camera n must give W(-R^T x) there
    w, r, n = 5, 2, 9
    layer = PosedConv(1, 1, w, rotation="interp", bias=False).double()
    a, b = np.array([0.3, -0.7, 0.5]), 0.2
    with torch.no_grad():
        layer.weight.copy_(torch.from_numpy(kernel_offsets(w) @ a + b).reshape(1, 1, w, w, w))
    R1 = Rotation.random(random_state=6).as_matrix()
    R = Rotation.from_rotvec([0.3, -0.5, 0.4]).as_matrix()
    V = torch.zeros(2, 1, n, n, n, dtype=torch.float64)
    V[1, 0, n // 2, n // 2, n // 2] = 1.0
    out = 2 * layer(V, np.stack([R1, R @ R1]))[0]
    x = kernel_offsets(n)  # offsets from the centre of the 9^3 grid
    inside = np.linalg.norm(x, axis=1) <= r
    got = out.detach().reshape(-1).numpy()[inside]
    want = (-x[inside] @ R) @ a + b  # W(-R^T x)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert inside.sum() == 33  # the ball of radius 2: every voxel within 2 of the centre


@pytest.mark.parametrize("mode", ["discrete", "interp", "none"])
def test_posedconv_equals_conv3d_when_all_cameras_share_orientation(mode):
    torch.manual_seed(0)
    layer = PosedConv(3, 5, 3, rotation=mode).double()
    layer.tile = 2  # many tiles on this small grid: the frustum-restricted (tiled) path
    R = Rotation.random(random_state=1).as_matrix()
    rots = np.stack([R] * 4)
    views = torch.randn(4, 3, 7, 6, 8, dtype=torch.float64)
    views[1, :, :3] = 0  # frusta that cover part of the grid (the cropped path)
    views[2, :, :, 4:] = 0
    views[3] = 0  # two small blobs in opposite corners: most tiles skipped
    views[3, :, :2, :2, :2] = torch.randn(3, 2, 2, 2, dtype=torch.float64)
    views[3, :, -1:, -1:, -2:] = torch.randn(3, 1, 1, 2, dtype=torch.float64)
    got = layer(views, rots)
    want = F.conv3d(views, layer.weight, padding=1).mean(0) + layer.bias.view(-1, 1, 1, 1)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_none_mode_ignores_the_camera_rotations():
    torch.manual_seed(0)
    layer = PosedConv(2, 2, 3, rotation="none").double()
    rots = Rotation.random(3, random_state=2).as_matrix()
    views = torch.randn(3, 2, 5, 5, 5, dtype=torch.float64)
    want = F.conv3d(views, layer.weight, padding=1).mean(0) + layer.bias.view(-1, 1, 1, 1)
    torch.testing.assert_close(layer(views, rots), want)


def test_each_view_convolves_with_its_own_rotated_kernel():
    torch.manual_seed(0)
    layer = PosedConv(2, 3, 3, rotation="discrete").double()
    rots = Rotation.random(3, random_state=3).as_matrix()
    views = torch.randn(3, 2, 6, 6, 6, dtype=torch.float64)
    K = layer.rotated_kernels(rots)
    want = sum(F.conv3d(views[n : n + 1], K[n], padding=1)[0] for n in range(3)) / 3
    torch.testing.assert_close(layer(views, rots) - layer.bias.view(-1, 1, 1, 1), want)
    # the first camera defines the world: its kernel is W itself
    torch.testing.assert_close(K[0], layer.weight)
    assert not torch.allclose(K[1], layer.weight)


def test_a_camera_turned_by_90_degrees_gets_the_rot90_kernel():
    torch.manual_seed(0)
    layer = PosedConv(1, 1, 3, rotation="discrete").double()
    R1 = np.eye(3)
    R2 = rot_about(1, 1)  # second camera turned 90 degrees about world y
    K = layer.rotated_kernels(np.stack([R1, R2]))
    W = layer.weight.detach().numpy()
    cands = [np.rot90(W, k, axes=(2, 4)) for k in (1, -1)]
    assert any(np.array_equal(K[1].detach().numpy(), c) for c in cands)


def test_count_normalises_by_the_views_that_see_each_voxel():
    torch.manual_seed(0)
    layer = PosedConv(1, 1, 1, rotation="none", bias=False).double()
    with torch.no_grad():
        layer.weight.fill_(1.0)
    views = torch.zeros(3, 1, 2, 2, 2, dtype=torch.float64)
    views[0, 0, 0] = 2.0
    views[1, 0, 0] = 4.0
    count = (views != 0).any(1).sum(0).double()
    out = layer(views, np.stack([np.eye(3)] * 3), count=count)
    assert torch.allclose(out[0, 0], torch.full((2, 2), 3.0, dtype=torch.float64))
    assert torch.all(out[0, 1] == 0)


@pytest.mark.parametrize("mode", ["discrete", "interp"])
def test_gradients_reach_the_reservoir_kernel_through_the_interpolation(mode):
    torch.manual_seed(0)
    layer = PosedConv(2, 2, 3, rotation=mode).double()
    layer.tile = 2  # the tiled path for the sparse view
    rots = Rotation.random(2, random_state=4).as_matrix()
    # each view is zero outside its frustum (mask), as stage 2 builds it: the layer treats
    # a view's zeros as outside its support, so the input checked is the masked volume
    values = torch.randn(2, 2, 5, 5, 5, dtype=torch.float64, requires_grad=True)
    mask = torch.ones(2, 1, 5, 5, 5, dtype=torch.float64)
    mask[1, :, 1:] = 0  # view 1 is sparse (a slab and one voxel)
    mask[1, :, 4, 4, 4] = 1.0

    def f(weight, vals):
        K = torch.einsum(
            "oci,nti->noct", weight.reshape(2, 2, 27), layer.interpolation_matrices(rots)
        ).reshape(-1, 2, 2, 3, 3, 3)
        return layer.accumulate(vals * mask, K)

    weight = layer.weight.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(f, (weight, values), eps=1e-6, atol=1e-6)
    views = (values * mask).detach()
    # and through the module's own forward
    layer.weight.grad = None
    layer(views, rots).sum().backward()
    assert layer.weight.grad is not None and torch.isfinite(layer.weight.grad).all()
    assert layer.weight.grad.abs().sum() > 0


def test_even_kernel_and_unknown_mode_are_refused():
    with pytest.raises(ValueError, match="odd"):
        PosedConv(1, 1, 4)
    with pytest.raises(ValueError, match="rotation"):
        PosedConv(1, 1, 3, rotation="spin")


@pytest.mark.parametrize("mode", ["discrete", "interp"])
def test_rotations_printed_with_six_decimals_rotate_the_kernel_as_the_exact_ones(mode):
    # ScanNet's pose files are %f: R R^T is off I by ~2e-6, enough to push a discrete
    # sample past the kernel's edge unless the rotation is made orthonormal first
    from methods.volumefusion.posed_conv import relative_rotations

    for seed in range(100):
        cams = Rotation.random(2, random_state=seed).as_matrix()  # two cameras' cam_to_world rotations
        exact, printed = relative_rotations(cams)[1], relative_rotations(np.round(cams, 6))[1]
        np.testing.assert_allclose(interpolation_matrix(printed, 3, mode), interpolation_matrix(exact, 3, mode), atol=1e-4)


def test_a_matrix_far_from_a_rotation_is_refused():
    sheared = np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    for bad in (sheared, 1.5 * np.eye(3), np.zeros((3, 3)), np.diag([1.0, 1.0, -1.0])):
        with pytest.raises(ValueError, match="not a rotation"):
            sample_points(bad, 3, "discrete")
