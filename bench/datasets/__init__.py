"""Dataset readers: each dataset layout to `geometry.types.Scene`s with lazy frames.

    ds = open_dataset("scannet", root="/data/scannet", split="test", stride=10)
    for scene in ds: ...          # Scene: frame_ids, poses, load_frame(fid) -> Frame, ...
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from bench.datasets.base import (
    SCANNET_KEY_FRAMES,
    Dataset,
    DatasetWarning,
    KeyFrameRule,
    SceneFiles,
    describe_key_frames,
    parse_key_frames,
    safe_scene_name,
)
from bench.datasets.files import DatasetError
from bench.datasets.nerfstudio import NerfstudioReader
from bench.datasets.scannet import ScanNetReader
from bench.datasets.scannet_sens import ScanNetSensReader, SensFile
from bench.datasets.sevenscenes import SevenScenesReader
from bench.datasets.splits import ALL_SCENES, read_scene_list, resolve_split
from bench.datasets.tum import TUMReader

DATASET_NAMES = ("synthetic", "scannet", "scannet-sens", "7scenes", "tum", "nerfstudio")

_READERS = {"scannet": ScanNetReader, "scannet-sens": ScanNetSensReader, "7scenes": SevenScenesReader,
            "tum": TUMReader, "nerfstudio": NerfstudioReader}
# options only some readers take: --calibration (TUM), --depth-unit and --gt-mesh (nerfstudio)
READER_OPTIONS = {"tum": ("calibration",), "nerfstudio": ("depth_unit", "gt_mesh")}
SYNTHETIC_DEFAULT_SPLIT = "test"
CAPTURES = ("tum", "nerfstudio")  # a root of one's own captures: no named splits, every scene by default


def default_split(name: str) -> str:
    """The split `run` reads when none is given: `test` of the benchmarks, every scene of one's own captures."""
    return ALL_SCENES if name in CAPTURES else "test"


def default_key_frames(name: str) -> KeyFrameRule | None:
    """The key-frame rule a dataset is read with unless `--key-frames` says otherwise: the
    ScanNet rule for every real dataset; none for the synthetic rooms, whose generator
    already selects its frames by that rule from a dense path (docs/synthetic.md)."""
    return None if name == "synthetic" else SCANNET_KEY_FRAMES


def open_dataset(name: str, root: str | Path | None = None, split: str | None = None,
                 scenes: Sequence[str] | None = None, stride: int = 1,
                 data_dir: str | Path | None = None, max_frames: int | None = None, missing: str = "error",
                 key_frames: KeyFrameRule | None | str = None, **kwargs) -> Dataset:
    """The dataset `name` (one of DATASET_NAMES) at `root`.

    split: a known split name (ScanNet train/val/test; 7-Scenes test = DVMVS's 13
    sequences; synthetic: `<root>/splits/<split>.txt`), `all` (every scene under the
    root) or the path of a scene list; missing: "error" (default) or "warn": scenes of a
    partly downloaded split are one DatasetWarning and the present ones are read;
    scenes: names that select (or narrow the split to) some scenes; stride: every
    stride-th frame of each recording; key_frames: (metres, degrees) keeps a frame once the
    camera moved or turned that much since the last kept one (after the stride), None
    (default) keeps every frame, "default" the dataset's own rule as the harness applies
    it (`default_key_frames`), "0.1,15" / "all" as `--key-frames` spells them; max_frames: at most
    this many frames per scene (after the key-frame selection).
    synthetic: without `root`, the built-in benchmark under `data_dir` is generated on
    first use (`bench.synthetic.ensure_split`; extra kwargs such as `quick` go to it).
    Other kwargs are reader options (READER_OPTIONS; None = not given): tum
    `calibration` (a file `fx fy cx cy [k1 k2 p1 p2 [k3]]`), nerfstudio `depth_unit`
    (mm, cm, m or metres per unit) and `gt_mesh` (a mesh file).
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
        ds = ScanNetReader(root, split=split, scenes=scenes, stride=stride, max_frames=max_frames, name="synthetic",
                           missing=missing)
    else:
        options = {k: v for k, v in kwargs.items() if v is not None}
        unknown = sorted(set(options) - set(READER_OPTIONS.get(name, ())))
        if unknown:
            flag = lambda k: "--" + k.replace("_", "-")  # noqa: E731
            flags = ", ".join(flag(k) for k in unknown)
            takers = "; ".join(f"{d}: {', '.join(flag(k) for k in o)}" for d, o in READER_OPTIONS.items())
            raise DatasetError(f"dataset {name!r} takes no {flags} (reader options: {takers})")
        if root is None:
            raise DatasetError(f"dataset {name!r} needs a root folder (--root DIR)")
        ds = _READERS[name](root, split=split, scenes=scenes, stride=stride, max_frames=max_frames, missing=missing,
                            **options)
    if isinstance(key_frames, str):
        key_frames = default_key_frames(name) if key_frames == "default" else parse_key_frames(key_frames)
    ds.key_frames = None if key_frames is None else (float(key_frames[0]), float(key_frames[1]))
    return ds


__all__ = [
    "CAPTURES", "DATASET_NAMES", "Dataset", "DatasetError", "DatasetWarning", "KeyFrameRule", "NerfstudioReader",
    "READER_OPTIONS", "SceneFiles", "ScanNetReader", "ScanNetSensReader", "SensFile", "SevenScenesReader", "TUMReader",
    "default_key_frames", "default_split", "describe_key_frames", "open_dataset", "parse_key_frames",
    "read_scene_list", "resolve_split", "safe_scene_name",
]
