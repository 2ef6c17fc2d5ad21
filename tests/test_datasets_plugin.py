"""A dataset reader from outside the package, found through the `reconbench.datasets`
entry-point group as a third party's installed distribution would be: a module and a
dist-info folder with entry_points.txt on sys.path, nothing of ours patched."""
from __future__ import annotations

import json
import sys
import textwrap

import numpy as np
import pytest

READER = '''
from pathlib import Path

import numpy as np

from bench.datasets.base import Dataset, ReaderOption, SceneFiles
from geometry.types import Frame

HW = (12, 16)
K = np.array([[20.0, 0, 8], [0, 20.0, 6], [0, 0, 1]])


class FlatlandReader(Dataset):
    """Scenes as folders holding positions.txt (one camera centre a line, looking down +z
    at a wall at --wall-depth metres)."""

    reader = "FlatlandReader"
    default_split = "all"
    options = (ReaderOption("wall_depth", "METRES", "flatland: the wall's distance"),)

    def __init__(self, root, *, wall_depth=None, **kwargs):
        self.wall_depth = 2.0 if wall_depth is None else float(wall_depth)
        super().__init__(root, **kwargs)

    def _find_scenes(self, root):
        found = {d.name: d for d in sorted(Path(root).iterdir()) if (d / "positions.txt").is_file()}
        return found, f"{root} (folders holding positions.txt)"

    def _read_scene(self, scene_id):
        centres = np.loadtxt(self._dirs[scene_id] / "positions.txt", ndmin=2)
        poses = np.tile(np.eye(4), (len(centres), 1, 1))
        poses[:, :3, 3] = centres
        ids = [str(i) for i in range(len(centres))]
        depth = self.wall_depth

        def load(fid):
            T = poses[int(fid)]
            return Frame(fid, np.zeros((*HW, 3), np.uint8), np.full(HW, depth - T[2, 3], np.float32), K, K, T)

        return SceneFiles(ids, poses, load, HW, HW, K, K, meta={"wall_depth": depth})
'''


@pytest.fixture
def flatland(tmp_path, monkeypatch):
    """A distribution `flatland-reader` on sys.path registering dataset `flatland`; a root of two scenes."""
    site = tmp_path / "site"
    (site / "flatland_reader-0.1.dist-info").mkdir(parents=True)
    (site / "flatland_reader.py").write_text(textwrap.dedent(READER))
    (site / "flatland_reader-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: flatland-reader\nVersion: 0.1\n")
    (site / "flatland_reader-0.1.dist-info" / "entry_points.txt").write_text(
        "[reconbench.datasets]\nflatland = flatland_reader:FlatlandReader\n")
    monkeypatch.syspath_prepend(str(site))
    root = tmp_path / "root"
    for name, n in (("hall", 5), ("yard", 3)):
        (root / name).mkdir(parents=True)
        (root / name / "positions.txt").write_text("".join(f"{0.2 * i} 0 0\n" for i in range(n)))
    yield root
    sys.modules.pop("flatland_reader", None)  # the next test's sys.path may not hold it


def test_a_reader_from_outside_the_package_is_registered_and_read_by_the_base_class(flatland):
    from bench.datasets import dataset_names, default_split, open_dataset

    assert "flatland" in dataset_names() and "scannet" in dataset_names()
    assert default_split("flatland") == "all"
    ds = open_dataset("flatland", flatland, scenes=["yard"], wall_depth=3.0, key_frames="default")
    assert ds.scene_names == ["yard"] and ds.name == "flatland"
    scene = ds.load_scene("yard")
    assert len(scene) == 3  # 0.2 m apart: every frame a key frame under the ScanNet rule
    assert float(scene.frame(2).depth[0, 0]) == pytest.approx(3.0)
    with pytest.raises(Exception, match="calibration"):
        open_dataset("flatland", flatland, calibration="cam.txt")  # another reader's option: refused


def test_its_option_is_a_flag_of_the_command_line(flatland, capsys):
    from bench.cli import main

    assert main(["info", "--dataset", "flatland", "--root", str(flatland), "--wall-depth", "2.5", "--json"]) == 0
    scenes = json.loads(capsys.readouterr().out)["scenes"]
    assert [s["scene"] for s in scenes] == ["hall", "yard"]
    assert [s["frames"] for s in scenes] == [5, 3]
    assert scenes[0]["meta"]["wall_depth"] == 2.5
    assert np.isclose(scenes[0]["path_length_m"], 0.8)
