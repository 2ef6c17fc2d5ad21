"""geometry.files.atomic_write: the one way a file of reconbench reaches the disk."""
import os
import stat

import pytest

from geometry.files import FILE_MODE, atomic_write, atomic_write_text


def _mode(p) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


def test_a_written_file_has_the_mode_of_a_plain_open_and_no_temp_file_is_left(tmp_path):
    plain = tmp_path / "plain.txt"
    with open(plain, "w") as f:
        f.write("x")
    p = atomic_write_text(tmp_path / "sub" / "a.txt", "hello")
    assert p.read_text() == "hello" and _mode(p) == _mode(plain) == FILE_MODE
    assert sorted(os.listdir(p.parent)) == ["a.txt"]


def test_a_failing_write_keeps_the_old_file_and_removes_its_temp_file(tmp_path):
    p = atomic_write_text(tmp_path / "a.txt", "old")

    def boom(f):
        f.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(p, boom)
    assert p.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]


def test_checkpoints_tsdfs_and_dense_maps_share_the_mode(tmp_path):
    import numpy as np
    import torch

    from geometry.types import TSDFVolume
    from methods.checkpoint import load_checkpoint, save_checkpoint
    from methods.colmap.io import read_dense_map, write_dense_map

    ck = save_checkpoint(tmp_path / "c.pt", task="t", config={"a": 1}, model={"w": torch.ones(2)})
    assert load_checkpoint(ck, task="t")["config"] == {"a": 1}
    vol = TSDFVolume(np.zeros(3), 0.04, np.ones((2, 2, 2), np.float32), np.ones((2, 2, 2), np.float32))
    vol.save(tmp_path / "v.npz")
    np.testing.assert_array_equal(TSDFVolume.load(tmp_path / "v.npz").tsdf, vol.tsdf)
    write_dense_map(tmp_path / "d.bin", np.full((3, 4), 2.0, np.float32))
    assert read_dense_map(tmp_path / "d.bin").shape == (3, 4)
    for name in ("c.pt", "v.npz", "d.bin"):
        assert _mode(tmp_path / name) == FILE_MODE, name
