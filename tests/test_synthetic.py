"""The built-in synthetic benchmark: rooms, camera paths, GT mesh, ScanNet layout, splits."""
import numpy as np
import pytest

from bench.synthetic import make_scene, scene_recipe
from bench.synthetic.config import SPLITS, SyntheticConfig, scene_seed
from bench.synthetic.layout import inside_plan, make_room, shell_parts
from geometry.frame_selection import rotation_angle, select_key_frames
from geometry.camera import scale_intrinsics
from geometry.render import MeshRenderer, distance_to_mesh

SMALL = SyntheticConfig(frames=30, color_hw=(48, 64), depth_hw=(48, 64), gt_ray_hw=(240, 320))


def test_same_seed_gives_identical_scenes_and_another_seed_does_not():
    a = make_scene(seed=3, n_frames=4, hw=(48, 64))
    b = make_scene(seed=3, n_frames=4, hw=(48, 64))
    c = make_scene(seed=4, n_frames=4, hw=(48, 64))
    np.testing.assert_array_equal(a.poses, b.poses)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.color, fb.color)
        np.testing.assert_array_equal(fa.depth, fb.depth)
    assert not np.allclose(a.poses, c.poses)


@pytest.mark.parametrize("kind", ["room", "lshape", "corridor", "openplan"])  # openplan 11: a U with a partition
def test_cameras_stay_inside_the_room_and_every_ray_hits_a_wall_from_inside(kind):
    r = scene_recipe(11, SMALL, kind)
    room = r.room
    assert room.plan.kind == kind
    eyes = r.poses[:, :3, 3]
    assert inside_plan(room.plan, eyes[:, :2]).all()
    assert np.all((eyes[:, 2] > 1.0) & (eyes[:, 2] < room.plan.height - 0.3))
    to_wall, to_furniture = room.clearance()
    ij = room.cell_of(eyes[:, :2])
    assert to_wall[ij[:, 0], ij[:, 1]].min() >= 0.3  # never at or through a wall
    assert to_furniture[ij[:, 0], ij[:, 1]].min() >= 0.3  # never inside furniture
    renderer = MeshRenderer(room.mesh)
    for T in r.poses[::5]:
        hit = renderer.cast(r.K_color, T, r.color_hw)
        assert (hit["primitive_ids"] >= 0).mean() > 0.999  # depth > 0 almost everywhere
        ok = hit["primitive_ids"] >= 0
        # rays meet the front of every face: shell normals point into the room, furniture out
        v, u = np.nonzero(ok)
        rays = np.stack([(u - r.K_color[0, 2]) / r.K_color[0, 0], (v - r.K_color[1, 2]) / r.K_color[1, 1], np.ones(len(u))], -1)
        facing = np.einsum("ij,ij->i", rays @ T[:3, :3].T, room.mesh.face_normals[hit["primitive_ids"][ok]])
        assert (facing < 0).mean() > 0.999
        points = T[:3, 3] + (rays * hit["t_hit"][ok][:, None]) @ T[:3, :3].T
        assert inside_plan(room.plan, points[:, :2] * 0.999 + 0.001 * T[:2, 3]).all()
        assert points[:, 2].min() > -1e-3 and points[:, 2].max() < room.plan.height + 1e-3


def test_lshape_shell_is_exactly_the_rooms_walls_floor_and_ceiling():
    room = make_room(5, "lshape")
    plan = room.plan
    poly = plan.polygon
    assert len(poly) == 6
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1))  # shoelace: > 0 when counter-clockwise
    perimeter = np.linalg.norm(poly - np.roll(poly, -1, axis=0), axis=1).sum()
    parts = shell_parts(plan)
    import trimesh

    def part_area(kind):
        return sum(trimesh.Trimesh(v, f, process=False).area for k, v, f in parts if k == kind)

    assert part_area("floor") == pytest.approx(area)
    assert part_area("ceiling") == pytest.approx(area)
    assert part_area("wall") == pytest.approx(perimeter * plan.height)
    # no wall stands inside the room: every wall quad lies on the outline
    for k, v, f in parts:
        if k == "wall":
            mid = v.mean(axis=0)
            normal = trimesh.Trimesh(v, f, process=False).face_normals[0]
            assert inside_plan(plan, mid[:2] + 0.05 * normal[:2])  # in front: the room
            assert not inside_plan(plan, mid[:2] - 0.05 * normal[:2])  # behind: outside


def test_key_frames_are_selected_at_scannet_spacing():
    # analytic: a straight walk in 1 cm steps keys every 10 cm; a pure turn of 1 degree
    # per step keys every 15 degrees
    walk = np.tile(np.eye(4), (101, 1, 1))
    walk[:, 0, 3] = np.arange(101) * 0.01
    assert select_key_frames(walk, 0.1, 15.0) == list(range(0, 101, 10))
    turn = np.tile(np.eye(4), (61, 1, 1))
    for i, a in enumerate(np.deg2rad(np.arange(61))):
        turn[i, :3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    assert select_key_frames(turn, 0.1, 15.0) == [0, 15, 30, 45, 60]
    # the generated paths obey it: each key frame moved 0.1 m or turned 15 degrees, not much more
    r = scene_recipe(2, SMALL)
    P = r.poses
    step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    turn_deg = np.rad2deg(rotation_angle(P[:-1, :3, :3], P[1:, :3, :3]))
    assert np.all((step >= 0.1 - 1e-9) | (turn_deg >= 15 - 1e-6))
    assert step.max() < 0.1 + 0.015 and turn_deg.max() < 15 + 3


def test_camera_paths_look_around_tilt_and_roll_like_a_hand_held_scan():
    P = scene_recipe(7, SMALL, "room").poses
    fwd, right = P[:, :3, 2], P[:, :3, 0]
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    pitch = np.arcsin(fwd[:, 2])
    roll = np.arcsin(right[:, 2])
    assert np.ptp(np.rad2deg(yaw)) > 45
    assert np.ptp(np.rad2deg(pitch)) > 5 and np.rad2deg(pitch).mean() < 0  # looks down, as ScanNet
    assert 0 < np.abs(np.rad2deg(roll)).max() < 10
    # a rotation matrix in OpenCV axes (x right, y down, z forward), with y pointing down
    np.testing.assert_allclose(np.einsum("nij,nik->njk", P[:, :3, :3], P[:, :3, :3]), np.tile(np.eye(3), (len(P), 1, 1)), atol=1e-9)
    assert np.all(P[:, 2, 1] < 0)  # image rows go down in the world (z up)


def test_gt_mesh_is_fine_and_holds_only_what_the_cameras_saw():
    cfg = SyntheticConfig(frames=20, color_hw=(60, 80), depth_hw=(60, 80), gt_ray_hw=(240, 320))
    r = scene_recipe(0, cfg, "room")
    mesh = r.gt_mesh()
    assert mesh.edges_unique_length.max() <= cfg.gt_max_edge_m + 1e-9
    centres, normals = np.asarray(mesh.triangles_center), np.asarray(mesh.face_normals)
    eye_top = r.poses[:, 2, 3].max()
    tall = [p for p in r.room.pieces if p.top > eye_top + 0.2]
    against_wall = [p for p in r.room.pieces if p.kind in ("shelf", "cabinet", "bed")]
    assert tall and against_wall, "seed 0 should hold a shelf taller than the cameras"
    for piece in r.room.pieces:
        R = piece.transform()[:3, :3]
        c = (centres - np.r_[piece.xy, 0]) @ R  # world -> piece frame (x along the wall, y out of it)
        n = normals @ R
        lo = np.min([b[0] for b in piece.boxes], axis=0)
        hi = np.max([b[1] for b in piece.boxes], axis=0)
        within = np.all((c > lo - 0.005) & (c < hi + 0.005), axis=1)
        deep = np.all((c[:, :2] > lo[:2] + cfg.gt_max_edge_m) & (c[:, :2] < hi[:2] - cfg.gt_max_edge_m), axis=1)
        if piece.kind != "table":  # nobody sees the floor under a solid piece, nor its bottom
            assert not np.any(deep & (np.abs(c[:, 2]) < 0.005)), piece.kind
        if piece in tall:  # the top of a shelf taller than every camera is unseen
            assert not np.any(within & (n[:, 2] > 0.99) & (np.abs(c[:, 2] - piece.top) < 0.005))
        if piece in against_wall:  # the back of a piece against a wall is unseen
            assert not np.any(within & (n[:, 1] < -0.99) & (np.abs(c[:, 1] - lo[1]) < 0.005)), piece.kind
    # the same faces exist in the full fine mesh, so their absence is the culling's doing
    fine = r.fine_mesh()[0]
    assert np.sum(np.abs(fine.triangles_center[:, 2] - tall[0].top) < 0.005) > 0
    # every GT vertex is near a surface a camera saw within 3 m, and what they saw is in the GT
    seen = []
    renderer = MeshRenderer(r.room.mesh)
    for T in r.poses[::4]:
        d = renderer.depth(r.K_color, T, r.color_hw)
        v, u = np.nonzero((d > 0) & (d <= cfg.gt_depth_max))
        z = d[v, u]
        pc = np.stack([(u - r.K_color[0, 2]) / r.K_color[0, 0] * z, (v - r.K_color[1, 2]) / r.K_color[1, 1] * z, z], -1)
        seen.append(pc @ T[:3, :3].T + T[:3, 3])
    seen = np.concatenate(seen)
    assert np.percentile(distance_to_mesh(mesh, seen), 99.5) < 1e-3
    full_area = r.fine_mesh()[0].area
    assert mesh.area < 0.8 * full_area  # hidden and far surfaces are gone


def test_split_seeds_never_repeat_across_splits_or_base_seeds():
    cfg = SyntheticConfig()
    seen = {}
    for base in (0, 1):
        for split in SPLITS:
            for i in range(max(cfg.scenes(split), 1000)):
                s = scene_seed(base, split, i)
                assert s not in seen, (base, split, i, seen.get(s))
                seen[s] = (base, split, i)
    with pytest.raises(ValueError, match="unknown synthetic split"):
        scene_seed(0, "holdout", 0)


def test_intrinsics_scale_with_resolution():
    r = scene_recipe(1, SyntheticConfig(frames=2, color_hw=(96, 128), depth_hw=(48, 64)))
    np.testing.assert_allclose(r.K_depth, scale_intrinsics(r.K_color, (96, 128), (48, 64)))
    # a ray through the image centre is the same in both cameras
    np.testing.assert_allclose(r.K_color[:2, 2], [63.5, 47.5])
    np.testing.assert_allclose(r.K_depth[:2, 2], [31.5, 23.5])
    assert r.K_color[0, 0] == pytest.approx(64 / np.tan(np.deg2rad(58.0) / 2))


def test_a_bad_config_is_refused_with_the_field_named():
    with pytest.raises(ValueError, match="frames must be >= 1"):
        SyntheticConfig(frames=0)
    with pytest.raises(ValueError, match="kinds must be some of"):
        SyntheticConfig(kinds=("castle",))
    with pytest.raises(ValueError, match="color_hw"):
        SyntheticConfig(color_hw=(4, 640))
