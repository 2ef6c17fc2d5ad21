"""nerfstudio's `transforms.json` captures (`--dataset nerfstudio`): what `ns-process-data`
writes for Record3D, Polycam, Metashape, ARKit and COLMAP captures.

    <capture>/transforms.json
        camera_model          "OPENCV" or "PINHOLE" (also "SIMPLE_PINHOLE"/"SIMPLE_RADIAL"/"RADIAL")
        fl_x fl_y cx cy w h   the camera, global or on each frame (a frame's value wins)
        k1 k2 [k3] p1 p2      OpenCV distortion (absent = 0), global or per frame
        frames[]              file_path (colour image), transform_matrix (4x4 camera-to-world
                              in OpenGL axes: x right, y up, z backwards), depth_file_path (optional)

`--root` is one capture folder or a folder of them (each a scene); paths in the file are
relative to its folder. Poses become OpenCV cam_to_world by flipping the camera's y and z
axes (cam_to_world @ diag(1, -1, -1, 1)). Depth files (uint16 PNG, or .npy) hold depth
in the unit given by `depth_unit` (`--depth-unit`: mm, cm, m or metres per stored unit;
default mm, as nerfstudio's own depth_unit_scale_factor = 1e-3); a depth image of another
size than its colour image uses the colour K rescaled to its size (as nerfstudio does).
Images are undistorted with OpenCV where the camera has distortion.

What can be scored: with depth, 2D depth metrics and 3D metrics against the fusion of that
depth; with a mesh (`gt_mesh`, `--gt-mesh FILE`, in the world frame of transform_matrix),
3D metrics against it and, without depth files, 2D metrics against depth rendered from it;
with neither, nothing (the frames have no depth; `run` fails those scenes).
"""
from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np

from bench.datasets.base import Dataset, ReaderOption, SceneFiles, check_frame_hw, find_capture_dirs
from bench.datasets.distortion import distortion_vector, pinhole_K, undistorter
from bench.datasets.files import DatasetError, check_intrinsics_fit, image_hw, read_color, read_raw_depth_png, rigid_poses
from bench.datasets.splits import ALL_SCENES
from geometry.camera import scale_intrinsics
from geometry.types import Frame

TRANSFORMS = "transforms.json"
DEPTH_UNITS_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}  # metres per stored unit
DEFAULT_DEPTH_UNIT = "mm"  # nerfstudio's depth_unit_scale_factor default (1e-3)
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])  # camera axes: y up -> down, z back -> forward
_PINHOLE_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
_CAMERA_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h")
_DIST_KEYS = ("k1", "k2", "p1", "p2", "k3")  # OpenCV's order


def depth_unit_m(unit: str | float | None, who: str = "NerfstudioReader") -> float:
    """Metres per stored depth unit of `unit`: mm, cm, m, or a positive number."""
    if unit is None:
        unit = DEFAULT_DEPTH_UNIT
    if isinstance(unit, (int, float)) and not isinstance(unit, bool):
        value = float(unit)
    elif str(unit).strip().lower() in DEPTH_UNITS_M:
        return DEPTH_UNITS_M[str(unit).strip().lower()]
    else:
        try:
            value = float(unit)
        except ValueError:
            raise DatasetError(f"{who}: unknown depth unit {unit!r}: give mm, cm, m or the metres per stored "
                               "unit as a number (e.g. 0.0002 for 1/5000 m)") from None
    if not (np.isfinite(value) and value > 0):
        raise DatasetError(f"{who}: depth unit {unit!r} must be a positive number of metres per stored unit")
    return value


def opengl_to_opencv(cam_to_world_gl: np.ndarray) -> np.ndarray:
    """cam_to_world with OpenGL camera axes (x right, y up, z back) -> OpenCV axes."""
    return np.asarray(cam_to_world_gl, dtype=np.float64) @ OPENGL_TO_OPENCV


class NerfstudioReader(Dataset):
    """nerfstudio captures: one scene per folder holding transforms.json."""

    reader = "NerfstudioReader"

    default_name = "nerfstudio"
    default_split = ALL_SCENES  # one's own captures: every capture under the root
    options = (
        ReaderOption("depth_unit", "UNIT", "nerfstudio: unit of the depth files: mm (default, as nerfstudio), cm, m, "
                     "or metres per stored unit (0.0002 for 1/5000 m)"),
        ReaderOption("gt_mesh", "FILE", "nerfstudio: the capture's GT mesh (in the frame of transform_matrix); "
                     "without depth files the GT depth is rendered from it"),
    )

    def __init__(self, root: str | Path, *, depth_unit: str | float | None = None, gt_mesh: str | Path | None = None,
                 **kwargs):
        self.depth_unit_m = depth_unit_m(depth_unit, self.reader)
        self.gt_mesh = None if gt_mesh is None else Path(gt_mesh).expanduser()
        if self.gt_mesh is not None and not self.gt_mesh.is_file():
            raise DatasetError(f"{self.reader}: --gt-mesh {self.gt_mesh} is missing")
        super().__init__(root, **kwargs)
        if self.gt_mesh is not None and len(self.scene_names) > 1:
            raise DatasetError(f"{self.reader}: --gt-mesh is one scene's mesh, but {len(self.scene_names)} captures "
                               f"are selected under {self.root}: pick one with --scenes")

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        return find_capture_dirs(root, TRANSFORMS, self.reader)

    def _read_scene(self, scene_id: str) -> SceneFiles:
        who, d = self.reader, self._dirs[scene_id]
        rel = f"{scene_id}/{TRANSFORMS}"
        try:
            meta = json.loads((d / TRANSFORMS).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DatasetError(f"{who}: cannot read {rel} ({e})") from None
        if not isinstance(meta, dict) or not isinstance(meta.get("frames"), list) or not meta["frames"]:
            raise DatasetError(f"{who}: {rel} has no 'frames' list")
        model = str(meta.get("camera_model", "OPENCV")).upper()
        if model not in _PINHOLE_MODELS:
            raise DatasetError(f"{who}: {rel}: camera_model {model} is not supported (pinhole with OpenCV "
                               f"distortion only: {', '.join(_PINHOLE_MODELS)})")
        cams, poses, colors, depths = [], [], [], []
        for i, fr in enumerate(meta["frames"]):
            where = f"{rel} frames[{i}]"
            if not isinstance(fr, dict) or "file_path" not in fr or "transform_matrix" not in fr:
                raise DatasetError(f"{who}: {where} needs file_path and transform_matrix")
            cams.append(_camera(meta, fr, who, where))
            try:
                T = np.array(fr["transform_matrix"], dtype=np.float64)
            except (TypeError, ValueError):
                T = np.zeros(0)
            if T.shape == (3, 4):
                T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
            if T.shape != (4, 4):
                raise DatasetError(f"{who}: {where}: transform_matrix is not a 4x4 (or 3x4) matrix of numbers")
            poses.append(opengl_to_opencv(T))
            colors.append(str(fr["file_path"]))
            depths.append(str(fr["depth_file_path"]) if fr.get("depth_file_path") else None)
        if any(p is None for p in depths) and any(p is not None for p in depths):
            missing = depths.index(None)
            raise DatasetError(f"{who}: {rel} frames[{missing}] has no depth_file_path, but other frames do")
        ids = [Path(c).stem for c in colors]
        if len(set(ids)) != len(ids):
            ids = [f"{i:06d}" for i in range(len(colors))]
        poses = rigid_poses(np.stack(poses), [f"{rel} frames[{i}] transform_matrix" for i in range(len(ids))], who)
        color_hw = cams[0]["hw"]
        for i, c in enumerate(cams):
            if c["hw"] != color_hw:
                raise DatasetError(f"{who}: {rel} frames[{i}] is {c['hw'][0]}x{c['hw'][1]} (h x w), frames[0] "
                                   f"{color_hw[0]}x{color_hw[1]}: one size per capture is supported")
        img_hw = image_hw(d / colors[0], who, f"{scene_id}/{colors[0]}")
        if img_hw != color_hw:  # ns-process-data's downscaled copies (images_2/...) keep the full-size camera
            for c in cams:
                c["K"] = scale_intrinsics(c["K"], color_hw, img_hw)
            color_hw = img_hw
        for i, c in enumerate(cams):
            check_intrinsics_fit(c["K"], color_hw, who, f"{rel} frames[{i}] (fl_x fl_y cx cy)")
        has_depth = depths[0] is not None
        depth_hw = color_hw
        if has_depth:
            hw_of = _npy_hw if depths[0].lower().endswith(".npy") else image_hw
            depth_hw = hw_of(d / depths[0], who, f"{scene_id}/{depths[0]}")
        K_depth = [scale_intrinsics(c["K"], color_hw, depth_hw) for c in cams]
        mesh_loader = None
        if self.gt_mesh is not None:
            from bench.datasets.scannet import _load_mesh

            mesh_loader = partial(_load_mesh, self.gt_mesh, str(self.gt_mesh), who)
        index = {fid: k for k, fid in enumerate(ids)}
        renderer = _MeshDepth(mesh_loader) if mesh_loader is not None and not has_depth else None
        load_frame = partial(_load_frame, who=who, scene_id=scene_id, d=d, index=index, poses=poses, colors=colors,
                             depths=depths, cams=cams, K_depth=K_depth, color_hw=color_hw, depth_hw=depth_hw,
                             unit_m=self.depth_unit_m, renderer=renderer)
        depth_source = "files" if has_depth else ("rendered from --gt-mesh" if renderer is not None else "none")
        info = {"camera_model": model, "depth": depth_source,
                "depth_unit_m": self.depth_unit_m if has_depth else None,
                "per_frame_intrinsics": any(not np.allclose(c["K"], cams[0]["K"]) for c in cams),
                "distortion": [float(x) for x in cams[0]["dist"]]}
        if mesh_loader is None:
            info["reference"] = "tsdf-fusion of sensor depth" if has_depth else "none"
        return SceneFiles(ids, poses, load_frame, depth_hw, color_hw, K_depth[0], cams[0]["K"],
                          load_gt_mesh=mesh_loader, meta=info)


def _camera(meta: dict, frame: dict, who: str, where: str) -> dict:
    """The frame's K, distortion and (h, w): its own keys, else the file's."""
    vals = {}
    for k in _CAMERA_KEYS + _DIST_KEYS:
        v = frame.get(k, meta.get(k))
        if v is None:
            if k in _CAMERA_KEYS:
                raise DatasetError(f"{who}: {where}: no {k} on the frame or in the file")
            v = 0.0
        try:
            vals[k] = float(v)
        except (TypeError, ValueError):
            raise DatasetError(f"{who}: {where}: {k} = {v!r} is not a number") from None
    if not (vals["fl_x"] > 0 and vals["fl_y"] > 0 and vals["w"] >= 1 and vals["h"] >= 1):
        raise DatasetError(f"{who}: {where}: fl_x, fl_y, w, h must be positive")
    return {"K": pinhole_K(vals["fl_x"], vals["fl_y"], vals["cx"], vals["cy"]),
            "dist": distortion_vector([vals[k] for k in _DIST_KEYS]), "hw": (int(vals["h"]), int(vals["w"]))}


def _npy_hw(path: Path, who: str, rel: str) -> tuple[int, int]:
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (OSError, ValueError) as e:
        raise DatasetError(f"{who}: {rel} is not a readable .npy array ({e})") from None
    if arr.ndim != 2:
        raise DatasetError(f"{who}: {rel} has shape {arr.shape}, expected an h x w depth map")
    return int(arr.shape[0]), int(arr.shape[1])


def _read_depth(path: Path, who: str, rel: str, unit_m: float) -> np.ndarray:
    if path.suffix.lower() != ".npy":
        return read_raw_depth_png(path, who, rel, 1.0 / unit_m)
    try:
        raw = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (OSError, ValueError) as e:
        raise DatasetError(f"{who}: {rel} is not a readable .npy array ({e})") from None
    depth = np.asarray(raw, dtype=np.float32) * np.float32(unit_m)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


class _MeshDepth:
    """Depth rendered from the GT mesh (for captures without depth files); the renderer is
    built on first use and not pickled."""

    def __init__(self, load_mesh):
        self.load_mesh = load_mesh
        self._renderer = None

    def __getstate__(self):
        return {"load_mesh": self.load_mesh, "_renderer": None}

    def __call__(self, K, cam_to_world, hw):
        if self._renderer is None:
            from geometry.render import MeshRenderer

            self._renderer = MeshRenderer(self.load_mesh())
        return self._renderer.depth(K, cam_to_world, hw)


def _load_frame(fid: str, *, who, scene_id, d, index, poses, colors, depths, cams, K_depth, color_hw, depth_hw,
                unit_m, renderer) -> Frame:
    """One frame, undistorted (a module-level function so that scenes pickle to workers)."""
    if fid not in index:
        raise DatasetError(f"{who}: scene {scene_id} has no frame {fid!r}")
    k = index[fid]
    cam, crel = cams[k], f"{scene_id}/{colors[k]}"
    color = read_color(d / colors[k], who, crel)
    check_frame_hw(color, color_hw, who, crel, "colour")
    color = undistorter(cam["K"], cam["dist"], color_hw).color(color)
    depth = None
    if depths[k] is not None:
        drel = f"{scene_id}/{depths[k]}"
        depth = _read_depth(d / depths[k], who, drel, unit_m)
        check_frame_hw(depth, depth_hw, who, drel, "depth")
        depth = undistorter(K_depth[k], cam["dist"], depth_hw).depth(depth)
    elif renderer is not None:
        depth = renderer(K_depth[k], poses[k], depth_hw)
    return Frame(fid, color, depth, cam["K"].copy(), K_depth[k].copy(), poses[k].copy())
