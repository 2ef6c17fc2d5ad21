"""Dataset readers: each dataset layout to `geometry.types.Scene`s with lazy frames.

    ds = open_dataset("scannet", root="/data/scannet", split="test", stride=10)
    for scene in ds: ...          # Scene: frame_ids, poses, load_frame(fid) -> Frame, ...
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from bench.datasets.base import Dataset, DatasetWarning, SceneFiles, safe_scene_name
from bench.datasets.files import DatasetError
from bench.datasets.scannet import ScanNetReader
from bench.datasets.scannet_sens import ScanNetSensReader, SensFile
from bench.datasets.sevenscenes import SevenScenesReader
from bench.datasets.splits import read_scene_list, resolve_split

DATASET_NAMES = ("synthetic", "scannet", "scannet-sens", "7scenes")

_READERS = {"scannet": ScanNetReader, "scannet-sens": ScanNetSensReader, "7scenes": SevenScenesReader}
SYNTHETIC_DEFAULT_SPLIT = "test"


def open_dataset(name: str, root: str | Path | None = None, split: str | None = None,
                 scenes: Sequence[str] | None = None, stride: int = 1,
                 data_dir: str | Path | None = None, max_frames: int | None = None, missing: str = "error",
                 **kwargs) -> Dataset:
    """The dataset `name` (one of DATASET_NAMES) at `root`.

    split: a known split name (ScanNet train/val/test; 7-Scenes test = DVMVS's 13
    sequences; synthetic: `<root>/splits/<split>.txt`), `all` (every scene under the
    root) or the path of a scene list; missing: "error" (default) or "warn": scenes of a
    partly downloaded split are one DatasetWarning and the present ones are read;
    scenes: names that select (or narrow the split to) some scenes; stride: every
    stride-th frame of each recording; max_frames: at most this many frames per scene.
    synthetic: without `root`, the built-in benchmark under `data_dir` is generated on
    first use (`bench.synthetic.ensure_split`; extra kwargs such as `quick` go to it).
    """
    if name not in DATASET_NAMES:
        raise DatasetError(f"unknown dataset {name!r}; known: {', '.join(DATASET_NAMES)}")
    if name == "synthetic":
        if root is None:
            split = split or SYNTHETIC_DEFAULT_SPLIT
            try:
                from bench.synthetic import ensure_split
            except ImportError as e:
                raise DatasetError(f"the synthetic benchmark generator is not available ({e}); pass --root") from None
            root = ensure_split(split, data_dir=data_dir, **kwargs)
        return ScanNetReader(root, split=split, scenes=scenes, stride=stride, max_frames=max_frames, name="synthetic",
                             missing=missing)
    if kwargs:
        raise TypeError(f"open_dataset({name!r}) got unexpected arguments {sorted(kwargs)}")
    if root is None:
        raise DatasetError(f"dataset {name!r} needs a root folder (--root DIR)")
    return _READERS[name](root, split=split, scenes=scenes, stride=stride, max_frames=max_frames, missing=missing)


__all__ = [
    "DATASET_NAMES", "Dataset", "DatasetError", "DatasetWarning", "SceneFiles", "ScanNetReader",
    "ScanNetSensReader", "SensFile", "SevenScenesReader", "open_dataset", "read_scene_list",
    "resolve_split", "safe_scene_name",
]
