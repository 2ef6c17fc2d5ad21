"""nerfstudio `transforms.json` reader: OpenGL poses, global and per-frame intrinsics,
distortion, depth units, and a GT mesh for captures without depth."""
from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from bench.datasets import DatasetError, open_dataset
from bench.datasets.nerfstudio import opengl_to_opencv
from geometry.camera import invert_pose, project_points

HW = (60, 80)


def gl_pose(eye=(0.0, 0.0, 0.0)) -> list:
    """An OpenGL camera-to-world at `eye`, axes aligned with the world: it looks along -z, y up."""
    T = np.eye(4)
    T[:3, 3] = eye
    return T.tolist()


def write_capture(root: Path, frames: list[dict], depth_mm: float | None = 1500.0, depth_hw=HW, **camera) -> Path:
    """transforms.json with a global camera (fl_x 70, cx 39.5 ...) and the given frames;
    each frame's image is written, and a uint16 mm depth PNG when depth_mm is set."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "images").mkdir(exist_ok=True)
    (root / "depth").mkdir(exist_ok=True)
    out = []
    for i, fr in enumerate(frames):
        fr = {"file_path": f"images/frame_{i:05d}.png", "transform_matrix": gl_pose(), **fr}
        Image.fromarray(np.full((*HW, 3), 10 * i, np.uint8)).save(root / fr["file_path"])
        if depth_mm is not None:
            fr["depth_file_path"] = f"depth/frame_{i:05d}.png"
            Image.fromarray(np.full(depth_hw, depth_mm, np.uint16)).save(root / fr["depth_file_path"])
        out.append(fr)
    meta = {"camera_model": "OPENCV", "fl_x": 70.0, "fl_y": 72.0, "cx": 39.5, "cy": 29.5, "w": HW[1], "h": HW[0],
            **camera, "frames": out}
    (root / "transforms.json").write_text(json.dumps(meta))
    return root


def test_opengl_poses_become_opencv_and_a_point_ahead_projects_where_expected(tmp_path):
    write_capture(tmp_path / "cap", [{"transform_matrix": gl_pose((1.0, 2.0, 3.0))}])
    scene = open_dataset("nerfstudio", tmp_path / "cap").load_scene("cap")
    f = scene.frame(0)
    # the OpenGL camera at (1, 2, 3) looks along world -z with y up: a point 2 m ahead,
    # 0.2 m to its right and 0.1 m above it
    p = np.array([[1.2, 2.1, 1.0]])
    uv, z = project_points(p, f.K_color, invert_pose(f.cam_to_world))
    assert z[0] == pytest.approx(2.0)  # in front: positive depth
    np.testing.assert_allclose(uv[0], [39.5 + 70 * 0.2 / 2, 29.5 - 72 * 0.1 / 2])  # right: +u; up: -v
    np.testing.assert_allclose(opengl_to_opencv(np.eye(4))[:3, :3], np.diag([1, -1, -1]))


def test_per_frame_intrinsics_and_a_smaller_depth_image(tmp_path):
    frames = [{}, {"fl_x": 90.0, "cx": 41.0}]
    write_capture(tmp_path / "cap", frames, depth_hw=(30, 40))
    scene = open_dataset("nerfstudio", tmp_path / "cap").load_scene("cap")
    assert scene.color_hw == HW and scene.depth_hw == (30, 40) and scene.meta["per_frame_intrinsics"]
    f0, f1 = scene.frame(0), scene.frame(1)
    np.testing.assert_allclose(f0.K_color, [[70, 0, 39.5], [0, 72, 29.5], [0, 0, 1]])
    np.testing.assert_allclose(f1.K_color, [[90, 0, 41.0], [0, 72, 29.5], [0, 0, 1]])
    # depth K: the colour K at half size (pixel centres: (41 + 0.5) / 2 - 0.5)
    np.testing.assert_allclose(f1.K_depth, [[45, 0, 20.25], [0, 36, 14.5], [0, 0, 1]])
    assert f1.depth.shape == (30, 40) and np.allclose(f1.depth, 1.5)  # 1500 mm


def test_depth_units(tmp_path):
    write_capture(tmp_path / "cap", [{}], depth_mm=1500.0)
    assert np.allclose(open_dataset("nerfstudio", tmp_path / "cap", depth_unit="m").load_scene("cap").frame(0).depth,
                       1500.0)
    assert np.allclose(open_dataset("nerfstudio", tmp_path / "cap", depth_unit="0.0002").load_scene("cap")
                       .frame(0).depth, 0.3)
    with pytest.raises(DatasetError, match="unknown depth unit 'furlong': give mm, cm, m or"):
        open_dataset("nerfstudio", tmp_path / "cap", depth_unit="furlong")
    with pytest.raises(DatasetError, match="dataset 'scannet' takes no --depth-unit"):
        open_dataset("scannet", tmp_path, depth_unit="mm")


def test_npy_depth_in_metres(tmp_path):
    d = write_capture(tmp_path / "cap", [{"depth_file_path": "depth/a.npy"}], depth_mm=None)
    np.save(d / "depth" / "a.npy", np.full(HW, 2.25, np.float32))
    f = open_dataset("nerfstudio", d, depth_unit="m").load_scene("cap").frame(0)
    assert np.allclose(f.depth, 2.25) and f.depth.dtype == np.float32


def test_distortion_is_undone_a_known_point_lands_at_its_pinhole_pixel(tmp_path):
    import cv2

    K = np.array([[70.0, 0, 39.5], [0, 72.0, 29.5], [0, 0, 1]])
    dist = np.array([-0.3, 0.1, 0.002, -0.001, 0.0])
    p = np.array([[0.5, -0.35, 1.0]])  # camera frame (OpenCV axes), near the corner
    distorted, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, dist)
    u, v = np.round(distorted.ravel()).astype(int)
    d = write_capture(tmp_path / "cap", [{}], depth_mm=None, k1=-0.3, k2=0.1, p1=0.002, p2=-0.001)
    img = np.zeros((*HW, 3), np.uint8)
    img[v - 1:v + 2, u - 1:u + 2] = 255
    Image.fromarray(img).save(d / "images" / "frame_00000.png")
    f = open_dataset("nerfstudio", d).load_scene("cap").frame(0)
    ys, xs = np.nonzero(f.color[..., 0] > 100)
    expect = K @ p[0] / p[0, 2]  # the ideal pinhole pixel
    assert abs(xs.mean() - expect[0]) < 1.0 and abs(ys.mean() - expect[1]) < 1.0
    assert np.hypot(u - expect[0], v - expect[1]) > 3  # the distortion did move it


def test_depth_is_undistorted_by_nearest_neighbour(tmp_path):
    d = write_capture(tmp_path / "cap", [{}], depth_mm=None, k1=-0.3, k2=0.1)
    depth = np.full(HW, 1000, np.uint16)
    depth[:, 40:] = 3000  # a depth edge: 1 m | 3 m
    (d / "depth").mkdir(exist_ok=True)
    Image.fromarray(depth).save(d / "depth" / "e.png")
    meta = json.loads((d / "transforms.json").read_text())
    meta["frames"][0]["depth_file_path"] = "depth/e.png"
    (d / "transforms.json").write_text(json.dumps(meta))
    f = open_dataset("nerfstudio", d).load_scene("cap").frame(0)
    assert set(np.unique(f.depth).tolist()) <= {0.0, 1.0, 3.0}  # never a blend such as 2 m
    assert (f.depth == 1.0).any() and (f.depth == 3.0).any()


def test_without_depth_the_gt_depth_is_rendered_from_the_given_mesh(tmp_path):
    d = write_capture(tmp_path / "cap", [{}], depth_mm=None)
    wall = trimesh.Trimesh(vertices=[[-5, -5, -2], [5, -5, -2], [5, 5, -2], [-5, 5, -2]], faces=[[0, 1, 2], [0, 2, 3]])
    wall.export(tmp_path / "wall.ply")
    scene = open_dataset("nerfstudio", d, gt_mesh=tmp_path / "wall.ply").load_scene("cap")
    assert scene.meta["depth"] == "rendered from --gt-mesh" and scene.mesh() is not None
    load = pickle.loads(pickle.dumps(scene.load_frame))  # scenes go to worker processes
    assert np.allclose(load(scene.frame_ids[0]).depth, 2.0, atol=1e-5)  # the wall 2 m ahead (world z = -2)
    # without depth or a mesh: frames have no depth, and info says there is nothing 3D
    plain = open_dataset("nerfstudio", d).load_scene("cap")
    assert plain.frame(0).depth is None and plain.meta["reference"] == "none"


@pytest.mark.parametrize("change, why", [
    (lambda m: m.pop("fl_x"), r"frames\[0\]: no fl_x on the frame or in the file"),
    (lambda m: m["frames"][0].update(transform_matrix=[[1, 0], [0, 1]]), "transform_matrix is not a 4x4"),
    (lambda m: m["frames"][0]["transform_matrix"][0].__setitem__(0, 3.0), "is not a rigid camera pose"),
    (lambda m: m.update(camera_model="OPENCV_FISHEYE"), "camera_model OPENCV_FISHEYE is not supported"),
    (lambda m: m.update(cx=500.0), "principal point"),
])
def test_malformed_transforms_name_the_file_and_the_problem(tmp_path, change, why):
    d = write_capture(tmp_path / "cap", [{}], depth_mm=None)
    meta = json.loads((d / "transforms.json").read_text())
    change(meta)
    (d / "transforms.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=f"NerfstudioReader: .*cap/transforms.json.*{why}"):
        open_dataset("nerfstudio", d).load_scene("cap")


def test_a_folder_of_captures_is_a_scene_each(tmp_path):
    write_capture(tmp_path / "kitchen", [{}, {}], depth_mm=None)
    write_capture(tmp_path / "office", [{}], depth_mm=None)
    ds = open_dataset("nerfstudio", tmp_path, split="all")
    assert ds.scene_names == ["kitchen", "office"] and len(ds.load_scene("kitchen")) == 2
