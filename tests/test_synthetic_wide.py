"""Wider synthetic training data (issue 22.4): per-scene key-frame spacing, open-plan rooms,
low-texture materials, camera profiles, a time-of-flight depth model; the defaults leave
every scene and the VERSION of existing data as they were."""
import dataclasses

import numpy as np
import pytest
from PIL import Image

import bench.synthetic.writer as writer
from bench.synthetic import generate_split, scene_recipe, write_scene
from bench.synthetic.config import LATER_FIELDS, CameraProfile, SyntheticConfig, load_synthetic_config, scene_seed
from bench.synthetic.layout import inside_plan, make_room, shell_parts
from bench.synthetic.scene import scene_draws
from bench.synthetic.sensor import ToFModel, tof_depth
from geometry.frame_selection import consecutive_baselines, path_stats, rotation_angle
from geometry.render import MeshRenderer

TINY = SyntheticConfig(frames=3, color_hw=(48, 64), depth_hw=(24, 32), gt_ray_hw=(48, 64))


def hfov_deg(K, width):
    return np.rad2deg(2 * np.arctan(width / 2 / K[0, 0]))


def test_key_frame_spacing_is_drawn_per_scene_inside_its_range():
    cfg = dataclasses.replace(TINY, frames=12, key_translation_range_m=(0.05, 0.4), key_rotation_range_deg=(7.5, 30.0))
    largest = []
    for seed in range(4):
        r = scene_recipe(seed, cfg, "room")
        t, deg = r.draws["key_translation_m"], r.draws["key_rotation_deg"]
        assert 0.05 <= t <= 0.4 and 7.5 <= deg <= 30.0
        step = consecutive_baselines(r.poses)
        turn = np.rad2deg(rotation_angle(r.poses[:-1, :3, :3], r.poses[1:, :3, :3]))
        # each key frame moved the scene's own t or turned its own deg, and not much more (1 cm dense path)
        assert np.all((step >= t - 1e-9) | (turn >= deg - 1e-6))
        assert t - 1e-9 <= step.max() < t + 0.015 and turn.max() < deg + 3
        assert path_stats(r.poses)["median_baseline_m"] <= t + 0.015
        largest.append(step.max())
    assert np.ptp(largest) > 0.1  # the scenes of one split differ in spacing


def test_openplan_rooms_are_large_walkable_and_seen_to_beyond_5_m():
    cfg = dataclasses.replace(TINY, frames=8)
    r = scene_recipe(1, cfg, "openplan")
    plan = r.room.plan
    size = np.ptp(plan.polygon, axis=0)
    assert size.max() >= 7.0 and size.min() >= 5.0
    assert any(p.kind == "partition" for p in r.room.pieces)  # this one has a partial dividing wall
    eyes = r.poses[:, :3, 3]
    to_wall, to_furniture = r.room.clearance()
    ij = r.room.cell_of(eyes[:, :2])
    assert inside_plan(plan, eyes[:, :2]).all()
    assert min(to_wall[ij[:, 0], ij[:, 1]].min(), to_furniture[ij[:, 0], ij[:, 1]].min()) >= 0.3
    renderer = MeshRenderer(r.room.mesh)
    depth = np.stack([renderer.depth(r.K_depth, T, r.depth_hw) for T in r.poses])
    assert (depth > 0).mean() > 0.999 and depth.max() > 5.0


@pytest.mark.parametrize("seed, corners", [(1, 8), (2, 6), (0, 4)])  # a U, an L and a rectangle
def test_openplan_shell_is_exactly_its_walls_floor_and_ceiling(seed, corners):
    plan = make_room(seed, "openplan").plan
    x, y = plan.polygon[:, 0], plan.polygon[:, 1]
    assert len(plan.polygon) == corners
    area = 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1))  # shoelace: > 0 when counter-clockwise
    floor = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in plan.rects)
    assert area > 0 and floor == pytest.approx(area)
    for kind, v, f in shell_parts(plan):
        if kind == "wall":
            import trimesh

            mid, normal = v.mean(axis=0), trimesh.Trimesh(v, f, process=False).face_normals[0]
            assert inside_plan(plan, mid[:2] + 0.05 * normal[:2]) and not inside_plan(plan, mid[:2] - 0.05 * normal[:2])


def _interior_gradient(recipe) -> float:
    """Mean absolute horizontal colour gradient (8-bit levels) over pixels whose right
    neighbour lies on the same face side (a side has its own texture offset)."""
    renderer = MeshRenderer(recipe.room.mesh)
    grads = []
    for (i, color, _), T in zip(recipe.frames(), recipe.poses):
        ids = renderer.cast(recipe.K_color, T, recipe.color_hw)["primitive_ids"]
        side = np.where(ids >= 0, recipe.room.face_offset[np.maximum(ids, 0), 0], -1)
        same = (side[:, 1:] == side[:, :-1]) & (ids[:, 1:] >= 0)
        g = np.abs(np.diff(color.astype(np.float64), axis=1)).mean(axis=2)
        grads.append(g[same])
    return float(np.concatenate(grads).mean())


def test_low_texture_materials_have_far_weaker_image_gradients():
    cfg = dataclasses.replace(TINY, frames=4, color_hw=(120, 160), depth_hw=(120, 160), noise_sigma=0.0)
    textured = scene_recipe(3, cfg, "room")
    flat = scene_recipe(3, dataclasses.replace(cfg, low_texture=1.0), "room")
    np.testing.assert_array_equal(flat.poses, textured.poses)  # the same room and path, only the materials change
    np.testing.assert_array_equal(flat.room.mesh.faces, textured.room.mesh.faces)
    assert _interior_gradient(flat) < 0.2 * _interior_gradient(textured)
    some = make_room(3, "room", low_texture=0.5)
    changed = some.face_texture != textured.room.face_texture
    assert 0 < changed.mean() < 1  # about half the materials


def test_a_camera_profile_sets_each_scenes_image_sizes_and_field_of_view_and_the_reader_returns_them(tmp_path):
    from bench.datasets import open_dataset

    scannet = CameraProfile("scannet", (968, 1296), (480, 640), fx_px=1170.0, scale=0.05)  # 48 x 65, 24 x 32
    wide = CameraProfile("wide", (360, 540), (180, 270), hfov_deg=72.0, scale=0.1)  # 36 x 54, 18 x 27
    assert scannet.hfov() == pytest.approx(57.96, abs=0.01)
    cfg = dataclasses.replace(TINY, test_scenes=4, cameras=(scannet, wide))
    root = generate_split(tmp_path, "test", cfg, progress=False)
    seen = set()
    for scene in open_dataset("synthetic", root=root, split="test"):
        meta = dict(line.split(" = ", 1) for line in (root / "scans" / scene.name / f"{scene.name}.txt").read_text().splitlines())
        camera = {"scannet": scannet, "wide": wide}[meta["syntheticCamera"]]
        seen.add(camera.name)
        assert scene.color_hw == camera.render_hw("color") and scene.depth_hw == camera.render_hw("depth")
        frame = scene.frame(0)
        assert frame.color.shape[:2] == camera.render_hw("color") and frame.depth.shape == camera.render_hw("depth")
        assert hfov_deg(scene.K_color, scene.color_hw[1]) == pytest.approx(camera.hfov(), abs=0.1)
        assert hfov_deg(scene.K_depth, scene.depth_hw[1]) == pytest.approx(camera.hfov(), abs=0.1)
    assert seen == {"scannet", "wide"}  # one split, two cameras, each scene read at its own size


def test_tof_noise_grows_linearly_with_depth():
    model = ToFModel()
    rng = np.random.default_rng(0)
    for z in (2.0, 4.0):
        out = tof_depth(np.full((300, 300), z, np.float32), rng, np.ones((300, 300)), model)
        assert (out > 0).all()  # a bright plane in range: no holes
        assert np.std(out - z) == pytest.approx(model.sigma_m + model.sigma_per_m * z, rel=0.03)
        assert abs(np.mean(out - z)) < 0.001


def test_tof_drops_or_mixes_pixels_at_a_depth_step_and_reads_nothing_from_dark_or_far_surfaces():
    model = ToFModel(sigma_m=0.0, sigma_per_m=0.0)  # no noise: the step's pixels are told apart exactly
    depth = np.full((200, 200), 2.0, np.float32)
    depth[:, 100:] = 3.0
    out = tof_depth(depth, np.random.default_rng(1), None, model)
    step = out[:, 99:101]
    flying = (step > 2.0) & (step < 3.0)
    assert np.all((step == 0) | flying)  # no pixel at the step reads either side's depth
    assert (step == 0).mean() == pytest.approx(1 - model.flying, abs=0.05)  # most are filtered out: holes
    np.testing.assert_array_equal(out[:, :99], 2.0)
    np.testing.assert_array_equal(out[:, 101:], 3.0)
    plane = np.full((50, 50), 2.0, np.float32)
    # return = reflectance / z^2 against min_return 0.01 at 2 m: 0.02 / 4 is too weak, 0.5 / 4 is not
    assert (tof_depth(plane, np.random.default_rng(2), np.full((50, 50), 0.02), model) == 0).all()
    assert (tof_depth(plane, np.random.default_rng(2), np.full((50, 50), 0.5), model) > 0).all()
    assert (tof_depth(plane * 2.5, np.random.default_rng(2), None, model) == 0).all()  # 5 m: beyond max_range_m


def test_depth_models_are_drawn_per_scene_by_their_probabilities():
    cfg = dataclasses.replace(TINY, depth_models={"tof": 0.3, "exact": 0.2, "kinect": 0.5}, depth_noise=1.0, depth_holes=0.02)
    drawn = [scene_draws(seed, cfg)["depth_model"] for seed in range(600)]
    for model, p in cfg.depth_models.items():
        assert drawn.count(model) / len(drawn) == pytest.approx(p, abs=0.06)
    # the drawn model is what the frames get: a tof scene's depth is not the exact depth
    seed = drawn.index("tof")
    exact = next(scene_recipe(seed, TINY, "room").frames())[2]
    tof = next(scene_recipe(seed, cfg, "room").frames())[2]
    both = (exact > 0) & (tof > 0)
    assert 0.002 < np.median(np.abs(tof[both] - exact[both])) < 0.05
    with pytest.raises(ValueError, match="depth_models"):
        SyntheticConfig(depth_models={"lidar": 1.0})
    with pytest.raises(ValueError, match="kinect"):
        SyntheticConfig(depth_models={"kinect": 1.0})  # with depth_noise = depth_holes = 0 it would be exact


def test_bad_wider_settings_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="key_translation_range_m"):
        SyntheticConfig(key_translation_range_m=(0.4, 0.05))
    with pytest.raises(ValueError, match="low_texture"):
        SyntheticConfig(low_texture=1.5)
    with pytest.raises(ValueError, match="one of hfov_deg and fx_px"):
        CameraProfile("both", (480, 640), (480, 640), hfov_deg=58.0, fx_px=585.0)
    with pytest.raises(ValueError, match="camera names"):
        SyntheticConfig(cameras=(CameraProfile("a", (48, 64), (24, 32), 58.0),) * 2)


# the VERSION that data written before these fields holds (generator 2, the defaults)
VERSION_BEFORE = (
    '{"config": {"color_hw": [480, 640], "depth_hw": [240, 320], "exposure_spread": 0.08, "frames": 50, '
    '"gt_depth_max": 3.0, "gt_max_edge_m": 0.05, "gt_ray_hw": [480, 640], "hfov_deg": 58.0, "jpeg_quality": 92, '
    '"key_rotation_deg": 15.0, "key_translation_m": 0.1, "kinds": ["room", "lshape", "corridor"], '
    '"noise_sigma": 1.5, "seed": 0}, "generator": "2"}\n'
)


def test_the_defaults_keep_the_version_of_existing_data():
    assert writer.version_text(SyntheticConfig()) == VERSION_BEFORE
    for name in ("key_translation_range_m", "low_texture", "cameras", "depth_models", "tof"):
        assert name in LATER_FIELDS
    assert "cameras" in writer.version_text(load_synthetic_config(path="synthetic/wide.yaml"))


def test_the_new_settings_at_the_defaults_values_write_the_same_scene(tmp_path):
    # each setting on, at the value the defaults imply: every file but the metadata (which
    # records the draws) is the same bytes, so the settings draw from generators of their own
    same = dataclasses.replace(
        TINY, key_translation_range_m=(0.1, 0.1), key_rotation_range_deg=(15.0, 15.0), depth_models={"exact": 1.0},
        cameras=(CameraProfile("default", TINY.color_hw, TINY.depth_hw, hfov_deg=TINY.hfov_deg),),
    )
    a = write_scene(tmp_path / "a", "s", 9, TINY, "lshape")
    b = write_scene(tmp_path / "b", "s", 9, same, "lshape")
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files:
        if rel.name != "s.txt":
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    meta_a, meta_b = (a / "s.txt").read_text(), (b / "s.txt").read_text()
    assert meta_b.startswith(meta_a)
    assert "syntheticKeyTranslationM = 0.1\n" in meta_b and "syntheticCamera = default\n" in meta_b
    assert "syntheticDepthModel = exact\n" in meta_b


def test_the_wide_config_turns_everything_on_and_trains_from_its_own_folder(tmp_path):
    from bench.training import DataArgs
    from bench.training.data import open_scenes

    wide = load_synthetic_config(path="synthetic/wide.yaml")
    assert wide.key_translation_range_m == (0.05, 0.4) and wide.key_rotation_range_deg[1] == 30.0
    assert "openplan" in wide.kinds and wide.low_texture > 0 and set(wide.depth_models) == {"exact", "kinect", "tof"}
    assert [round(c.hfov(), 1) for c in wide.cameras] == [58.0, 57.4, 57.0, 72.0]
    # a training source that names a config file reads that config's benchmark, from its own folder
    tiny = tmp_path / "tiny-wide.yaml"
    tiny.write_text(
        "train_scenes: 1\nval_scenes: 1\ntest_scenes: 0\nframes: 2\ngt_ray_hw: [24, 32]\n"
        "kinds: [openplan]\nkey_translation_range_m: [0.05, 0.4]\n"
        "cameras: [{name: small, color_hw: [24, 32], depth_hw: [12, 16], hfov_deg: 70.0}]\n"
    )
    data = DataArgs(dataset="synthetic", data_dir=tmp_path / "data", synthetic_config=str(tiny))
    (scene,) = open_scenes(data, "val", (24, 32))
    assert scene.color_hw == (24, 32) and scene.depth_hw == (12, 16)
    assert hfov_deg(scene.K_color, 32) == pytest.approx(70.0, abs=0.1)
    root = tmp_path / "data" / "synthetic-tiny-wide"
    assert (root / "VERSION").read_text() == writer.version_text(load_synthetic_config(path=tiny))
    assert not (tmp_path / "data" / "synthetic").exists()
    assert f"syntheticSeed = {scene_seed(0, 'val', 0)}" in (root / "scans" / scene.name / f"{scene.name}.txt").read_text()


def test_synth_command_writes_a_wide_split(tmp_path):
    from bench.cli import main

    rc = main(["synth", "--config", "synthetic/wide.yaml", "--split", "val", "--out", str(tmp_path), "--scenes", "2",
               "--frames", "2", "--workers", "1", "--set", "gt_ray_hw=[24,32]",
               "cameras=[{name: a, color_hw: [24, 32], depth_hw: [12, 16], hfov_deg: 72.0}]"])
    assert rc == 0
    names = (tmp_path / "splits" / "val.txt").read_text().split()
    assert names == ["synth_val_0000", "synth_val_0001"]
    kinds = [(tmp_path / "scans" / n / f"{n}.txt").read_text().split("sceneType = ")[1].split()[0] for n in names]
    assert kinds == ["synthetic-room", "synthetic-openplan"]
    assert np.asarray(Image.open(tmp_path / "scans" / names[1] / "depth" / "1.png")).shape == (12, 16)
