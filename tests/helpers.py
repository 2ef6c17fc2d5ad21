"""Helpers that several test modules share (a test module never imports another one):
small files written in the real dataset layouts, toy methods and datasets for cheap runs,
and the tiny stage-1 config of the training tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from methods.base import Method, Reconstruction

# ---------------------------------------------------------------- ScanNet (SensReader export layout)

# one eighth of ScanNet's sizes: colour 968x1296 -> 121x162, depth 480x640 -> 60x80
COLOR_HW, DEPTH_HW = (121, 162), (60, 80)
K_COLOR = np.array([[146.27, 0, 80.1], [0, 146.5, 60.3], [0, 0, 1]])
K_DEPTH = np.array([[71.45, 0, 39.6], [0, 71.5, 29.8], [0, 0, 1]])
PLANE_Z_MM = 2000  # every depth pixel sees a fronto-parallel plane 2 m away
N_FRAMES, BAD_FRAME = 6, 3


def write_matrix(path: Path, M: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:  # as SensorData.py writes them: %f, one row a line
        for row in M:
            f.write(" ".join(f"{v:f}" for v in row) + "\n")


def scannet_color(i: int) -> np.ndarray:
    h, w = COLOR_HW
    v, u = np.mgrid[0:h, 0:w]
    return np.stack([u * 255 // w, v * 255 // h, np.full_like(u, 40 * i)], -1).astype(np.uint8)


def scannet_pose(i: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [0.1 * i, -0.05 * i, 0.5]
    return T


def write_scannet_scene(base: Path, name: str = "scene0000_00", n: int = N_FRAMES, bad: int | None = BAD_FRAME,
                        mesh: bool = True, meta: bool = True) -> Path:
    """A scene in the SensReader export layout: a -inf pose at `bad`, depth holes (0) in
    the top-left corner, colour and depth at different sizes and intrinsics."""
    d = base / name
    for sub in ("color", "depth", "pose", "intrinsic"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    for i in range(n):
        Image.fromarray(scannet_color(i)).save(d / "color" / f"{i}.jpg", quality=95)
        depth = np.full(DEPTH_HW, PLANE_Z_MM, np.uint16)
        depth[:10, :20] = 0  # a hole
        Image.fromarray(depth).save(d / "depth" / f"{i}.png")
        pose = np.full((4, 4), -np.inf) if i == bad else scannet_pose(i)
        write_matrix(d / "pose" / f"{i}.txt", pose)
    for kind, K in (("color", K_COLOR), ("depth", K_DEPTH)):
        M = np.eye(4)
        M[:3, :3] = K
        write_matrix(d / "intrinsic" / f"intrinsic_{kind}.txt", M)
        write_matrix(d / "intrinsic" / f"extrinsic_{kind}.txt", np.eye(4))
    if meta:
        (d / f"{name}.txt").write_text(
            f"axisAlignment = 1 0 0 0.5 0 1 0 0 0 0 1 0 0 0 0 1\ncolorHeight = {COLOR_HW[0]}\n"
            f"colorWidth = {COLOR_HW[1]}\ndepthHeight = {DEPTH_HW[0]}\ndepthWidth = {DEPTH_HW[1]}\n"
            f"numColorFrames = {n}\nnumDepthFrames = {n}\nsceneType = Bedroom / Hotel\n"
        )
    if mesh:
        trimesh.creation.box(extents=(2, 3, 1)).export(d / f"{name}_vh_clean_2.ply")
    return d


# ---------------------------------------------------------------- 7-Scenes

SEVEN_SCENES_HW = (480, 640)  # 7-Scenes colour and depth


def write_sequence(root: Path, scene_id: str, n: int = 3, color_ext: str = ".color.png") -> Path:
    """frame-%06d.{color.png,depth.png,pose.txt}; depth 1.5 m with a 65535 (invalid) block."""
    d = root / scene_id
    d.mkdir(parents=True)
    for i in range(n):
        stem = d / f"frame-{i:06d}"
        Image.fromarray(np.full((*SEVEN_SCENES_HW, 3), 30 * i, np.uint8)).save(f"{stem}{color_ext}")
        depth = np.full(SEVEN_SCENES_HW, 1500, np.uint16)
        depth[100:120, 200:260] = 65535
        depth[0, :] = 0
        Image.fromarray(depth).save(f"{stem}.depth.png")
        T = np.eye(4)
        T[:3, 3] = [0.0, 0.0, 0.2 * i]
        np.savetxt(f"{stem}.pose.txt", T, delimiter="\t")  # 7-Scenes uses tabs
    return d


# ---------------------------------------------------------------- toy methods and datasets

class GTMesh(Method):
    """Returns the GT mesh itself (a perfect reconstruction); counts its calls; raises on
    the scenes named in `fail_on`."""

    name = "gt-mesh"
    description = "test method"
    calls = 0

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None, fail_on=()):
        super().__init__(variant, device, checkpoint, config if config is not None else {"version": 1})
        self.fail_on = set(fail_on)

    def reconstruct(self, scene, progress=False):
        GTMesh.calls += 1
        if scene.name in self.fail_on:
            raise RuntimeError(f"cannot handle {scene.name}\nsecond line")
        return Reconstruction(mesh=scene.mesh())


class PlaneDataset:
    """One scene: five cameras facing the plane z = 2 m (60 x 80 depth)."""

    name = "plane"
    scene_names = ["plane"]

    def load_scene(self, name):
        import trimesh

        from geometry.render import MeshRenderer
        from geometry.types import Frame, Scene

        K = np.array([[80.0, 0, 39.5], [0, 80.0, 29.5], [0, 0, 1]])
        plane = trimesh.Trimesh([[-5, -5, 2], [5, -5, 2], [5, 5, 2], [-5, 5, 2]], [[0, 1, 2], [0, 2, 3]])
        r = MeshRenderer(plane)
        frames, poses = {}, []
        for i in range(5):
            T = np.eye(4)
            T[0, 3] = 0.1 * i
            frames[str(i)] = Frame(str(i), np.zeros((60, 80, 3), np.uint8), r.depth(K, T, (60, 80)), K, K, T)
            poses.append(T)
        return Scene("plane", list(frames), frames.__getitem__, np.stack(poses), (60, 80), (60, 80), K, K, gt_mesh=plane)


# ---------------------------------------------------------------- training

# stage 1 at 32 x 48, D = 8, C = 4: a few steps a second on one core
TINY_STAGE1 = [
    "stage1.image_height=32", "stage1.image_width=48", "stage1.feature_channels=4", "stage1.depth_planes=8",
    "stage1.hourglass_channels=4", "stage1.hourglass_stacks=1", "train.epochs=3",
]
