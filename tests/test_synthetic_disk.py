"""The synthetic benchmark on disk: ScanNet's exported layout, atomic scenes, splits, cache."""
import dataclasses

import numpy as np
import pytest
import trimesh
from PIL import Image

import bench.synthetic.writer as writer
from bench.synthetic import ensure_split, generate_split, scene_recipe, write_scene
from bench.synthetic.scene import SceneRecipe
from bench.synthetic.config import SyntheticConfig, load_synthetic_config, scene_seed
from geometry.camera import scale_intrinsics

TINY = SyntheticConfig(
    train_scenes=1, val_scenes=1, test_scenes=2, frames=3, color_hw=(48, 64), depth_hw=(24, 32), gt_ray_hw=(48, 64)
)


def read_matrix(path):
    return np.loadtxt(path).reshape(4, 4)


def test_a_scene_is_written_in_scannet_exported_layout(tmp_path):
    d = write_scene(tmp_path / "scans", "synth_test_0000", 5, TINY, "lshape")
    recipe = scene_recipe(5, TINY, "lshape")
    frames = list(recipe.frames())
    assert sorted(p.name for p in (d / "color").iterdir()) == ["0.jpg", "1.jpg", "2.jpg"]
    for i, color, depth in frames:
        jpg = Image.open(d / "color" / f"{i}.jpg")
        assert jpg.mode == "RGB" and jpg.size == (64, 48)
        assert np.abs(np.asarray(jpg, np.float32) - color).mean() < 8  # JPEG, not another image
        png = Image.open(d / "depth" / f"{i}.png")
        mm = np.asarray(png)
        assert mm.dtype == np.uint16 and mm.shape == (24, 32)
        assert (mm > 0).mean() > 0.99
        np.testing.assert_allclose(mm / 1000.0, depth, atol=0.0005 + 1e-6)
        np.testing.assert_allclose(read_matrix(d / "pose" / f"{i}.txt"), recipe.poses[i], atol=1e-8)
    Kc = read_matrix(d / "intrinsic" / "intrinsic_color.txt")
    Kd = read_matrix(d / "intrinsic" / "intrinsic_depth.txt")
    np.testing.assert_allclose(Kc[:3, :3], recipe.K_color, atol=1e-8)
    np.testing.assert_allclose(Kd[:3, :3], scale_intrinsics(Kc[:3, :3], (48, 64), (24, 32)), atol=1e-8)
    np.testing.assert_array_equal(Kd[3], [0, 0, 0, 1])
    meta = dict(line.split(" = ", 1) for line in (d / "synth_test_0000.txt").read_text().splitlines())
    assert (meta["colorHeight"], meta["colorWidth"], meta["depthHeight"], meta["depthWidth"]) == ("48", "64", "24", "32")
    assert float(meta["fx_depth"]) == pytest.approx(Kd[0, 0], abs=1e-5)
    assert float(meta["mx_color"]) == pytest.approx(Kc[0, 2], abs=1e-5)
    assert meta["numColorFrames"] == meta["numDepthFrames"] == "3"
    mesh = trimesh.load(d / "synth_test_0000_vh_clean_2.ply", process=False)
    assert len(mesh.faces) > 1000 and mesh.edges_unique_length.max() <= TINY.gt_max_edge_m + 1e-6


def test_a_crash_mid_scene_leaves_no_scene_folder(tmp_path, monkeypatch):
    def boom(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(SceneRecipe, "gt_mesh", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_scene(tmp_path / "scans", "synth_test_0000", 0, TINY)
    assert list((tmp_path / "scans").iterdir()) == []  # neither the scene nor its temp folder


def test_split_file_lists_the_scenes_and_the_scannet_reader_reads_them(tmp_path):
    from bench.datasets import open_dataset

    root = generate_split(tmp_path, "test", TINY, progress=False)
    assert (root / "splits" / "test.txt").read_text().split() == ["synth_test_0000", "synth_test_0001"]
    meta = (root / "scans" / "synth_test_0001" / "synth_test_0001.txt").read_text()
    assert f"syntheticSeed = {scene_seed(0, 'test', 1)}" in meta
    scenes = list(open_dataset("synthetic", root=root, split="test"))
    assert [s.name for s in scenes] == ["synth_test_0000", "synth_test_0001"]
    frame = scenes[0].frame(2)
    assert frame.depth.shape == (24, 32) and frame.color.shape == (48, 64, 3)
    recipe = scene_recipe(scene_seed(0, "test", 0), TINY, TINY.kinds[0])
    np.testing.assert_allclose(frame.cam_to_world, recipe.poses[2], atol=1e-8)


def test_ensure_split_generates_on_first_use_then_reuses_and_regenerates_on_a_new_version(tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "load_synthetic_config", lambda quick=False: dataclasses.replace(TINY, test_scenes=1))
    calls = []
    real = writer.write_scene
    monkeypatch.setattr(writer, "write_scene", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    root = ensure_split("test", data_dir=tmp_path, quick=True, progress=False)
    assert root == tmp_path / "synthetic-quick" and calls == ["synth_test_0000"]
    assert ensure_split("test", data_dir=tmp_path, quick=True, progress=False) == root
    assert calls == ["synth_test_0000"]  # reused, not rendered again
    (root / "VERSION").write_text('{"generator": "0"}\n')  # data of an older generator
    ensure_split("test", data_dir=tmp_path, quick=True, progress=False)
    assert calls == ["synth_test_0000", "synth_test_0000"]
    assert (root / "VERSION").read_text() == writer.version_text(dataclasses.replace(TINY, test_scenes=1))
    # the full benchmark lives in its own folder, never mixed with the quick one
    assert not (tmp_path / "synthetic").exists()


def test_writing_into_a_folder_of_another_config_is_refused(tmp_path):
    generate_split(tmp_path, "val", TINY, progress=False)
    with pytest.raises(ValueError, match="another generator version or config"):
        generate_split(tmp_path, "val", dataclasses.replace(TINY, frames=4), progress=False)


def test_shipped_configs_load_and_quick_is_smaller():
    full, quick = load_synthetic_config(), load_synthetic_config(quick=True)
    assert full == SyntheticConfig()  # no YAML: the full benchmark is the dataclass defaults
    assert quick.test_scenes < full.test_scenes and quick.frames < full.frames


def test_synth_command_writes_a_split(tmp_path):
    from bench.cli import main

    out = tmp_path / "bench"
    rc = main(["synth", "--out", str(out), "--scenes", "1", "--frames", "2", "--split", "val", "--seed", "3",
               "--set", "color_hw=[48,64]", "depth_hw=[24,32]", "gt_ray_hw=[48,64]"])
    assert rc == 0
    assert (out / "splits" / "val.txt").read_text().split() == ["synth_val_0000"]
    assert len(list((out / "scans" / "synth_val_0000" / "pose").iterdir())) == 2
    assert f"syntheticSeed = {scene_seed(3, 'val', 0)}" in (out / "scans" / "synth_val_0000" / "synth_val_0000.txt").read_text()


def test_scenes_rendered_in_parallel_processes_equal_the_serial_ones(tmp_path):
    serial = generate_split(tmp_path / "serial", "test", TINY, progress=False, workers=1)
    parallel = generate_split(tmp_path / "parallel", "test", TINY, progress=False, workers=2)
    for name in ("synth_test_0000", "synth_test_0001"):
        for rel in ("depth/2.png", "pose/1.txt", "color/0.jpg", f"{name}_vh_clean_2.ply", f"{name}.txt"):
            assert (serial / "scans" / name / rel).read_bytes() == (parallel / "scans" / name / rel).read_bytes(), rel


def test_the_next_generation_removes_the_temp_folders_a_killed_one_left(tmp_path):
    import os
    import subprocess
    import sys
    import time

    from bench.synthetic.config import SyntheticConfig
    from bench.synthetic.writer import _HOST, write_scene

    scans = tmp_path / "scans"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    killed = scans / f".synth_test_0001.{_HOST}-{dead.pid}.k1ll3d.tmp"  # its writer is gone
    old = scans / ".synth_test_0002.abc123.tmp"  # an older generation's, untouched for two hours
    live = scans / f".synth_test_0003.{_HOST}-{os.getpid()}.l1ve.tmp"  # a writer still at work
    fresh_foreign = scans / ".synth_test_0004.other-host-1.f0r.tmp"  # another host's, just written
    for d in (killed, old, live, fresh_foreign):
        (d / "depth").mkdir(parents=True)
        (d / "depth" / "0.png").write_bytes(b"half")
    two_hours_ago = time.time() - 7200
    for p in (old / "depth" / "0.png", old / "depth", old):
        os.utime(p, (two_hours_ago, two_hours_ago))
    cfg = SyntheticConfig(test_scenes=1, frames=4, color_hw=(48, 64), depth_hw=(48, 64), gt_ray_hw=(48, 64))
    write_scene(scans, "synth_test_0000", 0, cfg)
    assert (scans / "synth_test_0000").is_dir()
    assert not killed.exists() and not old.exists()
    assert live.exists() and fresh_foreign.exists()
    assert sorted(p.name for p in scans.glob(".*.tmp")) == sorted([live.name, fresh_foreign.name])


def _scannet_sizes(**extra):
    sets = {"frames": 3, "color_hw": "[60,80]", "depth_hw": "[30,40]", "gt_ray_hw": "[30,40]", **extra}
    return load_synthetic_config(path="synthetic/scannet-sizes.yaml", overrides=[f"{k}={v}" for k, v in sets.items()])


def test_scannet_sizes_profile_holds_scannets_real_sizes_and_file_quirks():
    cfg = load_synthetic_config(path="synthetic/scannet-sizes.yaml")
    assert cfg.color_hw == (968, 1296) and cfg.depth_hw == (480, 640)  # ScanNet's SensReader export
    assert cfg.pose_decimals == 6 and cfg.depth_noise > 0 and cfg.depth_holes > 0


def test_scannet_sizes_profile_writes_6_decimal_poses_and_noisy_depth_with_holes_at_the_sizes_asked(tmp_path):
    cfg = _scannet_sizes()
    d = write_scene(tmp_path / "a", "synth_test_0000", 7, cfg, "room")
    recipe = scene_recipe(7, cfg, "room")
    for i in range(3):
        rows = (d / "pose" / f"{i}.txt").read_text().split("\n")
        numbers = " ".join(rows).split()
        assert len(numbers) == 16 and all(len(x.split(".")[1]) == 6 for x in numbers)  # `%f`
        np.testing.assert_allclose(read_matrix(d / "pose" / f"{i}.txt"), recipe.poses[i], atol=5e-7)
        assert Image.open(d / "color" / f"{i}.jpg").size == (80, 60)
        mm = np.asarray(Image.open(d / "depth" / f"{i}.png"))
        assert mm.shape == (30, 40)
        assert 0.01 < (mm == 0).mean() < 0.5  # holes, as a Kinect gives
    # noise: the depth differs from the exact rendering, by about the Kinect's few mm
    exact = dataclasses.replace(cfg, depth_noise=0.0, depth_holes=0.0)
    _, _, clean = next(iter(scene_recipe(7, exact, "room").frames()))
    mm = np.asarray(Image.open(d / "depth" / "0.png")) / 1000.0
    both = (mm > 0) & (clean > 0)
    err = np.abs(mm[both] - clean[both])
    assert 0.0005 < np.median(err) < 0.02
    # seeded: the same scene again is the same bytes
    d2 = write_scene(tmp_path / "b", "synth_test_0000", 7, cfg, "room")
    for sub in ("depth/0.png", "depth/2.png", "pose/1.txt"):
        assert (d / sub).read_bytes() == (d2 / sub).read_bytes()


def test_new_generator_fields_at_their_defaults_keep_the_version_of_existing_data():
    text = writer.version_text(SyntheticConfig())
    assert "pose_decimals" not in text and "depth_noise" not in text and "depth_holes" not in text
    assert "pose_decimals" in writer.version_text(SyntheticConfig(pose_decimals=6))
