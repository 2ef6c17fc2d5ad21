"""Microsoft 7-Scenes: `<root>/<scene>/seq-XX/frame-%06d.{color.png|color.jpg,depth.png,pose.txt}`.

Depth: uint16 mm, 65535 = no measurement. Poses: 4x4 cam_to_world. Intrinsics are not
stored: the depth camera has the published fx = fy = 585, cx = 320, cy = 240 at 640x480;
the colour camera the Kinect v1 RGB focal fx = fy = 525 (the value 7-Scenes localisation
work uses, and the one with which plane-sweep stereo on the real sample agrees with the
sensor depth: median relative error 0.16 -> 0.10 on three frames). Colour and depth share
the pose (treated as registered, as tsdf-fusion does). There is no GT
mesh: the reference is the TSDF fusion of the sensor depth (GT preparation's job).

Scene ids are `<scene>/seq-XX` (`chess/seq-01`); the Scene they load is named
`chess__seq-01` (one folder name), the id kept in `meta["scene_id"]`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Sequence

import numpy as np

from bench.datasets.base import Dataset, SceneFiles, check_frame_hw, safe_scene_name
from bench.datasets.files import DatasetError, image_hw, read_color, read_raw_depth_png, read_matrix, rigid_poses
from geometry.types import Frame


@dataclass(frozen=True)
class SevenScenesCamera:
    """The Kinect calibration 7-Scenes publishes (its web page; also DVMVS, SimpleRecon)."""

    fx: float = 585.0  # depth camera
    fy: float = 585.0
    cx: float = 320.0
    cy: float = 240.0
    color_f: float = 525.0  # colour camera (Kinect v1 RGB), same principal point
    hw: tuple[int, int] = (480, 640)
    depth_invalid: int = 65535  # raw value meaning no measurement
    depth_shift: float = 1000.0  # uint16 millimetres

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    @property
    def K_color(self) -> np.ndarray:
        return np.array([[self.color_f, 0, self.cx], [0, self.color_f, self.cy], [0, 0, 1]], dtype=np.float64)


_FRAME = re.compile(r"^frame-(\d+)\.pose\.txt$")
_SEQ = re.compile(r"^seq-\d+$")


class SevenScenesReader(Dataset):
    reader = "SevenScenesReader"

    default_name = "7scenes"

    def __init__(self, root: str | Path, *, camera: SevenScenesCamera = SevenScenesCamera(), **kwargs):
        self.camera = camera
        super().__init__(root, **kwargs)

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        if not root.is_dir():
            raise DatasetError(f"{self.reader}: dataset root {root} is not a folder")
        available, zipped = {}, []
        for scene in sorted(p for p in root.iterdir() if p.is_dir()):
            for seq in sorted(scene.iterdir()):
                if seq.is_dir() and _SEQ.match(seq.name):
                    available[f"{scene.name}/{seq.name}"] = seq
                elif seq.suffix == ".zip" and _SEQ.match(seq.stem) and not (scene / seq.stem).is_dir():
                    zipped.append(f"{scene.name}/{seq.name}")
        where = f"{root} (<scene>/seq-XX folders)"
        if not available and any(p.is_dir() and _SEQ.match(p.name) for p in root.iterdir()):
            where += f"; {root} is itself one scene: give its parent folder as the root"
        if zipped:
            where += f"; unzip the sequences first ({', '.join(zipped[:3])}{' ...' if len(zipped) > 3 else ''})"
        return available, where

    def _aliases(self, split_names: Sequence[str] | None) -> dict[str, str]:
        return {safe_scene_name(s): s for s in [*self._dirs, *(split_names or [])]}

    def _read_scene(self, scene_id: str) -> SceneFiles:
        who, d, cam = self.reader, self.root / scene_id, self.camera
        nums = sorted((m.group(1) for m in (_FRAME.match(p.name) for p in d.iterdir()) if m), key=int)
        if not nums:
            raise DatasetError(f"{who}: scene {scene_id} is empty: no frame-XXXXXX.pose.txt files in {d}")
        present = {p.name for p in d.iterdir()}
        color_name = {}
        for n in nums:
            for ext in (".color.png", ".color.jpg"):
                if f"frame-{n}{ext}" in present:
                    color_name[n] = f"frame-{n}{ext}"
                    break
            else:
                raise DatasetError(f"{who}: {scene_id}/frame-{n}.color.png (or .color.jpg) is missing")
            if f"frame-{n}.depth.png" not in present:
                raise DatasetError(f"{who}: {scene_id}/frame-{n}.depth.png is missing")
        pose_rels = [f"{scene_id}/frame-{n}.pose.txt" for n in nums]
        poses = rigid_poses(np.stack([read_matrix(d / f"frame-{n}.pose.txt", who, rel) for n, rel in zip(nums, pose_rels)]),
                            pose_rels, who)
        n0 = nums[0]
        color_hw = image_hw(d / color_name[n0], who, f"{scene_id}/{color_name[n0]}")
        depth_hw = image_hw(d / f"frame-{n0}.depth.png", who, f"{scene_id}/frame-{n0}.depth.png")
        for what, hw in (("colour", color_hw), ("depth", depth_hw)):
            if hw != cam.hw:
                raise DatasetError(
                    f"{who}: {scene_id}: {what} images are {hw[0]}x{hw[1]}, but the 7-Scenes intrinsics "
                    f"(fx={cam.fx}, cx={cam.cx}, cy={cam.cy}) belong to {cam.hw[0]}x{cam.hw[1]}"
                )
        K, K_color = cam.K, cam.K_color
        index = {n: k for k, n in enumerate(nums)}

        load_frame = partial(_load_frame, who=who, scene_id=scene_id, d=d, color_name=color_name, index=index,
                             poses=poses, color_hw=color_hw, depth_hw=depth_hw, K=K, K_color=K_color, cam=cam)
        return SceneFiles(nums, poses, load_frame, depth_hw, color_hw, K.copy(), K_color.copy(), load_gt_mesh=None,
                          meta={"reference": "tsdf-fusion of sensor depth"})


def _load_frame(fid: str, *, who, scene_id, d, color_name, index, poses, color_hw, depth_hw, K, K_color, cam) -> Frame:
    """One 7-Scenes frame (a module-level function so that scenes pickle to workers)."""
    if fid not in index:
        raise DatasetError(f"{who}: scene {scene_id} has no frame {fid!r}")
    crel, drel = f"{scene_id}/{color_name[fid]}", f"{scene_id}/frame-{fid}.depth.png"
    color = read_color(d / color_name[fid], who, crel)
    check_frame_hw(color, color_hw, who, crel, "colour")
    depth = read_raw_depth_png(d / f"frame-{fid}.depth.png", who, drel, cam.depth_shift, cam.depth_invalid)
    check_frame_hw(depth, depth_hw, who, drel, "depth")
    return Frame(fid, color, depth, K_color.copy(), K.copy(), poses[index[fid]].copy())
