"""ScanNet `.sens` files read directly (`<root>/scans/<scene>/<scene>.sens`), no export.

Binary layout (ScanNet's SensReader/sensorData.h, little-endian), version 4:

    uint32 version (= 4); uint64 n; char[n] sensor name
    float32[16] intrinsic_color, extrinsic_color, intrinsic_depth, extrinsic_depth (row-major)
    int32 color compression (0 raw, 1 png, 2 jpeg); int32 depth compression (0 raw_ushort,
    1 zlib_ushort, 2 occi_ushort); uint32 color width, color height, depth width, depth height
    float32 depth shift (units per metre: 1000 = mm); uint64 number of frames
    per frame: float32[16] cam_to_world; uint64 timestamp color, timestamp depth,
               color bytes, depth bytes; then the color bytes, then the depth bytes
    (IMU frames follow; they are not read)

Frames are streamed: one pass over the frame headers (seeking past the image data)
indexes their offsets and poses; each frame is then read by one seek.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import BinaryIO

import numpy as np

from bench.datasets.base import Dataset, SceneFiles
from bench.datasets.files import (
    DatasetError, check_image_size, check_intrinsics_fit, depth_from_uint16, intrinsics_3x3, read_color, rigid_poses,
)
from bench.datasets.scannet import find_scene_dirs, gt_mesh_loader, meta_fields, read_scannet_meta
from geometry.types import Frame

SENS_VERSION = 4
COLOR_COMPRESSION = {0: "raw", 1: "png", 2: "jpeg"}
DEPTH_COMPRESSION = {0: "raw_ushort", 1: "zlib_ushort", 2: "occi_ushort"}
_FRAME_HEADER = struct.Struct("<16f4Q")  # pose, two timestamps, two byte counts


@dataclass
class SensHeader:
    """The .sens header. K's are 4x4 float64 as stored; hw are (H, W)."""

    sensor_name: str
    intrinsic_color: np.ndarray
    extrinsic_color: np.ndarray
    intrinsic_depth: np.ndarray
    extrinsic_depth: np.ndarray
    color_compression: str
    depth_compression: str
    color_hw: tuple[int, int]
    depth_hw: tuple[int, int]
    depth_shift: float
    n_frames: int
    frames_offset: int


class SensFile:
    """One .sens file: its header on open, a frame index on first use, frames by seek."""

    def __init__(self, path: str | Path, who: str = "ScanNetSensReader", rel: str | None = None):
        self.path = Path(path)
        self.who = who
        self.rel = rel or self.path.name
        self.size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            self.header = self._read_header(f)
        self._offsets: np.ndarray | None = None  # N x 3: color offset, color bytes, depth bytes
        self._poses: np.ndarray | None = None

    def _take(self, f: BinaryIO, n: int, what: str) -> bytes:
        b = f.read(n)
        if len(b) != n:
            raise DatasetError(f"{self.who}: {self.rel} is truncated while reading {what} (at byte {f.tell()})")
        return b

    def _read_header(self, f: BinaryIO) -> SensHeader:
        (version,) = struct.unpack("<I", self._take(f, 4, "the version"))
        if version != SENS_VERSION:
            raise DatasetError(f"{self.who}: {self.rel} has .sens version {version}, expected {SENS_VERSION}")
        (n,) = struct.unpack("<Q", self._take(f, 8, "the sensor name length"))
        if n > 4096:
            raise DatasetError(f"{self.who}: {self.rel} has a sensor name of {n} bytes: not a .sens file?")
        name = self._take(f, n, "the sensor name").decode("utf-8", errors="replace")
        mats = np.frombuffer(self._take(f, 4 * 64, "the calibration"), dtype="<f4").astype(np.float64)
        mats = mats.reshape(4, 4, 4)
        ctype, dtype, cw, ch, dw, dh, shift, nframes = struct.unpack("<2i4IfQ", self._take(f, 36, "the image format"))
        if ctype not in COLOR_COMPRESSION or dtype not in DEPTH_COMPRESSION:
            raise DatasetError(f"{self.who}: {self.rel} has unknown compression types (colour {ctype}, depth {dtype})")
        if not shift > 0:
            raise DatasetError(f"{self.who}: {self.rel} has depth shift {shift}, expected > 0 (1000 = mm)")
        check_image_size((ch, cw), self.who, f"{self.rel} (header)", "colour")
        check_image_size((dh, dw), self.who, f"{self.rel} (header)", "depth")
        # each frame takes at least its header's bytes: a count beyond that is a corrupt header
        at_most = max(self.size - f.tell(), 0) // _FRAME_HEADER.size
        if nframes > at_most:
            raise DatasetError(
                f"{self.who}: {self.rel} has a header claiming {nframes} frames, but its {self.size} bytes "
                f"hold at most {at_most}: a corrupt or truncated .sens file"
            )
        return SensHeader(name, mats[0], mats[1], mats[2], mats[3], COLOR_COMPRESSION[ctype],
                          DEPTH_COMPRESSION[dtype], (ch, cw), (dh, dw), float(shift), int(nframes), f.tell())

    def _index(self) -> None:
        """One pass over the frame headers, seeking past the image data."""
        n = self.header.n_frames
        poses = np.empty((n, 4, 4), dtype=np.float64)
        offsets = np.empty((n, 3), dtype=np.int64)
        with open(self.path, "rb") as f:
            f.seek(self.header.frames_offset)
            pos = self.header.frames_offset
            for i in range(n):
                b = f.read(_FRAME_HEADER.size)
                if len(b) != _FRAME_HEADER.size:
                    raise DatasetError(f"{self.who}: {self.rel} is truncated at frame {i} of {n}")
                vals = _FRAME_HEADER.unpack(b)
                poses[i] = np.array(vals[:16], dtype=np.float64).reshape(4, 4)
                csize, dsize = vals[18], vals[19]
                pos += _FRAME_HEADER.size
                if pos + csize + dsize > self.size:
                    raise DatasetError(f"{self.who}: {self.rel} is truncated at frame {i} of {n}")
                offsets[i] = (pos, csize, dsize)
                pos += csize + dsize
                f.seek(pos)
        self._poses, self._offsets = poses, offsets

    @property
    def poses(self) -> np.ndarray:
        """N x 4 x 4 float64 cam_to_world of every frame (non-finite where tracking was lost)."""
        if self._poses is None:
            self._index()
        return self._poses

    def read_frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(color H x W x 3 uint8, depth h x w float32 metres) of frame i."""
        if self._offsets is None:
            self._index()
        if not 0 <= i < len(self._offsets):
            raise DatasetError(f"{self.who}: {self.rel} has no frame {i} ({len(self._offsets)} frames)")
        off, csize, dsize = (int(x) for x in self._offsets[i])
        with open(self.path, "rb") as f:
            f.seek(off)
            cbytes = self._take(f, csize, f"frame {i} colour")
            dbytes = self._take(f, dsize, f"frame {i} depth")
        return self._decode_color(i, cbytes), self._decode_depth(i, dbytes)

    def _decode_color(self, i: int, data: bytes) -> np.ndarray:
        h, w = self.header.color_hw
        what = f"{self.rel} frame {i} colour"
        if self.header.color_compression == "raw":
            if len(data) != h * w * 3:
                raise DatasetError(f"{self.who}: {what} has {len(data)} bytes, expected {h * w * 3} (raw {h}x{w}x3)")
            return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3).copy()
        color = read_color(None, self.who, what, data=data)
        if color.shape[:2] != (h, w):
            raise DatasetError(f"{self.who}: {what} is {color.shape[0]}x{color.shape[1]}, the header says {h}x{w}")
        return color

    def _decode_depth(self, i: int, data: bytes) -> np.ndarray:
        h, w = self.header.depth_hw
        what = f"{self.rel} frame {i} depth"
        kind = self.header.depth_compression
        if kind == "occi_ushort":
            raise DatasetError(f"{self.who}: {what} uses occi compression, which is not supported (zlib or raw)")
        if kind == "zlib_ushort":
            try:
                data = zlib.decompress(data)
            except zlib.error as e:
                raise DatasetError(f"{self.who}: {what} is not valid zlib data ({e})") from None
        if len(data) != h * w * 2:
            raise DatasetError(f"{self.who}: {what} has {len(data)} bytes, expected {h * w * 2} (uint16 {h}x{w})")
        raw = np.frombuffer(data, dtype="<u2").reshape(h, w)
        return depth_from_uint16(raw, self.header.depth_shift)


class ScanNetSensReader(Dataset):
    """ScanNet scenes straight from their .sens recordings."""

    reader = "ScanNetSensReader"

    default_name = "scannet-sens"
    world_up = (0.0, 0.0, 1.0)  # as ScanNetReader

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        found, where = find_scene_dirs(root, lambda d: (d / f"{d.name}.sens").is_file(), self.reader)
        return found, where + " (scene folders holding <scene>.sens)"

    def _read_scene(self, scene_id: str) -> SceneFiles:
        who, d = self.reader, self._dirs[scene_id]
        sens = SensFile(d / f"{scene_id}.sens", who, f"{scene_id}/{scene_id}.sens")
        h = sens.header
        if h.n_frames == 0:
            raise DatasetError(f"{who}: scene {scene_id} is empty: {scene_id}/{scene_id}.sens holds no frames")
        K_color = intrinsics_3x3(h.intrinsic_color, who, f"{sens.rel} (colour intrinsics)")
        K_depth = intrinsics_3x3(h.intrinsic_depth, who, f"{sens.rel} (depth intrinsics)")
        check_intrinsics_fit(K_color, h.color_hw, who, f"{sens.rel} (colour intrinsics)")
        check_intrinsics_fit(K_depth, h.depth_hw, who, f"{sens.rel} (depth intrinsics)")
        poses = rigid_poses(sens.poses, [f"{sens.rel} (pose of frame {i})" for i in range(h.n_frames)], who)
        ids = [str(i) for i in range(h.n_frames)]

        load_frame = partial(_load_frame, who=who, scene_id=scene_id, sens=sens, poses=poses,
                             K_color=K_color, K_depth=K_depth)

        meta = meta_fields(read_scannet_meta(d / f"{scene_id}.txt"))
        meta.update(sensor_name=h.sensor_name, depth_shift=h.depth_shift)
        return SceneFiles(ids, poses, load_frame, h.depth_hw, h.color_hw, K_depth, K_color,
                          load_gt_mesh=gt_mesh_loader(d, scene_id, who), meta=meta)


def _load_frame(fid: str, *, who, scene_id, sens: SensFile, poses, K_color, K_depth) -> Frame:
    """One .sens frame (a module-level function so that scenes pickle to workers)."""
    if not fid.isdigit() or int(fid) >= sens.header.n_frames:
        raise DatasetError(f"{who}: scene {scene_id} has no frame {fid!r}")
    color, depth = sens.read_frame(int(fid))
    return Frame(fid, color, depth, K_color, K_depth, poses[int(fid)].copy())
