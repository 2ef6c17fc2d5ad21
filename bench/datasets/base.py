"""One generic dataset base; each reader only lists scenes and reads one scene's files.

A reader implements `_find_scenes(root)` (scene id -> folder) and `_read_scene(scene_id)
-> SceneFiles` (every frame of the recording, poses eager, frames lazy). The base resolves
the root, the split and the scenes asked for, applies the frame stride, drops frames
whose pose has a non-finite entry (one warning per scene), keeps the key frames
(`key_frames`: a new frame once the camera moved so many metres or turned so many
degrees, as Atlas and NeuralRecon select ScanNet's), applies `max_frames`, checks the
reader's claim of the world's up against the cameras (`decide_up`; `--up` forces one),
and builds the `geometry.types.Scene` that methods receive.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from bench.datasets.files import DatasetError
from geometry.frame_selection import path_stats, select_key_frames
from geometry.upright import UP_DISAGREEMENT_DEG, checked_up, estimate_up
from geometry.types import Frame, Scene

KeyFrameRule = tuple[float, float]  # (metres, degrees)
SCANNET_KEY_FRAMES: KeyFrameRule = (0.1, 15.0)  # Atlas's and NeuralRecon's rule for ScanNet


def parse_key_frames(text: str | None) -> KeyFrameRule | None:
    """`--key-frames`: "0.1,15" (metres, degrees) -> (0.1, 15.0); "all" -> None (every frame
    after the stride). Raises DatasetError on anything else."""
    if text is None or str(text).strip().lower() == "all":
        return None
    parts = str(text).split(",")
    try:
        rule = tuple(float(p) for p in parts)
    except ValueError:
        rule = ()
    if len(rule) != 2 or not all(np.isfinite(rule)) or rule[0] < 0 or rule[1] < 0 or rule == (0.0, 0.0):
        raise DatasetError(f"--key-frames takes METRES,DEGREES (e.g. 0.1,15) or 'all', got {text!r}")
    return rule


def describe_key_frames(rule: KeyFrameRule | None) -> str:
    """How a table names the rule: "key frames 0.1 m / 15 deg" or "all frames"."""
    return "all frames" if rule is None else f"key frames {rule[0]:g} m / {rule[1]:g} deg"


def describe_frames(stride: int, rule: KeyFrameRule | None) -> str:
    """The whole frame selection as rows and table titles name it: "key frames 0.1 m / 15
    deg", "all frames", with ", stride 5" when the stride is not 1."""
    return describe_key_frames(rule) + (f", stride {stride}" if stride and stride > 1 else "")


# `--up`: the world's up forced (a 3-vector), or "cameras": estimated from the poses
UP_CHOICES: dict[str, tuple[float, float, float] | None] = {
    "z": (0.0, 0.0, 1.0), "y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0), "cameras": None,
}


def parse_up(text: str | None) -> str | None:
    """`--up`: None (check the reader's claim against the cameras) or one of UP_CHOICES."""
    if text is None or text in UP_CHOICES:
        return text
    raise DatasetError(f"--up takes one of {', '.join(UP_CHOICES)}, got {text!r}")


def decide_up(claimed, cam_to_world: np.ndarray, forced: str | None) -> dict:
    """The Scene.meta entries of the world's up: `world_up` (the vector the methods turn
    upright by), `world_up_from` (why) and `up_check` (a sentence for the run and the rows)
    where the claim was overruled; {} where there is nothing to say (a claim the cameras
    agree with keeps `world_up` as it is, with its angle in `up_check_deg`)."""
    if forced is not None:
        vec = UP_CHOICES[forced]
        up = estimate_up(cam_to_world) if vec is None else np.asarray(vec)
        return {"world_up": [float(v) for v in up], "world_up_from": f"--up {forced}",
                "up_check": f"up forced by --up {forced}: {_vector(up)}"}
    up, angle = checked_up(claimed, cam_to_world)
    if angle is None:
        return {}
    if angle <= UP_DISAGREEMENT_DEG:
        return {"up_check_deg": round(angle, 1)}
    return {"world_up": [float(v) for v in up], "world_up_from": "cameras",
            "up_check_deg": round(angle, 1),
            "up_check": f"the dataset's up {_vector(claimed)} is {angle:.0f} deg from the cameras' estimate "
                        f"(more than {UP_DISAGREEMENT_DEG:g}): using the cameras' up {_vector(up)} (--up forces one)"}


def _vector(v) -> str:
    return "(" + ", ".join(f"{float(x):+.2f}" for x in v) + ")"


class DatasetWarning(UserWarning):
    """Something in a dataset was skipped (e.g. frames with a non-finite pose)."""


def safe_scene_name(scene_id: str) -> str:
    """A scene id usable as one folder name: `chess/seq-01` -> `chess__seq-01`."""
    return scene_id.strip("/").replace("/", "__")


_FRAME_RANGE = re.compile(r"^(?P<base>.+)@(?P<start>\d+)-(?P<end>\d+)$")


def split_frame_range(scene_id: str) -> tuple[str, tuple[int, int] | None]:
    """A scene id with a frame range, `redkitchen/seq-01@0-200` (frames at positions 0..199
    of the recording, before the stride) -> ("redkitchen/seq-01", (0, 200)); a plain id ->
    (id, None). Raises DatasetError for an empty range."""
    m = _FRAME_RANGE.match(scene_id)
    if m is None:
        return scene_id, None
    start, end = int(m["start"]), int(m["end"])
    if end <= start:
        raise DatasetError(f"scene {scene_id!r}: the frame range {start}-{end} is empty (END is exclusive, after START)")
    return m["base"], (start, end)


@dataclass
class SceneFiles:
    """What a reader knows of one scene before any image is read.

    frame_ids: every frame of the recording in order; poses: N x 4 x 4 float64
    cam_to_world (may hold non-finite entries); load_frame(frame_id) -> Frame;
    depth_hw / color_hw: (H, W); K_depth / K_color: 3x3 at those sizes.
    """

    frame_ids: list[str]
    poses: np.ndarray
    load_frame: Callable[[str], Frame]
    depth_hw: tuple[int, int]
    color_hw: tuple[int, int]
    K_depth: np.ndarray
    K_color: np.ndarray
    load_gt_mesh: Callable[[], object] | None = None
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ReaderOption:
    """A keyword that only some readers take, and its command-line flag (`--<name with dashes>`)."""

    name: str  # the constructor's keyword
    metavar: str
    help: str

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")


class Dataset:
    """Scenes of one dataset root, loaded one at a time; the base of every reader.

    A reader (registered under the `reconbench.datasets` entry-point group, docs/datasets.md)
    sets the class attributes below and implements `_find_scenes(root)` (scene id -> folder)
    and `_read_scene(scene_id) -> SceneFiles`; reader-specific keywords are declared in
    `options` and read by its own `__init__` before it calls this one. The base does the
    rest: the root, the split, the scene selection, the frame selection and the up check.

    name: dataset name ("scannet", "7scenes", ...); root: Path; scene_names: the selected
    scene ids in order (7-Scenes ids hold a slash, `chess/seq-01`; the Scene they load is
    named `chess__seq-01`).
    """

    reader = "Dataset"  # shown in error messages
    default_name = "dataset"  # the name it is registered under
    default_split: str = "test"  # the split `run` reads when none is given ("all" for one's own captures)
    key_frame_rule: KeyFrameRule | None = SCANNET_KEY_FRAMES  # the frame selection `--key-frames` defaults to
    world_up: tuple[float, float, float] | None = None  # the up its worlds claim (None: no claim)
    options: tuple[ReaderOption, ...] = ()
    default_root_options: tuple[str, ...] = ()  # keywords of default_root alone, ignored when a root is given

    def __init__(self, root: str | Path, split: str | Path | None = None, scenes: Sequence[str] | None = None,
                 stride: int = 1, max_frames: int | None = None, name: str | None = None, missing: str = "error"):
        if int(stride) < 1:
            raise DatasetError(f"{self.reader}: stride must be >= 1, got {stride}")
        if max_frames is not None and int(max_frames) < 1:
            raise DatasetError(f"{self.reader}: max_frames must be >= 1, got {max_frames}")
        self.name = name or self.default_name
        self.root = Path(root).expanduser()
        self.stride = int(stride)
        self.max_frames = None if max_frames is None else int(max_frames)
        self.key_frames: KeyFrameRule | None = None  # set by open_dataset (`--key-frames`)
        self.up: str | None = None  # set by open_dataset (`--up`): None checks the claim against the cameras
        from bench.datasets.splits import resolve_split, select_scenes

        self._dirs, where = self._find_scenes(self.root)
        split_names = resolve_split(self.name, split, self.root, who=self.reader)
        self.scene_names = select_scenes(self.reader, list(self._dirs), where, split_names,
                                         None if split is None else str(split), scenes,
                                         self._aliases(split_names), missing=missing)

    @classmethod
    def default_root(cls, split: str | None, data_dir: str | Path | None = None, **kwargs) -> tuple[Path, str | None]:
        """(root, split) when no root is given: an error, except where a reader can make its data."""
        raise DatasetError(f"dataset {cls.default_name!r} needs a root folder (--root DIR)")

    # -- what a reader implements
    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        """(scene id -> its folder, a description of where we looked, for errors)."""
        raise NotImplementedError

    def _aliases(self, split_names: Sequence[str] | None) -> dict[str, str]:
        """Other spellings of scene ids -> id (7-Scenes `chess__seq-01` -> `chess/seq-01`)."""
        return {}

    def _read_scene(self, scene_id: str) -> SceneFiles:
        raise NotImplementedError

    def _scene_id(self, scene_name: str) -> str:
        """Accept either the id (`chess/seq-01`) or the safe name (`chess__seq-01`)."""
        if scene_name in self.scene_names:
            return scene_name
        for sid in self.scene_names:
            if safe_scene_name(sid) == scene_name:
                return sid
        shown = ", ".join(self.scene_names[:5]) + (" ..." if len(self.scene_names) > 5 else "")
        raise DatasetError(f"{self.reader}: no scene {scene_name!r} in {self.root} (selected: {shown or 'none'})")

    # -- the public API
    def load_scene(self, scene_name: str) -> Scene:
        """The scene with lazy frames: stride applied over the recording, frames with a
        non-finite pose dropped (one DatasetWarning), the key frames selected (when
        `key_frames` is set), then the first `max_frames` kept."""
        scene_id = self._scene_id(scene_name)
        recording, frame_range = split_frame_range(scene_id)
        files = self._read_scene(recording)
        ids, poses, dropped, span = self._select(scene_id, files, frame_range)
        meta = {"dataset": self.name, "scene_id": scene_id, "root": str(self.root),
                "stride": self.stride, "key_frames": describe_key_frames(self.key_frames),
                "dropped_frames": dropped, "total_frames": len(files.frame_ids)}
        if self.world_up is not None:
            meta["world_up"] = list(self.world_up)
        meta.update(files.meta)
        meta.update(decide_up(meta.get("world_up"), poses[ids], self.up))

        def scene(frame_idx: np.ndarray, reference=None) -> Scene:
            return Scene(
                name=safe_scene_name(scene_id),
                frame_ids=[files.frame_ids[i] for i in frame_idx],
                load_frame=files.load_frame,
                poses=poses[frame_idx].copy(),
                depth_hw=tuple(files.depth_hw),
                color_hw=tuple(files.color_hw),
                K_depth=files.K_depth,
                K_color=files.K_color,
                load_gt_mesh=files.load_gt_mesh,
                meta=dict(meta),
                reference=reference,
            )

        return scene(ids, reference=None if span is None else scene(span))

    def _select(self, scene_id: str, files: SceneFiles, frame_range: tuple[int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray | None]:
        """(indices of the scene's frames, every pose, frames dropped, indices of the
        reference span or None): frame range, stride, finite poses, key frames, max_frames."""
        poses = np.asarray(files.poses, dtype=np.float64).reshape(-1, 4, 4)
        n = len(files.frame_ids)
        if n == 0:
            raise DatasetError(f"{self.reader}: scene {scene_id} in {self.root} has no frames")
        start, end = frame_range or (0, n)
        if start >= n:
            raise DatasetError(f"{self.reader}: scene {scene_id}: the recording has {n} frames, none in {start}-{end}")
        idx = np.arange(start, min(end, n), self.stride)
        finite = np.isfinite(poses[idx]).all(axis=(1, 2))
        dropped = int((~finite).sum())
        if dropped:
            bad = [files.frame_ids[i] for i in idx[~finite][:5]]
            warnings.warn(
                f"{self.reader}: scene {scene_id}: dropped {dropped} of {len(idx)} frames whose pose "
                f"has a non-finite entry (frames {', '.join(bad)}{' ...' if dropped > 5 else ''})",
                DatasetWarning,
                stacklevel=3,
            )
        every = idx[finite]
        if len(every) == 0:
            raise DatasetError(f"{self.reader}: scene {scene_id} in {self.root} has no frame with a finite pose")
        idx = every if self.key_frames is None else every[select_key_frames(poses[every], *self.key_frames)]
        cut = self.max_frames is not None and len(idx) > self.max_frames
        if cut:
            idx = idx[: self.max_frames]
        span = None
        if self.key_frames is not None:  # every frame; up to the last kept one where max_frames cut
            span = every[every <= idx[-1]] if cut else every
        return idx, poses, dropped, span

    def up_checks(self, scene_names: Sequence[str] | None = None) -> dict[str, str]:
        """{scene id: what `decide_up` said} for the scenes whose claimed up was overruled by
        the cameras (reading their poses only); with `--up`, one entry "*" saying so."""
        if self.up is not None:
            return {"*": f"up forced by --up {self.up}" + ("" if UP_CHOICES[self.up] is None
                                                         else f": {_vector(UP_CHOICES[self.up])}")}
        if self.world_up is None:  # no claim to check: the methods estimate up from the cameras
            return {}
        out = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)  # said again when the scene is run
            for sid in self.scene_names if scene_names is None else scene_names:
                try:
                    note = self.load_scene(sid).meta.get("up_check")
                except DatasetError:
                    continue  # the run fails that scene's rows with the reason
                if note:
                    out[sid] = note
        return out

    def __iter__(self) -> Iterator[Scene]:
        for name in self.scene_names:
            yield self.load_scene(name)

    def __len__(self) -> int:
        return len(self.scene_names)

    def describe(self) -> list[dict]:
        """One dict per scene (what `reconbench info` prints): scene, scene_id, frames
        (after stride, dropping, key frames and max_frames), dropped, total_frames, color_hw,
        depth_hw, K_color, K_depth (3x3 lists), gt_mesh (bool), path_length_m,
        median_baseline_m, median_rotation_deg (between consecutive frames of the whole
        span, before key frames), key_frames (how many the dataset's key-frame rule, else
        the ScanNet rule 0.1 m / 15 deg, keeps of them), key_frame_rule, meta (the reader's
        notes: calibration, depth source, ...). Reads no image data."""
        rows = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)  # `dropped` reports it
            for sid in tqdm(self.scene_names, desc=f"{self.name} scenes", unit="scene",
                            disable=None if len(self.scene_names) > 1 else True):
                s = self.load_scene(sid)
                span = s.reference if s.reference is not None else s  # every frame, before key frames
                rule = self.key_frames or SCANNET_KEY_FRAMES
                rows.append({
                    "scene": s.name,
                    "scene_id": sid,
                    "frames": len(s.frame_ids),
                    "dropped": s.meta["dropped_frames"],
                    "total_frames": s.meta["total_frames"],
                    "color_hw": list(s.color_hw),
                    "depth_hw": list(s.depth_hw),
                    "K_color": np.asarray(s.K_color).round(6).tolist(),
                    "K_depth": np.asarray(s.K_depth).round(6).tolist(),
                    "gt_mesh": s.load_gt_mesh is not None,
                    **path_stats(span.poses),
                    "key_frames": len(select_key_frames(span.poses, *rule)),
                    "key_frame_rule": f"{rule[0]:g} m or {rule[1]:g} deg",
                    "meta": {k: v for k, v in s.meta.items() if k not in ("dataset", "scene_id", "root")},
                })
        return rows

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, root={str(self.root)!r}, scenes={len(self)})"


def find_capture_dirs(root: Path, marker: str, who: str) -> tuple[dict[str, Path], str]:
    """Capture folders (each one scene) under `root`: `root` itself when it holds `marker`
    (a file such as `rgb.txt` or `transforms.json`), else its subfolders that do, by
    folder name. Also a description of where we looked, for errors."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{who}: dataset root {root} is not a folder")
    if (root / marker).is_file():
        return {root.name: root}, f"{root} (a folder holding {marker})"
    found = {d.name: d for d in sorted(root.iterdir())
             if d.is_dir() and not d.name.startswith(".") and (d / marker).is_file()}
    return found, f"{root} (it and its subfolders: none holds {marker})" if not found else str(root)


def check_frame_hw(array: np.ndarray, hw: tuple[int, int], who: str, rel: str, what: str) -> None:
    """A frame's image must have the size the scene announced (K belongs to that size)."""
    if tuple(array.shape[:2]) != tuple(hw):
        raise DatasetError(
            f"{who}: {rel} is {array.shape[0]}x{array.shape[1]} (HxW), but the scene's {what} "
            f"images are {hw[0]}x{hw[1]}; its intrinsics belong to that size"
        )
