"""The world's up direction from camera poses, and the volumetric methods run in a z-up
world whatever the dataset's world frame (geometry.upright)."""
import numpy as np
import pytest

from geometry.camera import look_at
from geometry.upright import estimate_up, rotation_to_z_up, upright_scene


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T = np.eye(4)
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def _level_cameras(yaws_deg, pitch_deg: float, roll_deg=None) -> np.ndarray:
    """Cameras in a z-up world at 1.5 m, turned by `yaws_deg`, all pitched by `pitch_deg`
    (negative: looking down), rolled by `roll_deg` (per camera) about their view axis."""
    out = []
    for k, yaw in enumerate(yaws_deg):
        d = np.array([np.cos(np.radians(yaw)) * np.cos(np.radians(pitch_deg)),
                      np.sin(np.radians(yaw)) * np.cos(np.radians(pitch_deg)), np.sin(np.radians(pitch_deg))])
        eye = np.array([0.1 * k, 0.0, 1.5])
        T = look_at(eye, eye + d)
        if roll_deg is not None:
            T = T @ _rot("z", roll_deg[k])
        out.append(T)
    return np.stack(out)


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_up_is_found_from_level_cameras_that_look_down_in_a_world_turned_like_7scenes():
    # pitched 30 degrees down (the cameras' mean image-up is 30 degrees off vertical) in a
    # world turned 90 degrees about x then 20 about y (gravity along about +y, as 7-Scenes')
    poses = _level_cameras(np.linspace(0, 120, 25), pitch_deg=-30.0)
    W = _rot("y", 20) @ _rot("x", 90)
    up = estimate_up(W[None] @ poses)
    assert _angle(up, W[:3, 2]) < 0.01
    image_up = -(W[None] @ poses)[:, :3, 1].mean(0)
    assert _angle(image_up, W[:3, 2]) > 25  # the naive estimate would be this far off


def test_up_survives_a_few_degrees_of_hand_held_roll():
    rng = np.random.default_rng(0)
    poses = _level_cameras(np.linspace(0, 90, 40), pitch_deg=-15.0, roll_deg=rng.normal(0, 3.0, 40))
    assert _angle(estimate_up(poses), np.array([0.0, 0.0, 1.0])) < 3.0


def test_cameras_that_never_turn_give_their_image_up_orthogonal_to_their_x_axis():
    # one heading, pitch from -20 to 0 degrees: x is the same in every frame, up is ambiguous
    # about it; the answer is the mean image-up, which lies 10 degrees from vertical
    poses = np.concatenate([_level_cameras([0.0], pitch_deg=p) for p in np.linspace(-20, 0, 9)])
    up = estimate_up(poses)
    assert abs(up @ poses[0, :3, 0]) < 1e-9
    assert _angle(up, np.array([0.0, 0.0, 1.0])) == pytest.approx(10.0, abs=0.2)


def test_rotation_to_z_up_is_the_smallest_turn_and_leaves_a_z_up_world_alone():
    assert np.allclose(rotation_to_z_up([0, 0, 2.0]), np.eye(4))
    assert np.allclose(rotation_to_z_up([0, 0, -1.0])[:3, :3] @ [0, 0, -1.0], [0, 0, 1])
    T = rotation_to_z_up([0, -1.0, 0])  # 7-Scenes-like: up along -y
    assert np.allclose(T[:3, :3] @ [0, -1.0, 0], [0, 0, 1]) and np.allclose(T, _rot("x", -90))
    u = np.array([0.3, -0.8, 0.2])
    R = rotation_to_z_up(u)[:3, :3]
    assert np.allclose(R @ (u / np.linalg.norm(u)), [0, 0, 1]) and np.allclose(R @ np.cross(u, [0, 0, 1]), np.cross(u, [0, 0, 1]))


def test_a_scene_turned_upright_has_level_cameras_its_frames_and_gt_mesh_moved_with_it():
    from bench.synthetic import make_scene

    scene = make_scene(seed=1, n_frames=6, hw=(48, 64))
    assert upright_scene(scene)[0] is scene  # synthetic rooms declare z up
    W = _rot("y", 35) @ _rot("x", -90)
    turned = scene.transformed(W)
    turned.meta.pop("world_up")
    upright, T = upright_scene(turned)
    assert np.abs(upright.poses[:, 2, 0]).max() < 0.02  # every camera's x axis horizontal
    assert np.allclose(upright.frame(3).cam_to_world, upright.poses[3])
    z0, z1 = scene.mesh().bounds[:, 2]
    lo, hi = upright.mesh().bounds[:, 2]
    assert abs((hi - lo) - (z1 - z0)) < 0.05  # floor to ceiling: the room's height again
    back = np.linalg.inv(T @ W)  # what remains is a turn about z
    assert abs(back[2, 2] - 1) < 1e-3


def test_volumefusion_meshes_a_room_the_same_when_its_world_is_turned_90_degrees():
    from scipy.spatial import cKDTree

    from bench.synthetic import make_scene
    from methods.base import load_method

    scene = make_scene(seed=3, n_frames=6, hw=(96, 128))
    method = load_method("volumefusion", precision="fp32")  # the shipped checkpoint, trained z-up
    W = _rot("x", 90)  # gravity along +y, as 7-Scenes' first camera has it
    turned = scene.transformed(W)
    turned.meta.pop("world_up")
    ref = method.reconstruct(scene).mesh
    rec = method.reconstruct(turned)
    assert rec.info["upright_turn_deg"] == pytest.approx(90.0, abs=1.0) and rec.tsdf is None
    back = rec.mesh.copy().apply_transform(np.linalg.inv(W))  # returned in the turned world
    d = cKDTree(ref.vertices).query(back.vertices)[0]
    assert len(ref.vertices) > 1000 and np.median(d) < 0.03 and np.percentile(d, 90) < 0.08


def test_stage2_training_crops_of_a_turned_world_are_cut_from_the_upright_room():
    from bench.synthetic import make_scene
    from bench.training.volume_data import VolumeDataset
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml",
                      ["stage1.image_height=32", "stage1.image_width=48", "stage2.train_volume=[16,16,16]"])
    scene = make_scene(seed=2, n_frames=6, hw=(48, 64))
    turned = scene.transformed(_rot("x", 90))
    turned.meta.pop("world_up")
    ds = VolumeDataset([turned, turned], cfg, samples_per_scene=1)
    assert ds.scenes[0] is ds.scenes[1] and np.abs(ds.scenes[0].poses[:, 2, 0]).max() < 0.02
    sample = ds[0]
    np.testing.assert_allclose(sample["cam_to_world"][:, 0].numpy(), ds.scenes[0].poses[sample["refs"].numpy()])
    # the GT's floor-to-ceiling extent lies along z again (the room is 2.4-3 m high, wider than that)
    surface = ds.gt[0].origin + ds.surface[0] * ds.gt[0].voxel_size
    z0, z1 = scene.mesh().bounds[:, 2]
    assert np.ptp(surface[:, 2]) <= (z1 - z0) + 2 * cfg.stage2.voxel_size


def test_a_claim_within_30_degrees_stands_and_one_beyond_gives_way_to_the_cameras_snapped_to_an_axis():
    from geometry.upright import checked_up, snap_to_axis

    # cameras level, looking around a y-up world: each camera's x axis horizontal (in x-z)
    yaws = np.radians([0, 40, 80, 120, 160])
    poses = np.tile(np.eye(4), (len(yaws), 1, 1))
    for T, a in zip(poses, yaws):
        forward = np.array([np.sin(a), 0.0, np.cos(a)])
        down = np.array([0.0, -1.0, 0.0])
        T[:3, :3] = np.stack([np.cross(down, forward), down, forward], axis=1)
    up, angle = checked_up([0, 0, 1], poses)
    assert angle == pytest.approx(90.0) and np.allclose(up, [0, 1, 0])
    off = lambda deg: np.array([0.0, np.cos(np.radians(deg)), np.sin(np.radians(deg))])  # noqa: E731 - deg off y
    up, angle = checked_up(off(32), poses)  # beyond 30: overruled
    assert angle == pytest.approx(32.0) and np.allclose(up, [0, 1, 0])
    up, angle = checked_up(off(20), poses)  # within 30: the claim stands, as claimed
    assert angle == pytest.approx(20.0) and np.allclose(up, off(20))
    assert checked_up(None, poses) == (None, None)
    assert np.allclose(snap_to_axis(off(5)), [0, 1, 0]) and np.allclose(snap_to_axis(-off(5)), [0, -1, 0])
    assert np.allclose(snap_to_axis(off(20)), off(20))


def test_cameras_that_never_turn_cannot_overrule_a_claim():
    from geometry.upright import checked_up

    # one camera pitched 45 deg down at a z-up world: its image-up is 45 deg from z
    T = np.eye(4)
    forward, right = np.array([0.0, np.cos(np.pi / 4), -np.sin(np.pi / 4)]), np.array([1.0, 0, 0])
    T[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=1)
    up, angle = checked_up([0, 0, 1], T[None])
    assert angle is None and np.allclose(up, [0, 0, 1])
