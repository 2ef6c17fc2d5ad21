"""TUM RGB-D sequences as TUM ships them (`--dataset tum`):

    <seq>/rgb.txt            `timestamp filename` lines (`#` comments): rgb/<t>.png, 640x480 RGB
    <seq>/depth.txt          the same for depth/<t>.png: uint16, 5000 units per metre, 0 = none
    <seq>/groundtruth.txt    `timestamp tx ty tz qx qy qz qw`: the colour camera's optical
                             centre and orientation in the world (cam_to_world, OpenCV axes), 100 Hz

`--root` is one sequence folder or a folder of them (each a scene). Colour and depth are
paired as TUM's associate.py pairs them: greedily by smallest time difference, each
frame used once, at most 0.02 s apart. The pose of each colour frame and of its depth
frame is interpolated to that frame's own timestamp (translation linearly, rotation by
slerp) between the two ground-truth samples around it, and the depth map is reprojected
into the colour frame's camera, so that the frame's one pose holds for both (at 1.2 rad/s,
12 ms apart is 0.8 degrees: 4 cm at 3 m; `meta["color_depth_offset_ms"]` says how far
apart they are). A frame farther than 0.02 s from every ground-truth sample (before or
after the motion capture ran, or in one of its gaps) gets no pose and is dropped with
one warning.

Intrinsics: TUM's published calibration of the colour camera of freiburg1/2/3 (chosen by
the sequence name) or a file the user gives (`--calibration FILE`: `fx fy cx cy [k1 k2
p1 p2 [k3]]`). The depth images are registered to the colour camera by the OpenNI driver
(1:1 pixels), so depth uses the colour camera's K; both are undistorted with OpenCV
where the calibration has distortion (bench.datasets.distortion). TUM itself notes that
undistorting the pre-registered depth is not exact (the driver already warped it with
the factory calibration): pass a calibration without coefficients to keep the images as
they are.
"""
from __future__ import annotations

import re
import warnings
from functools import partial
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from bench.datasets.base import Dataset, DatasetWarning, ReaderOption, SceneFiles, check_frame_hw, find_capture_dirs
from bench.datasets.distortion import pinhole_K, read_calibration, undistorter
from bench.datasets.files import DatasetError, check_intrinsics_fit, image_hw, read_color, read_raw_depth_png
from bench.datasets.splits import ALL_SCENES
from geometry.camera import backproject_depth, scale_intrinsics
from geometry.types import Frame

ASSOCIATION_TOLERANCE_S = 0.02  # associate.py's --max_difference default
DEPTH_UNITS_PER_M = 5000.0  # TUM depth PNGs: 5000 = 1 m
QUATERNION_NORM_TOL = 1e-2  # TUM prints 4 decimals: |q| is 1 within ~1e-4; beyond this it is not a rotation

# TUM's published calibration of the colour cameras (its "intrinsic calibration" page; the
# same numbers DROID-SLAM ships as calib/tum_fr1.txt): fx fy cx cy, d0..d4 = k1 k2 p1 p2 k3
TUM_CAMERAS = {
    "freiburg1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "freiburg2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "freiburg3": ((535.4, 539.2, 320.1, 247.6), (0.0, 0.0, 0.0, 0.0, 0.0)),
}
_CAMERA_IN_NAME = re.compile(r"(?:freiburg|fr)([123])(?![0-9])")


def camera_of_sequence(name: str) -> str | None:
    """'freiburg1' for `rgbd_dataset_freiburg1_xyz` or `fr1_desk`; None if the name says none."""
    m = _CAMERA_IN_NAME.search(name.lower())
    return f"freiburg{m.group(1)}" if m else None


def _lines(path: Path, rel: str, who: str, ncols: int, what: str):
    """(line number, fields) of the data lines of a TUM text file."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"{who}: {rel} is missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{who}: cannot read {rel} ({e})") from None
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != ncols:
            raise DatasetError(f"{who}: {rel} line {n}: {len(fields)} fields, expected '{what}'")
        out.append((n, fields))
    if not out:
        raise DatasetError(f"{who}: {rel} has no data lines, expected '{what}'")
    return out


def _time(s: str, rel: str, n: int, who: str) -> float:
    try:
        t = float(s)
    except ValueError:
        raise DatasetError(f"{who}: {rel} line {n}: timestamp {s!r} is not a number") from None
    if not np.isfinite(t):
        raise DatasetError(f"{who}: {rel} line {n}: timestamp {s!r} is not finite")
    return t


def read_file_list(path: Path, rel: str, who: str) -> tuple[np.ndarray, list[str]]:
    """rgb.txt / depth.txt: (timestamps (N,), file names), sorted by time."""
    rows = [(_time(f[0], rel, n, who), f[1]) for n, f in _lines(path, rel, who, 2, "timestamp filename")]
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows]), [r[1] for r in rows]


def read_trajectory(path: Path, rel: str, who: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """groundtruth.txt: (timestamps (N,), positions N x 3, unit quaternions N x 4 as
    x y z w), sorted by time, repeated timestamps dropped."""
    ts, pos, quat = [], [], []
    for n, f in _lines(path, rel, who, 8, "timestamp tx ty tz qx qy qz qw"):
        t = _time(f[0], rel, n, who)
        try:
            v = np.array([float(x) for x in f[1:]])
        except ValueError as e:
            raise DatasetError(f"{who}: {rel} line {n}: a value is not a number ({e})") from None
        if not np.isfinite(v).all():
            raise DatasetError(f"{who}: {rel} line {n}: non-finite pose {' '.join(f[1:])}")
        norm = float(np.linalg.norm(v[3:]))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise DatasetError(f"{who}: {rel} line {n}: quaternion qx qy qz qw = {' '.join(f[4:])} has norm "
                               f"{norm:.4g}, expected a unit quaternion")
        ts.append(t)
        pos.append(v[:3])
        quat.append(v[3:] / norm)
    order = np.argsort(ts, kind="stable")
    t = np.asarray(ts)[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    return t[keep], np.asarray(pos)[order][keep], np.asarray(quat)[order][keep]


def associate(a: np.ndarray, b: np.ndarray, max_difference: float = ASSOCIATION_TOLERANCE_S) -> list[tuple[int, int]]:
    """Pairs (i, j) of timestamps a[i], b[j] (both sorted) as TUM's associate.py makes
    them: every pair closer than max_difference, taken greedily from the closest, each
    index used once. Sorted by i."""
    cand = []
    for i, t in enumerate(a):
        lo, hi = np.searchsorted(b, t - max_difference), np.searchsorted(b, t + max_difference, side="right")
        cand += [(abs(t - b[j]), i, j) for j in range(lo, hi) if abs(t - b[j]) < max_difference]
    cand.sort()
    used_a, used_b, pairs = set(), set(), []
    for _, i, j in cand:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    return sorted(pairs)


def interpolate_poses(t: np.ndarray, gt_t: np.ndarray, gt_pos: np.ndarray, gt_quat: np.ndarray,
                      max_gap: float = ASSOCIATION_TOLERANCE_S) -> np.ndarray:
    """N x 4 x 4 cam_to_world at times t: position linear and rotation slerped between the
    ground-truth samples around each time; NaN where no sample lies within max_gap."""
    out = np.full((len(t), 4, 4), np.nan)
    if len(gt_t) == 0 or len(t) == 0:
        return out
    k = np.clip(np.searchsorted(gt_t, t), 1, len(gt_t) - 1) if len(gt_t) > 1 else np.zeros(len(t), int)
    near = np.minimum(np.abs(gt_t[k] - t), np.abs(gt_t[np.maximum(k - 1, 0)] - t))
    ok = near <= max_gap
    tc = np.clip(t[ok], gt_t[0], gt_t[-1])  # within max_gap of an end: that end's pose
    rots = Rotation.from_quat(gt_quat)
    if len(gt_t) > 1:
        R = Slerp(gt_t, rots)(tc).as_matrix()
        p = np.stack([np.interp(tc, gt_t, gt_pos[:, c]) for c in range(3)], axis=1)
    else:
        R, p = np.repeat(rots.as_matrix(), len(tc), axis=0), np.repeat(gt_pos, len(tc), axis=0)
    T = np.zeros((len(tc), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, p, 1.0
    out[ok] = T
    return out


def _span(t: np.ndarray) -> str:
    return f"t = {t[0]:.3f} .. {t[-1]:.3f} s, {len(t)} entries"


class TUMReader(Dataset):
    """TUM RGB-D sequences: one scene per folder holding rgb.txt."""

    reader = "TUMReader"

    default_name = "tum"
    default_split = ALL_SCENES  # one's own captures: every sequence under the root
    options = (ReaderOption("calibration", "FILE", "tum: camera calibration 'fx fy cx cy [k1 k2 p1 p2 [k3]]' in place "
                            "of TUM's freiburg1/2/3 calibration chosen by the sequence name"),)

    def __init__(self, root: str | Path, *, calibration: str | Path | None = None, **kwargs):
        self.calibration = None if calibration is None else read_calibration(calibration, self.reader)
        self._calibration_rel = None if calibration is None else str(calibration)
        super().__init__(root, **kwargs)

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        return find_capture_dirs(root, "rgb.txt", self.reader)

    def _camera(self, scene_id: str) -> tuple[np.ndarray, np.ndarray, str]:
        if self.calibration is not None:
            return self.calibration[0], self.calibration[1], f"--calibration {self._calibration_rel}"
        cam = camera_of_sequence(scene_id)
        if cam is None:
            raise DatasetError(f"{self.reader}: cannot tell the camera of sequence {scene_id} from its name (no "
                               "freiburg1/2/3 in it): give its calibration with --calibration FILE "
                               "('fx fy cx cy [k1 k2 p1 p2 [k3]]')")
        (fx, fy, cx, cy), dist = TUM_CAMERAS[cam]
        return pinhole_K(fx, fy, cx, cy), np.array(dist), f"TUM's {cam} calibration"

    def _read_scene(self, scene_id: str) -> SceneFiles:
        who, d = self.reader, self._dirs[scene_id]
        rgb_t, rgb_files = read_file_list(d / "rgb.txt", f"{scene_id}/rgb.txt", who)
        dep_t, dep_files = read_file_list(d / "depth.txt", f"{scene_id}/depth.txt", who)
        gt_t, gt_pos, gt_quat = read_trajectory(d / "groundtruth.txt", f"{scene_id}/groundtruth.txt", who)
        pairs = associate(rgb_t, dep_t)
        if not pairs:
            raise DatasetError(
                f"{who}: {scene_id}: no colour frame of rgb.txt ({_span(rgb_t)}) has a depth frame of depth.txt "
                f"({_span(dep_t)}) within {ASSOCIATION_TOLERANCE_S} s: the streams do not overlap"
            )
        ci, dj = np.array([i for i, _ in pairs]), np.array([j for _, j in pairs])
        poses = interpolate_poses(rgb_t[ci], gt_t, gt_pos, gt_quat)
        depth_poses = interpolate_poses(dep_t[dj], gt_t, gt_pos, gt_quat)  # each depth map at its own time
        posed = np.isfinite(poses).all(axis=(1, 2)) & np.isfinite(depth_poses).all(axis=(1, 2))
        poses[~posed] = np.nan  # a frame whose depth has no pose is dropped with the others
        if not posed.any():
            raise DatasetError(
                f"{who}: {scene_id}: no paired colour frame ({_span(rgb_t[ci])}) lies within "
                f"{ASSOCIATION_TOLERANCE_S} s of a pose of groundtruth.txt ({_span(gt_t)}): the streams do not overlap"
            )
        if not posed.all():
            warnings.warn(f"{who}: {scene_id}: {int((~posed).sum())} of {len(posed)} paired frames lie farther than "
                          f"{ASSOCIATION_TOLERANCE_S} s from every pose of groundtruth.txt; dropped",
                          DatasetWarning, stacklevel=3)
        ids = [rgb_files[i].rsplit("/", 1)[-1].rsplit(".", 1)[0] for i in ci]
        if len(set(ids)) != len(ids):
            ids = [f"{rgb_t[i]:.6f}" for i in ci]
        color_of = {fid: rgb_files[i] for fid, (i, _) in zip(ids, pairs)}
        depth_of = {fid: dep_files[j] for fid, (_, j) in zip(ids, pairs)}
        f0 = ids[0]
        color_hw = image_hw(d / color_of[f0], who, f"{scene_id}/{color_of[f0]}")
        depth_hw = image_hw(d / depth_of[f0], who, f"{scene_id}/{depth_of[f0]}")
        K_color, dist, source = self._camera(scene_id)
        check_intrinsics_fit(K_color, color_hw, who, source)
        K_depth = scale_intrinsics(K_color, color_hw, depth_hw)  # registered to the colour camera
        index = {fid: k for k, fid in enumerate(ids)}
        load_frame = partial(_load_frame, who=who, scene_id=scene_id, d=d, color_of=color_of, depth_of=depth_of,
                             index=index, poses=poses, depth_poses=depth_poses, color_hw=color_hw, depth_hw=depth_hw,
                             K_color=K_color, K_depth=K_depth, dist=dist)
        meta = {"calibration": source, "distortion": [float(x) for x in dist], "depth_units_per_m": DEPTH_UNITS_PER_M,
                "color_frames": len(rgb_t), "depth_frames": len(dep_t), "paired_frames": len(pairs),
                **stamp_offsets(rgb_t[ci], dep_t[dj]), "reference": "tsdf-fusion of sensor depth"}
        return SceneFiles(ids, poses, load_frame, depth_hw, color_hw, K_depth, K_color, load_gt_mesh=None, meta=meta)


def stamp_offsets(color_t: np.ndarray, depth_t: np.ndarray) -> dict:
    """What Scene.meta says of the paired frames' stamps: how far apart colour and depth are
    (median and largest, ms) and how the reader handles it."""
    ms = 1000 * np.abs(np.asarray(depth_t) - np.asarray(color_t))
    return {"color_depth_offset_ms": {"median": round(float(np.median(ms)), 1), "max": round(float(ms.max()), 1)},
            "depth_posing": "each depth map posed at its own timestamp (groundtruth.txt interpolated) and "
                            "reprojected into its colour frame's camera"}


def depth_in_color_camera(depth_m: np.ndarray, K_depth: np.ndarray, depth_to_world: np.ndarray,
                          color_to_world: np.ndarray) -> np.ndarray:
    """A depth map taken at pose depth_to_world, as the camera at color_to_world sees the
    same points (z-buffered splat, pixels left 0 where no point lands): the frame's one
    pose (Frame.cam_to_world) then holds for both images. Unchanged where the poses agree."""
    if np.allclose(depth_to_world, color_to_world, rtol=0.0, atol=1e-9):
        return depth_m
    from geometry.render import PointRenderer

    points = backproject_depth(depth_m, K_depth, depth_to_world)
    return PointRenderer(points).depth(K_depth, color_to_world, depth_m.shape)


def _load_frame(fid: str, *, who, scene_id, d, color_of, depth_of, index, poses, depth_poses, color_hw, depth_hw,
                K_color, K_depth, dist) -> Frame:
    """One paired, undistorted TUM frame, its depth moved to the colour frame's pose (a
    module-level function so that scenes pickle)."""
    if fid not in index:
        raise DatasetError(f"{who}: scene {scene_id} has no frame {fid!r}")
    crel, drel = f"{scene_id}/{color_of[fid]}", f"{scene_id}/{depth_of[fid]}"
    color = read_color(d / color_of[fid], who, crel)
    check_frame_hw(color, color_hw, who, crel, "colour")
    depth = read_raw_depth_png(d / depth_of[fid], who, drel, DEPTH_UNITS_PER_M)
    check_frame_hw(depth, depth_hw, who, drel, "depth")
    color = undistorter(K_color, dist, color_hw).color(color)
    depth = undistorter(K_depth, dist, depth_hw).depth(depth)
    k = index[fid]
    depth = depth_in_color_camera(depth, K_depth, depth_poses[k], poses[k])
    return Frame(fid, color, depth, K_color.copy(), K_depth.copy(), poses[k].copy())
