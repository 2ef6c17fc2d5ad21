"""ScanNet .sens reader on a tiny recording written here, byte by byte, in the layout of
ScanNet's SensReader (sensorData.h / SensorData.py): version 4, sensor name, four 4x4
float matrices, compression types, sizes, depth shift, frames (pose, timestamps, sizes,
JPEG colour, zlib uint16 depth)."""
from __future__ import annotations

import io
import struct
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.datasets import DatasetError, DatasetWarning, SensFile, open_dataset

COLOR_HW, DEPTH_HW = (24, 32), (12, 16)
K_COLOR = np.array([[29.0, 0, 15.5, 0], [0, 29.5, 11.25, 0], [0, 0, 1, 0], [0, 0, 0, 1]], np.float32)
K_DEPTH = np.array([[14.5, 0, 7.75, 0], [0, 14.25, 5.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]], np.float32)


def _frame_data(i: int, rng) -> tuple[np.ndarray, bytes, np.ndarray, np.ndarray]:
    color = rng.integers(0, 255, (*COLOR_HW, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(color).save(buf, format="JPEG", quality=90)
    depth = rng.integers(300, 6000, DEPTH_HW).astype(np.uint16)
    depth[0, :5] = 0  # holes
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 3] = [0.25 * i, 1.5, -0.125 * i]
    return color, buf.getvalue(), depth, pose


def write_sens(path: Path, n: int = 4, bad: int | None = 2, depth_shift: float = 1000.0, version: int = 4,
               seed: int = 0) -> list[dict]:
    """Write a .sens file; return what each frame holds (JPEG bytes, raw depth, pose)."""
    rng = np.random.default_rng(seed)
    frames = []
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(struct.pack("<I", version))
        name = b"StructureSensor"
        f.write(struct.pack("<Q", len(name)) + name)
        for M in (K_COLOR, np.eye(4, dtype=np.float32), K_DEPTH, np.eye(4, dtype=np.float32)):
            f.write(M.astype("<f4").tobytes())  # row-major, as mat4f
        f.write(struct.pack("<ii", 2, 1))  # jpeg colour, zlib_ushort depth
        f.write(struct.pack("<IIII", COLOR_HW[1], COLOR_HW[0], DEPTH_HW[1], DEPTH_HW[0]))
        f.write(struct.pack("<f", depth_shift))
        f.write(struct.pack("<Q", n))
        for i in range(n):
            _, jpeg, depth, pose = _frame_data(i, rng)
            if i == bad:
                pose = np.full((4, 4), -np.inf, np.float32)  # as ScanNet marks lost tracking
            zdepth = zlib.compress(depth.astype("<u2").tobytes())
            f.write(pose.astype("<f4").tobytes())
            f.write(struct.pack("<QQQQ", 1000 * i, 1000 * i + 7, len(jpeg), len(zdepth)))
            f.write(jpeg)
            f.write(zdepth)
            frames.append({"jpeg": jpeg, "depth": depth, "pose": pose})
        f.write(struct.pack("<Q", 0))  # no IMU frames
    return frames


@pytest.fixture
def sens_root(tmp_path):
    frames = write_sens(tmp_path / "scans" / "scene0001_00" / "scene0001_00.sens")
    return tmp_path, frames


def test_sens_frames_read_back_exactly(sens_root):
    root, frames = sens_root
    ds = open_dataset("scannet-sens", root)
    assert ds.name == "scannet-sens" and ds.scene_names == ["scene0001_00"]
    with pytest.warns(DatasetWarning, match="scene0001_00: dropped 1 of 4"):
        scene = ds.load_scene("scene0001_00")
    assert scene.frame_ids == ["0", "1", "3"]
    assert scene.color_hw == COLOR_HW and scene.depth_hw == DEPTH_HW
    np.testing.assert_array_equal(scene.K_color, K_COLOR[:3, :3])
    np.testing.assert_array_equal(scene.K_depth, K_DEPTH[:3, :3])
    for fid in scene.frame_ids:
        fr, want = scene.load_frame(fid), frames[int(fid)]
        # the colour is the JPEG stored, decoded; depth is uint16 / depth shift, holes 0
        np.testing.assert_array_equal(fr.color, np.asarray(Image.open(io.BytesIO(want["jpeg"])).convert("RGB")))
        assert fr.depth.dtype == np.float32 and fr.depth.shape == DEPTH_HW
        np.testing.assert_array_equal(fr.depth, want["depth"].astype(np.float32) / np.float32(1000.0))
        assert (fr.depth[0, :5] == 0).all()
        np.testing.assert_array_equal(fr.cam_to_world, want["pose"].astype(np.float64))
    assert scene.meta["sensor_name"] == "StructureSensor"


def test_depth_shift_from_the_header_is_applied(tmp_path):
    frames = write_sens(tmp_path / "scans" / "scene0002_00" / "scene0002_00.sens", n=2, bad=None, depth_shift=4000.0)
    f = open_dataset("scannet-sens", tmp_path).load_scene("scene0002_00").load_frame("1")
    np.testing.assert_allclose(f.depth, frames[1]["depth"] / 4000.0, rtol=1e-6)


def test_frames_are_indexed_by_offset_and_read_in_any_order(sens_root):
    root, frames = sens_root
    sens = SensFile(root / "scans" / "scene0001_00" / "scene0001_00.sens")
    assert sens.header.n_frames == 4 and sens.header.depth_shift == 1000.0
    assert sens.header.color_compression == "jpeg" and sens.header.depth_compression == "zlib_ushort"
    for i in (3, 0, 1):
        _, depth = sens.read_frame(i)
        np.testing.assert_array_equal(depth, frames[i]["depth"].astype(np.float32) / np.float32(1000.0))
    assert not np.isfinite(sens.poses[2]).any() and np.isfinite(sens.poses[[0, 1, 3]]).all()


def test_a_truncated_sens_file_names_the_file_and_the_frame(tmp_path):
    p = tmp_path / "scans" / "scene0003_00" / "scene0003_00.sens"
    write_sens(p, n=3, bad=None)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 200])
    with pytest.raises(DatasetError, match=r"scene0003_00/scene0003_00.sens is truncated at frame 2 of 3"):
        open_dataset("scannet-sens", tmp_path).load_scene("scene0003_00")


def test_a_sens_file_of_another_version_is_rejected(tmp_path):
    write_sens(tmp_path / "scans" / "scene0004_00" / "scene0004_00.sens", n=1, bad=None, version=3)
    with pytest.raises(DatasetError, match=r"scene0004_00.sens has .sens version 3, expected 4"):
        open_dataset("scannet-sens", tmp_path).load_scene("scene0004_00")


def test_an_empty_recording_is_an_error(tmp_path):
    write_sens(tmp_path / "scans" / "scene0005_00" / "scene0005_00.sens", n=0, bad=None)
    with pytest.raises(DatasetError, match=r"scene scene0005_00 is empty"):
        open_dataset("scannet-sens", tmp_path).load_scene("scene0005_00")


def test_corrupt_depth_names_the_frame(tmp_path):
    p = tmp_path / "scans" / "scene0006_00" / "scene0006_00.sens"
    write_sens(p, n=2, bad=None)
    data = bytearray(p.read_bytes())
    data[-30:-10] = b"\x00" * 20  # inside frame 1's zlib stream
    p.write_bytes(bytes(data))
    scene = open_dataset("scannet-sens", tmp_path).load_scene("scene0006_00")
    scene.load_frame("0")
    with pytest.raises(DatasetError, match=r"scene0006_00.sens frame 1 depth"):
        scene.load_frame("1")


def test_sens_and_split_selection(tmp_path):
    write_sens(tmp_path / "scans_test" / "scene0707_00" / "scene0707_00.sens", n=2, bad=None)
    ds = open_dataset("scannet-sens", tmp_path, split="test", scenes=["scene0707_00"], max_frames=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ds.load_scene("scene0707_00").frame_ids == ["0"]


def test_sens_scenes_pickle_for_data_loader_workers(sens_root):
    import pickle

    root, frames = sens_root
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DatasetWarning)
        scene = pickle.loads(pickle.dumps(open_dataset("scannet-sens", root).load_scene("scene0001_00")))
    np.testing.assert_array_equal(scene.load_frame("3").depth, frames[3]["depth"].astype(np.float32) / np.float32(1000.0))


# byte offsets in write_sens's header: version, name length, name, 4 matrices, 2 compression types
_SIZES_AT = 4 + 8 + len(b"StructureSensor") + 4 * 64 + 8  # colour w, h, depth w, h (uint32)
_NFRAMES_AT = _SIZES_AT + 16 + 4  # after the sizes and the depth shift (uint64)


def _patch(path: Path, offset: int, fmt: str, value) -> None:
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("offset, fmt, value, match", [
    # a header claiming 2**40 frames is one clear error
    (_NFRAMES_AT, "<Q", 2**40, r"scene0008_00/scene0008_00.sens has a header claiming 1099511627776 "
                               r"frames, but its \d+ bytes hold at most \d+"),
    # a header with depth height 0 names the file
    (_SIZES_AT + 12, "<I", 0, r"scene0008_00.sens \(header\) gives depth images of 0x16 \(HxW\)"),
    # depth intrinsics with cx = -5000 (intrinsic_depth[0, 2], the third matrix, row-major) name the file
    (_SIZES_AT - 8 - 2 * 64 + 4 * 2, "<f", -5000.0,
     r"scene0008_00.sens \(depth intrinsics\) puts the principal point at \(cx, cy\) = \(-5000, 5.5\)"),
], ids=["frames-2**40", "depth-height-0", "depth-cx-minus-5000"])
def test_a_corrupt_header_field_is_one_clear_error_that_names_the_file(tmp_path, offset, fmt, value, match):
    p = tmp_path / "scans" / "scene0008_00" / "scene0008_00.sens"
    write_sens(p, n=2, bad=None)
    _patch(p, offset, fmt, value)
    with pytest.raises(DatasetError, match=match):
        open_dataset("scannet-sens", tmp_path).load_scene("scene0008_00")


def test_a_non_rigid_pose_names_the_file_and_the_frame(tmp_path):
    p = tmp_path / "scans" / "scene0011_00" / "scene0011_00.sens"
    write_sens(p, n=3, bad=None)
    frames_at = _NFRAMES_AT + 8
    assert SensFile(p).header.frames_offset == frames_at  # frame 0's pose comes first
    data = bytearray(p.read_bytes())
    data[frames_at: frames_at + 64] = np.zeros(16, "<f4").tobytes()  # an all-zero pose
    p.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"scene0011_00.sens \(pose of frame 0\) is not a rigid camera pose: "
                                           r"its rotation is all zero"):
        open_dataset("scannet-sens", tmp_path).load_scene("scene0011_00")
