"""TUM RGB-D reader: on sequences written in TUM's layout (rgb.txt, depth.txt,
groundtruth.txt, rgb/, depth/), with a depth stream that starts later than colour."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from bench.datasets import DatasetError, open_dataset
from bench.datasets.tum import associate, camera_of_sequence
from geometry.camera import backproject_depth

HW = (60, 80)
CALIB = "60 60 39.5 29.5"  # fx fy cx cy of the small test images, no distortion
T0 = 1305031102.0  # a TUM-like Unix time


def write_sequence(root: Path, name: str = "rgbd_dataset_freiburg1_test", n: int = 10, depth_delay: float = 0.2,
                   plane_z: float = 1.5, hw=HW, gt_lines: list[str] | None = None, stamp_gap: float = 0.007) -> Path:
    """Colour at 30 Hz from T0, depth at 30 Hz from T0 + depth_delay (offset by stamp_gap),
    ground truth at 100 Hz over the whole span: the camera moves along world x at 0.3 m/s
    and turns about y; every depth map sees a fronto-parallel plane plane_z metres ahead."""
    d = root / name
    (d / "rgb").mkdir(parents=True)
    (d / "depth").mkdir()
    rgb, dep = ["# color images", "# file: 'test.bag'", "# timestamp filename"], ["# depth maps"]
    for i in range(n):
        t = T0 + i / 30
        Image.fromarray(np.full((*hw, 3), (20 * i) % 256, np.uint8)).save(d / "rgb" / f"{t:.6f}.png")
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        td = t + depth_delay + stamp_gap
        Image.fromarray(np.full(hw, round(plane_z * 5000), np.uint16)).save(d / "depth" / f"{td:.6f}.png")
        dep.append(f"{td:.6f} depth/{td:.6f}.png")
    (d / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (d / "depth.txt").write_text("\n".join(dep) + "\n")
    if gt_lines is None:
        gt_lines = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
        for k in range(int((n / 30 + depth_delay + 0.1) * 100)):
            t = T0 - 0.05 + k / 100
            q = Rotation.from_euler("y", 10 * (t - T0), degrees=True).as_quat()  # 10 deg/s
            gt_lines.append(f"{t:.4f} {0.3 * (t - T0):.6f} 0 0 " + " ".join(f"{v:.6f}" for v in q))
    (d / "groundtruth.txt").write_text("\n".join(gt_lines) + "\n")
    return d


def scene_pose(t: float) -> np.ndarray:
    """write_sequence's camera at time t: along world x at 0.3 m/s, turning 10 deg/s about y."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", 10 * (t - T0), degrees=True).as_matrix()
    T[0, 3] = 0.3 * (t - T0)
    return T


def calib(tmp_path, text=CALIB) -> Path:
    p = tmp_path / "calib.txt"
    p.write_text(text + "\n")
    return p


def test_depth_starting_later_pairs_only_the_overlap_and_poses_are_interpolated(tmp_path):
    write_sequence(tmp_path / "data", n=12, depth_delay=0.2)
    scene = open_dataset("tum", tmp_path / "data", calibration=calib(tmp_path)).load_scene("rgbd_dataset_freiburg1_test")
    # depth frame j at T0 + 0.207 + j/30 pairs with colour frame j + 6 (T0 + 0.2 + j/30) only
    # where they are 7 ms apart: colour frames 0..5 have no depth within 0.02 s
    assert len(scene) == 6 and scene.meta["paired_frames"] == 6 and scene.meta["color_frames"] == 12
    first = scene.frame(0)
    t = T0 + 6 / 30
    assert first.frame_id == f"{t:.6f}"
    assert first.color[0, 0, 0] == 120  # colour frame 6
    np.testing.assert_allclose(first.cam_to_world[:3, 3], [0.3 * (t - T0), 0, 0], atol=1e-5)
    angle = Rotation.from_matrix(first.cam_to_world[:3, :3]).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(angle, [0, 10 * (t - T0), 0], atol=1e-3)  # slerped between the 100 Hz samples
    # the depth map, taken 7 ms later (the plane 1.5 m ahead of the camera then: uint16 7500 / 5000),
    # as the colour camera sees that plane: depth posed at its own time, then reprojected
    depth_pose = scene_pose(t + 0.007)
    normal, offset = depth_pose[:3, 2], depth_pose[:3, 2] @ depth_pose[:3, 3] + 1.5
    v, u = np.mgrid[0 : HW[0], 0 : HW[1]]
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(first.K_depth).T @ first.cam_to_world[:3, :3].T
    expected = (offset - normal @ first.cam_to_world[:3, 3]) / (rays @ normal)
    seen = first.depth > 0
    assert seen.mean() > 0.9 and not np.allclose(expected, 1.5, atol=1e-4)
    np.testing.assert_allclose(first.depth[seen], expected[seen], atol=1e-4)


def test_a_plane_at_known_depth_fuses_to_a_mesh_at_that_depth(tmp_path):
    from methods.gt_tsdf import GTTSDF

    write_sequence(tmp_path, n=9, depth_delay=0.0, plane_z=1.2, stamp_gap=0.0)  # colour and depth taken at once
    scene = open_dataset("tum", tmp_path, calibration=calib(tmp_path)).load_scene("rgbd_dataset_freiburg1_test")
    recon = GTTSDF().reconstruct(scene)
    v = np.asarray(recon.mesh.vertices)
    # the camera turns 10 deg/s about y: in each camera's frame the plane is 1.2 m ahead
    f = scene.frame(4)
    v_cam = (v - f.cam_to_world[:3, 3]) @ f.cam_to_world[:3, :3]
    central = np.abs(v_cam[:, 0]) < 0.2
    assert central.sum() > 20
    assert np.median(np.abs(v_cam[central, 2] - 1.2)) < 0.01
    np.testing.assert_allclose(backproject_depth(f.depth, f.K_depth)[:, 2], 1.2, atol=1e-6)


def test_calibration_is_chosen_by_the_sequence_name_and_undistorts(tmp_path):
    assert camera_of_sequence("rgbd_dataset_freiburg2_desk") == "freiburg2"
    assert camera_of_sequence("fr3_office") == "freiburg3" and camera_of_sequence("living_room") is None
    # colour and depth taken at once: the depth is the plane's as read and undistorted, not reprojected
    write_sequence(tmp_path, name="rgbd_dataset_freiburg1_desk", n=2, depth_delay=0.0, hw=(480, 640), stamp_gap=0.0)
    write_sequence(tmp_path, name="rgbd_dataset_freiburg3_desk", n=2, depth_delay=0.0, hw=(480, 640), stamp_gap=0.0)
    ds = open_dataset("tum", tmp_path)
    fr1 = ds.load_scene("rgbd_dataset_freiburg1_desk")
    np.testing.assert_allclose(fr1.K_color, [[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])
    assert fr1.meta["distortion"] == [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]
    f = fr1.frame(0)
    # fr1 has barrel distortion: the undistorted corners see past the lens' image (black /
    # no depth); the centre keeps the plane's depth exactly (nearest, no blending)
    assert f.depth[0, 0] == 0 and f.depth[240, 320] == pytest.approx(1.5)
    assert set(np.unique(f.depth)) <= {0.0, np.float32(1.5)}
    fr3 = ds.load_scene("rgbd_dataset_freiburg3_desk").frame(0)
    np.testing.assert_allclose(fr3.K_depth, [[535.4, 0, 320.1], [0, 539.2, 247.6], [0, 0, 1]])
    assert (fr3.depth == np.float32(1.5)).all()  # fr3: no distortion, images as they are


def test_an_unknown_camera_asks_for_a_calibration_file(tmp_path):
    write_sequence(tmp_path, name="living_room", n=2, depth_delay=0.0)
    with pytest.raises(DatasetError, match="cannot tell the camera of sequence living_room.*--calibration"):
        open_dataset("tum", tmp_path).load_scene("living_room")
    with pytest.raises(DatasetError, match="calib.txt has 3 numbers"):
        open_dataset("tum", tmp_path, calibration=calib(tmp_path, "60 60 39.5"))


def test_streams_that_do_not_overlap_are_one_error_naming_both(tmp_path):
    write_sequence(tmp_path, n=4, depth_delay=5.0)
    ds = open_dataset("tum", tmp_path, calibration=calib(tmp_path))
    with pytest.raises(DatasetError, match=r"no colour frame of rgb.txt \(t = .*\) has a depth frame of depth.txt "
                                           r"\(t = .*\) within 0.02 s: the streams do not overlap"):
        ds.load_scene("rgbd_dataset_freiburg1_test")


def test_ground_truth_that_misses_the_frames_is_an_error(tmp_path):
    lines = [f"{T0 + 100:.4f} 0 0 0 0 0 0 1", f"{T0 + 100.01:.4f} 0 0 0 0 0 0 1"]
    write_sequence(tmp_path, n=3, depth_delay=0.0, gt_lines=lines)
    with pytest.raises(DatasetError, match="within 0.02 s of a pose of groundtruth.txt"):
        open_dataset("tum", tmp_path, calibration=calib(tmp_path)).load_scene("rgbd_dataset_freiburg1_test")


@pytest.mark.parametrize("line, why", [
    ("0 0 0 0 0 0 0", "line 3: quaternion qx qy qz qw = 0 0 0 0 has norm 0, expected a unit quaternion"),
    ("0 0 0 0 0 0 2", "line 3: quaternion qx qy qz qw = 0 0 0 2 has norm 2"),
    ("0 0 0 0 0 1", "line 3: 7 fields, expected 'timestamp tx ty tz qx qy qz qw'"),
    ("0 0 x 0 0 0 1", "line 3: a value is not a number"),
])
def test_a_malformed_pose_line_names_the_file_and_line(tmp_path, line, why):
    lines = ["# ground truth", f"{T0:.4f} 0 0 0 0 0 0 1", f"{T0 + 0.01:.4f} {line}"]
    write_sequence(tmp_path, n=2, depth_delay=0.0, gt_lines=lines)
    with pytest.raises(DatasetError, match=f"TUMReader: rgbd_dataset_freiburg1_test/groundtruth.txt {why}"):
        open_dataset("tum", tmp_path, calibration=calib(tmp_path)).load_scene("rgbd_dataset_freiburg1_test")


def test_association_is_greedy_closest_first_within_tolerance():
    a = np.array([0.0, 0.033, 0.066, 0.1])
    b = np.array([0.01, 0.04, 0.045, 0.2])
    # 0.033 takes 0.04 (7 ms) before 0.066 could; 0.066 takes 0.045 (21 ms): too far
    assert associate(a, b) == [(0, 0), (1, 1)]
    assert associate(a, b, max_difference=0.025) == [(0, 0), (1, 1), (2, 2)]


def test_reconbench_run_on_a_tum_sequence_scores_the_oracle(tmp_path):
    import json

    from bench.cli import main

    write_sequence(tmp_path / "data", n=6, depth_delay=0.0, plane_z=1.2)
    out = tmp_path / "out"
    code = main(["run", "--dataset", "tum", "--root", str(tmp_path / "data"), "--calibration", str(calib(tmp_path)),
                 "--methods", "gt-tsdf", "--no-pictures", "--no-progress", "--out", str(out)])
    assert code == 0
    row = json.loads((out / "gt-tsdf" / "rgbd_dataset_freiburg1_test" / "metrics.json").read_text())["row"]
    assert row["dataset"] == "tum" and row["status"] == "ok" and row["fscore"] > 0.9


def test_an_8_bit_depth_image_is_an_error_naming_tums_unit(tmp_path):
    d = write_sequence(tmp_path, n=2, depth_delay=0.0)
    first = sorted((d / "depth").iterdir())[0]
    Image.fromarray(np.full(HW, 7, np.uint8)).save(first)
    scene = open_dataset("tum", tmp_path, calibration=calib(tmp_path)).load_scene("rgbd_dataset_freiburg1_test")
    with pytest.raises(DatasetError, match=f"depth/{first.name} has image mode L .*depth in units of 1/5000 m"):
        scene.frame(0)


def test_info_reports_the_path_and_what_the_key_frame_rule_keeps(tmp_path, capsys):
    from bench.cli import main

    write_sequence(tmp_path, n=30, depth_delay=0.0)  # 0.3 m/s at 30 Hz: 1 cm a frame, 29 cm in all
    assert main(["info", "--dataset", "tum", "--root", str(tmp_path), "--calibration", str(calib(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "1.0 cm, 0.3 deg" in out and "30 colour, 30 depth, 30 paired within 0.02 s" in out
    row = open_dataset("tum", tmp_path, calibration=calib(tmp_path)).describe()[0]
    assert row["path_length_m"] == pytest.approx(0.29, rel=1e-3)
    assert row["median_baseline_m"] == pytest.approx(0.01, rel=1e-3)
    assert row["key_frames"] == 3  # frames 0, 11 (0.11 m), 22


def write_fast_turn(root: Path, name: str = "rgbd_dataset_freiburg1_turn", seconds: float = 2.0,
                    depth_after_s: float = 0.015, hw=(48, 64), f: float = 40.0) -> Path:
    """A camera at the middle of a 4 x 4 x 2.6 m room (a box of 0.8 m beside it) panning
    about the vertical, +-60 deg at 0.5 Hz (3.3 rad/s at its fastest, as a hand-held TUM
    freiburg1 sequence turns), colour at 30 Hz and each depth map taken depth_after_s later,
    its depth rendered from the room at that later pose; ground truth at 100 Hz."""
    import trimesh

    from geometry.render import MeshRenderer

    room = trimesh.creation.box((4.0, 4.0, 2.6))
    room.invert()  # seen from inside
    block = trimesh.creation.box((0.8, 0.8, 0.8), transform=trimesh.transformations.translation_matrix([1.2, 0.4, -0.9]))
    renderer = MeshRenderer(trimesh.util.concatenate([room, block]))
    K = np.array([[f, 0, (hw[1] - 1) / 2], [0, f, (hw[0] - 1) / 2], [0, 0, 1]])

    def pose(t: float) -> np.ndarray:  # camera y (image down) along world -z, looking about the horizon
        yaw = np.radians(60.0) * np.sin(np.pi * (t - T0))
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix() @ np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])
        T[:3, 3] = [0.0, 0.0, 0.2]
        return T

    d = root / name
    (d / "rgb").mkdir(parents=True)
    (d / "depth").mkdir()
    rgb, dep = [], []
    for i in range(int(seconds * 30)):
        t = T0 + i / 30
        Image.fromarray(np.full((*hw, 3), 128, np.uint8)).save(d / "rgb" / f"{t:.6f}.png")
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        td = t + depth_after_s
        depth = renderer.depth(K, pose(td), hw)
        Image.fromarray(np.rint(depth * 5000).astype(np.uint16)).save(d / "depth" / f"{td:.6f}.png")
        dep.append(f"{td:.6f} depth/{td:.6f}.png")
    (d / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (d / "depth.txt").write_text("\n".join(dep) + "\n")
    gt = []
    for k in range(int(seconds * 100) + 10):
        t = T0 - 0.05 + k / 100
        T = pose(t)
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        gt.append(f"{t:.4f} " + " ".join(f"{v:.6f}" for v in T[:3, 3]) + " " + " ".join(f"{v:.7f}" for v in q))
    (d / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    (root / "calib.txt").write_text(f"{f} {f} {K[0, 2]} {K[1, 2]}\n")
    return d


def test_the_oracle_is_the_ceiling_on_a_fast_turn_with_depth_stamped_after_colour(tmp_path):
    """Issue 32.3: depth posed at its own timestamp, and the GT kept where the key frames
    see it: the oracle's P and R >= 0.95 (0.942 / 0.897 with neither, 0.994 / 0.934 with the
    first alone, 0.942 / 0.942 with the second alone)."""
    import json

    from bench.cli import main

    write_fast_turn(tmp_path / "data")
    scene = open_dataset("tum", tmp_path / "data", calibration=tmp_path / "data" / "calib.txt").load_scene(
        "rgbd_dataset_freiburg1_turn")
    assert scene.meta["color_depth_offset_ms"] == {"median": 15.0, "max": 15.0}
    out = tmp_path / "out"
    code = main(["run", "--dataset", "tum", "--root", str(tmp_path / "data"), "--calibration",
                 str(tmp_path / "data" / "calib.txt"), "--methods", "gt-tsdf", "--no-pictures", "--no-progress",
                 "--out", str(out)])
    assert code == 0
    stored = json.loads((out / "gt-tsdf" / "rgbd_dataset_freiburg1_turn" / "metrics.json").read_text())
    row = stored["row"]
    assert row["prec"] >= 0.95 and row["recall"] >= 0.95, (row["prec"], row["recall"])
    # the row says how far apart colour and depth were stamped, and how the reader handled it
    assert stored["info"]["color_depth_offset_ms"] == {"median": 15.0, "max": 15.0}
    assert stored["info"]["depth_posing"] == scene.meta["depth_posing"]
