import numpy as np
import pytest
import torch
import trimesh

from geometry.camera import (
    backproject_depth,
    backproject_pixels,
    invert_pose,
    look_at,
    project_points,
    reproject_depth,
    resize_image,
    scale_intrinsics,
    transform_points,
)
from geometry.render import MeshRenderer, distance_to_mesh, render_depth
from geometry.fusion import FusionConfig, fuse_tsdf, fuse_tsdfs, fuse_to_mesh, fusion_bounds
from geometry.tsdf import TSDFIntegrator, filter_weight, tsdf_to_mesh
from geometry.types import TSDFVolume

K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])


def random_pose(rng):
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.quaternion_matrix(q)[:3, :3]
    T[:3, 3] = rng.standard_normal(3)
    return T


def test_backproject_then_project_returns_the_pixels(rng):
    depth = rng.uniform(0.5, 5, (120, 160)).astype(np.float32)
    T = random_pose(rng)
    pts = backproject_depth(depth, K, T)
    uv, z = project_points(pts, K, invert_pose(T))
    v, u = np.mgrid[0:120, 0:160]
    np.testing.assert_allclose(uv[:, 0], u.ravel(), atol=1e-6)
    np.testing.assert_allclose(uv[:, 1], v.ravel(), atol=1e-6)
    np.testing.assert_allclose(z, depth.ravel(), rtol=1e-6)


def test_torch_projection_matches_numpy(rng):
    depth = rng.uniform(0.5, 5, (2, 12, 16)).astype(np.float32)
    Kt = torch.tensor(np.stack([K, K]), dtype=torch.float64)
    pts = backproject_pixels(torch.tensor(depth, dtype=torch.float64), Kt)
    np.testing.assert_allclose(pts[0].reshape(-1, 3).numpy(), backproject_depth(depth[0], K), atol=1e-9)
    T = torch.tensor(np.stack([random_pose(rng), random_pose(rng)]))
    world = transform_points(T, pts)
    back = transform_points(torch.linalg.inv(T), world)
    np.testing.assert_allclose(back.numpy(), pts.numpy(), atol=1e-9)
    uv, z = project_points(pts.reshape(2, -1, 3), Kt)
    np.testing.assert_allclose(z.numpy().ravel(), depth.ravel(), rtol=1e-6)
    np.testing.assert_allclose(uv[0, 17].numpy(), [17 % 16, 17 // 16], atol=1e-6)


def test_resizing_an_image_rescales_K_so_rays_are_unchanged():
    img = np.zeros((120, 160, 3), np.uint8)
    small, K2 = resize_image(img, K, (60, 80))
    assert small.shape == (60, 80, 3)
    # the centre of the image keeps its ray
    np.testing.assert_allclose(K2[:2, 2], [39.5, 29.5])
    np.testing.assert_allclose(np.diag(K2)[:2], [50, 50])
    # the corner pixel of the small image covers the 2x2 block at the big image's corner
    assert scale_intrinsics(K, (120, 160), (240, 320))[0, 2] == pytest.approx(159.5)


def test_reproject_depth_between_cameras_sharing_a_pose():
    depth = np.full((120, 160), 2.0, np.float32)
    depth[:, :80] = 1.0
    K_big = scale_intrinsics(K, (120, 160), (240, 320))
    out = reproject_depth(depth, K, K_big, (240, 320))
    assert out.shape == (240, 320)
    assert np.all(out[:, :150] == 1.0) and np.all(out[:, 170:] == 2.0)


def plane_mesh(z, half=3.0):
    m = trimesh.Trimesh(
        vertices=[[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]],
        faces=[[0, 2, 1], [0, 3, 2]],
    )
    return m


def test_rendered_depth_of_a_plane_at_known_depth_is_exact():
    d = render_depth(plane_mesh(2.0), K, np.eye(4), (120, 160))
    np.testing.assert_allclose(d, 2.0, atol=1e-5)
    # a tilted camera sees z-depth, not ray length: rotate the plane instead and check one pixel
    T = np.eye(4)
    T[:3, 3] = [0, 0, -1.0]  # camera 1 m behind the origin
    d = render_depth(plane_mesh(2.0), K, T, (120, 160))
    np.testing.assert_allclose(d, 3.0, atol=1e-5)


def test_render_of_an_empty_mesh_is_all_invalid():
    assert (MeshRenderer(trimesh.Trimesh()).depth(K, np.eye(4), (12, 16)) == 0).all()


def _box_views(box, n=12, hw=(120, 160)):
    r = MeshRenderer(box)
    poses = []
    for a in np.linspace(0, 2 * np.pi, n, endpoint=False):
        for tilt in (-0.5, 0.5):
            T = trimesh.transformations.rotation_matrix(a, [0, 1, 0]) @ trimesh.transformations.rotation_matrix(
                tilt, [1, 0, 0]
            )
            poses.append(T)
    return [(r.depth(K, T, hw), K, T) for T in poses]


def test_tsdf_fusion_of_a_plane_lies_within_1cm_at_4cm_voxels():
    plane = plane_mesh(2.0)
    frames = [(render_depth(plane, K, np.eye(4), (120, 160)), K, np.eye(4))]
    bounds = np.array([[-1.5, -1.0, 0.5], [1.5, 1.0, 2.5]])
    vol = fuse_tsdf(frames, FusionConfig(voxel_size=0.04, depth_max=5.0), bounds)
    mesh = tsdf_to_mesh(vol)
    assert len(mesh.vertices) > 100
    assert np.abs(mesh.vertices[:, 2] - 2.0).max() < 0.01
    # Atlas's convention: -1 in free space in front, unobserved 1 behind the band
    centres = vol.voxel_centres()
    free = (centres[..., 2] < 1.8) & vol.observed
    assert free.any() and np.all(vol.tsdf[free] == pytest.approx(-1.0))
    behind = centres[..., 2] > 2.2
    assert np.all(vol.tsdf[behind] == 1.0) and not vol.observed[behind].any()


def test_a_floater_seen_by_one_frame_goes_with_min_weight_and_the_plane_seen_by_two_stays():
    plane = render_depth(plane_mesh(2.0), K, np.eye(4), (120, 160))
    floater = plane.copy()
    floater[40:80, 60:100] = 1.0  # one frame's wrong depth: a patch 1 m in front of the wall
    holed = plane.copy()
    holed[40:80, 60:100] = 0.0  # which the other frame does not see (no depth there)
    bounds = np.array([[-1.5, -1.0, 0.5], [1.5, 1.0, 2.5]])
    frames = [(holed, K, np.eye(4)), (floater, K, np.eye(4))]
    vol = fuse_tsdf(frames, FusionConfig(voxel_size=0.04, depth_max=5.0), bounds)
    assert (np.abs(tsdf_to_mesh(vol).vertices[:, 2] - 1.0) < 0.05).any()
    kept = filter_weight(vol, 1.5)
    filtered, mesh = fuse_to_mesh(frames, FusionConfig(voxel_size=0.04, depth_max=5.0, min_weight=1.5), bounds)
    assert np.array_equal(filtered.tsdf, kept.tsdf)  # fusion's own weight filter is filter_weight
    z = mesh.vertices[:, 2]
    assert len(z) > 100 and np.abs(z - 2.0).max() < 0.01  # the floater is gone, the wall remains
    low = vol.weight < 1.5
    assert low.any() and np.all(kept.tsdf[low] == 1.0) and not kept.observed[low].any()
    assert np.array_equal(kept.tsdf[~low], vol.tsdf[~low])
    assert filter_weight(vol, 0.0) is vol


def test_fusion_at_several_voxel_sizes_shares_its_bounds_and_equals_each_fused_alone():
    plane = plane_mesh(2.0)
    frames = [(render_depth(plane, K, np.eye(4), (120, 160)), K, np.eye(4))]
    bounds = np.array([[-1.5, -1.0, 0.5], [1.5, 1.0, 2.5]])
    cfg = FusionConfig(depth_max=5.0)
    both = fuse_tsdfs(frames, cfg, bounds, (0.04, 0.08))
    assert sorted(both) == [0.04, 0.08]
    for v, vol in both.items():
        alone = fuse_tsdf(frames, FusionConfig(voxel_size=v, depth_max=5.0), bounds)
        assert vol.voxel_size == v and np.array_equal(vol.tsdf, alone.tsdf) and np.array_equal(vol.origin, alone.origin)
    with pytest.raises(ValueError, match="voxel_size, trunc_voxels and depth_max must be > 0"):
        FusionConfig(voxel_size=0.0)


def test_tsdf_fusion_of_a_box_room_lies_within_1cm_of_the_truth():
    box = trimesh.creation.box(extents=[4, 2.5, 3]).subdivide().subdivide()
    box.invert()  # seen from inside
    vol = fuse_tsdf(_box_views(box), FusionConfig(voxel_size=0.04, depth_max=5.0))
    mesh = tsdf_to_mesh(vol)
    dist = distance_to_mesh(box, mesh.vertices)
    assert np.median(dist) < 0.01 and np.percentile(dist, 99) < 0.02
    # it covers the walls the cameras saw (the four side walls)
    pts = box.sample(5000, seed=0) if hasattr(box, "sample") else None
    side = np.abs(pts[:, 1]) < 0.6
    d_back = distance_to_mesh(mesh, pts[side])
    assert np.mean(d_back < 0.05) > 0.95


def test_tsdf_volume_round_trips_through_npz(tmp_path, rng):
    vol = TSDFVolume(np.array([1.0, 2, 3]), 0.04, rng.uniform(-1, 1, (4, 5, 6)), rng.uniform(0, 3, (4, 5, 6)))
    vol.save(tmp_path / "v.npz")
    back = TSDFVolume.load(tmp_path / "v.npz")
    np.testing.assert_array_equal(back.tsdf, vol.tsdf)
    np.testing.assert_array_equal(back.weight, vol.weight)
    np.testing.assert_array_equal(back.origin, vol.origin)
    assert back.voxel_size == 0.04
    assert not list(tmp_path.glob("*.tmp"))


def test_loading_a_file_that_is_not_a_volume_names_it(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, something=np.zeros(3))
    with pytest.raises(ValueError, match="bad.npz.*missing"):
        TSDFVolume.load(p)


def test_look_at_points_z_at_the_target_with_y_down():
    from geometry.camera import look_at

    T = look_at([0, 0, 1.5], [2, 0, 1.5], up=(0, 0, 1))
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # forward
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image down = world down
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    # looking straight along `up` still gives a rotation
    T = look_at([0, 0, 0], [0, 0, 1], up=(0, 0, 1))
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def _views_seeing(points, frames, depth_max, tol=0.02):
    """(N,) how many frames (depth, K, cam_to_world) see each point: inside the image, at
    z-depth <= depth_max, and not behind the rendered surface."""
    count = np.zeros(len(points), int)
    for depth, K_, cam_to_world in frames:
        h, w = depth.shape
        uv, z = project_points(points, K_, invert_pose(cam_to_world))
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d = np.zeros(len(points))
        d[inside] = depth[v[inside], u[inside]]
        count += inside & (z <= depth_max) & (np.abs(d - z) < tol)
    return count


def test_tsdf_mesh_has_no_hole_where_three_frames_saw_the_wall():
    # A box room seen by five frames turning about the vertical, fused with a 3 m depth
    # limit that cuts floor, ceiling and walls. The mesh is then rendered at the same
    # frames and fused again, as the evaluation's trim does (metrics.visibility). Every
    # wall point that three frames saw stays on both meshes: the rims at frustum edges
    # and at the depth limit used to lose a cell at each meshing (the oracle's holes).
    room = trimesh.creation.box(extents=[8.0, 6.0, 2.6])
    room.invert()  # seen from inside
    renderer = MeshRenderer(room)
    look_along_x = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # camera z = world x, y down
    frames = []
    for yaw in np.linspace(-0.5, 0.5, 5):
        T = np.eye(4)
        T[:3, :3] = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])[:3, :3] @ look_along_x
        T[:3, 3] = [-0.5, 0.3, 0.2]
        frames.append((renderer.depth(K, T, (120, 160)), K, T))
    depth_max = 3.0
    _, mesh = fuse_to_mesh(frames, FusionConfig(voxel_size=0.04, depth_max=depth_max, mesh_extend=1))
    again = MeshRenderer(mesh)
    refused = [(again.depth(K_, T, depth.shape), K_, T) for depth, K_, T in frames]
    bounds = np.stack([mesh.bounds[0] - 0.1, mesh.bounds[1] + 0.1])
    _, trimmed = fuse_to_mesh(refused, FusionConfig(voxel_size=0.04, depth_max=10.0, mesh_extend=1), bounds)
    pts, _ = trimesh.sample.sample_surface(room, 40000, seed=0)
    seen = pts[_views_seeing(pts, frames, depth_max) >= 3]
    assert len(seen) > 500
    for name, m in (("mesh", mesh), ("re-fused mesh", trimmed)):
        gap = distance_to_mesh(m, seen)
        assert gap.max() < 0.03, f"{name}: {np.mean(gap >= 0.03):.2%} of the wall seen by >= 3 frames is a hole (worst {gap.max():.3f} m)"
        off = distance_to_mesh(room, m.vertices)
        assert np.median(off) < 0.01 and np.percentile(off, 95) < 0.025  # 2 cm: the cut corners


@pytest.mark.parametrize("depth_max", [2.0, 5.0])
def test_tsdf_integration_of_the_frustum_blocks_equals_integrating_every_block(depth_max, tiny_synthetic_scene):
    box = trimesh.creation.box(extents=[4, 2.5, 3]).subdivide().subdivide()
    box.invert()
    frames = _box_views(box, n=6)
    scene = tiny_synthetic_scene
    Kw = scene.frame(0).color_at((120, 160))[1]  # an off-centre principal point, other focal lengths
    r = MeshRenderer(scene.mesh())
    frames_room = [(r.depth(Kw, scene.poses[i], (120, 160)), Kw, scene.poses[i]) for i in range(0, len(scene), 5)]
    for views in (frames, frames_room):
        bounds = fusion_bounds(views, FusionConfig(depth_max=depth_max))
        culled = TSDFIntegrator(bounds, 0.04, depth_max=depth_max)
        every = TSDFIntegrator(bounds, 0.04, depth_max=depth_max, frustum_culling=False)
        for depth_m, K_, T in views:
            culled.integrate(depth_m, K_, T)
            every.integrate(depth_m, K_, T)
        a, b = culled.volume(), every.volume()
        assert b.observed.any() and b.observed.mean() < 1
        assert np.array_equal(a.tsdf, b.tsdf) and np.array_equal(a.weight, b.weight)
        assert culled.blocks_integrated < every.blocks_integrated


def test_one_name_per_camera_operation_gives_numpy_and_torch_the_same_numbers():
    T = look_at([0.3, -1.0, 1.2], [0.0, 2.0, 1.0])
    pts = np.array([[0.1, 2.0, 1.0], [-0.4, 3.0, 1.3], [0.5, 1.5, 0.8]])
    Ks = scale_intrinsics(K, (120, 160), (60, 80))
    Kt = scale_intrinsics(torch.tensor(K)[None], (120, 160), (60, 80))
    assert isinstance(Ks, np.ndarray) and isinstance(Kt, torch.Tensor) and Kt.shape == (1, 3, 3)
    np.testing.assert_allclose(Kt[0].numpy(), Ks)
    w2c = invert_pose(T)
    uv_np, z_np = project_points(pts, Ks, w2c)
    uv_t, z_t = project_points(torch.tensor(pts)[None], Kt, torch.tensor(w2c)[None])
    np.testing.assert_allclose(uv_t[0].numpy(), uv_np, rtol=1e-12)
    np.testing.assert_allclose(z_t[0].numpy(), z_np, rtol=1e-12)
    np.testing.assert_allclose(transform_points(torch.tensor(w2c)[None], torch.tensor(pts)[None])[0].numpy(),
                               transform_points(w2c, pts), rtol=1e-12)


def test_scene_bounds_sample_stays_bounded_on_a_long_capture_and_still_spans_it():
    # a plane at 2 m seen by 400 cameras walking 4 m along x, each seeing 1.6 m either side: x is
    # the sum of a uniform walk (width 4) and a uniform view (width 3.2), a trapezoid whose 0.5 %
    # quantile is -1.6 + sqrt(0.005 * 2 * 3.2 * 4), with or without the cap
    from geometry.tsdf import depth_point_sample

    depth = render_depth(plane_mesh(2.0, half=8.0), K, np.eye(4), (120, 160))
    poses = [np.eye(4) for _ in range(400)]
    for i, pose in enumerate(poses):
        pose[0, 3] = 4.0 * i / 399
    capped = depth_point_sample(((depth, K, p) for p in poses), 5.0, max_points=50_000)
    whole = depth_point_sample(((depth, K, p) for p in poses), 5.0, max_points=10**9)
    assert 25_000 < len(capped) <= 50_000 and len(whole) == 400 * 5000
    half = 2.0 * 80 / 100  # depth x half width / focal
    ramp = np.sqrt(0.005 * 2 * 2 * half * 4.0)
    for pts in (capped, whole):
        lo, hi = np.quantile(pts, 0.005, axis=0), np.quantile(pts, 0.995, axis=0)
        assert lo[0] == pytest.approx(-half + ramp, abs=0.03) and hi[0] == pytest.approx(4.0 + half - ramp, abs=0.03)
        assert np.allclose(pts[:, 2], 2.0, atol=1e-6)
    # every camera still counts the same: the sample's mean x is the walk's middle
    assert capped[:, 0].mean() == pytest.approx(2.0, abs=0.02)
