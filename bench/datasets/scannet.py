"""ScanNet as exported by its SensReader (the layout Atlas and NeuralRecon read):

    <root>/scans/<scene>/color/<i>.jpg                       1296x968 RGB
    <root>/scans/<scene>/depth/<i>.png                       640x480 uint16 mm
    <root>/scans/<scene>/pose/<i>.txt                        4x4 cam_to_world (-inf = lost)
    <root>/scans/<scene>/intrinsic/intrinsic_{color,depth}.txt   4x4
    <root>/scans/<scene>/<scene>.txt                         metadata (key = value)
    <root>/scans/<scene>/<scene>_vh_clean_2.ply              GT mesh

Test scenes may sit in `<root>/scans_test/`; a root that is itself the `scans` folder
works too. Depth is the geometry reference; colour keeps its own size and K.
"""
from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from bench.datasets.base import Dataset, SceneFiles, check_frame_hw
from bench.datasets.files import (
    DatasetError, check_image_size, check_intrinsics_fit, image_hw, intrinsics_3x3, read_color, read_raw_depth_png,
    read_matrix, rigid_poses,
)
from geometry.camera import scale_intrinsics
from geometry.types import Frame

SCAN_DIRS = ("scans", "scans_test")
DEPTH_SHIFT_MM = 1000.0  # ScanNet depth PNGs are uint16 millimetres


def find_scene_dirs(root: Path, is_scene: Callable[[Path], bool], who: str) -> tuple[dict[str, Path], str]:
    """Scene folders under `<root>/scans` and `<root>/scans_test` (or `root` itself when
    it has neither) that pass `is_scene`, and a description of where we looked. Hidden
    folders (a writer's temporary `.<scene>.tmp`) are skipped."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{who}: dataset root {root} is not a folder")
    bases = [root / s for s in SCAN_DIRS if (root / s).is_dir()] or [root]
    found: dict[str, Path] = {}
    for base in bases:
        for d in sorted(base.iterdir()):
            if not d.name.startswith(".") and d.is_dir() and is_scene(d) and d.name not in found:
                found[d.name] = d
    return found, " and ".join(str(b) for b in bases)


def read_scannet_meta(path: Path) -> dict[str, str]:
    """`<scene>.txt`: `key = value` lines (colorWidth, fx_depth, axisAlignment, ...)."""
    out = {}
    if not path.is_file():
        return out
    for line in path.read_text(errors="replace").splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def meta_fields(meta: dict[str, str]) -> dict:
    """The metadata worth passing on in Scene.meta (JSON-friendly). (ScanNet's world is
    gravity-aligned, z up: its reconstructions' frame, the axis alignment only turns it
    about z; the readers claim it in their `world_up`, checked against the cameras.)"""
    out = {}
    if "axisAlignment" in meta:
        vals = meta["axisAlignment"].split()
        if len(vals) == 16:
            try:
                out["axis_alignment"] = np.array(vals, dtype=np.float64).reshape(4, 4).tolist()
            except ValueError:
                pass
    return out


def meta_hw(meta: dict[str, str], kind: str, who: str = "ScanNetReader", rel: str = "the metadata") -> tuple[int, int] | None:
    """(H, W) that the metadata gives for `kind` in ("color", "depth"), if any; a size
    that is not positive is an error naming `rel` (the metadata file)."""
    try:
        hw = int(meta[f"{kind}Height"]), int(meta[f"{kind}Width"])
    except (KeyError, ValueError):
        return None
    return check_image_size(hw, who, rel, "colour" if kind == "color" else kind)


def gt_mesh_loader(scene_dir: Path, scene: str, who: str) -> Callable[[], object] | None:
    """A (picklable) loader of `<scene>_vh_clean_2.ply` as a trimesh.Trimesh, or None if absent."""
    path = scene_dir / f"{scene}_vh_clean_2.ply"
    if not path.is_file():
        return None
    return partial(_load_mesh, path, f"{scene}/{path.name}", who)


def _load_mesh(path: Path, rel: str, who: str):
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds on a broken file
        raise DatasetError(f"{who}: cannot read GT mesh {rel} ({e})") from None
    if len(mesh.faces) == 0:
        raise DatasetError(f"{who}: GT mesh {rel} has no faces")
    return mesh


def fit_K(K: np.ndarray, calib_hw: tuple[int, int] | None, image_hw_: tuple[int, int]) -> np.ndarray:
    """K of the calibration size rescaled to the images' size if an export resized them."""
    if calib_hw is None or tuple(calib_hw) == tuple(image_hw_):
        return K
    return scale_intrinsics(K, calib_hw, image_hw_)


def _numbered(folder: Path, exts: tuple[str, ...]) -> dict[str, str]:
    """frame id -> file name for `<i>.<ext>` files in a folder."""
    out = {}
    for p in folder.iterdir():
        if p.suffix.lower() in exts and p.stem.isdigit():
            out.setdefault(p.stem, p.name)
    return out


class ScanNetReader(Dataset):
    """The ScanNet SensReader export (also the layout of the synthetic benchmark)."""

    reader = "ScanNetReader"

    default_name = "scannet"
    world_up = (0.0, 0.0, 1.0)  # ScanNet's reconstructions are gravity-aligned, z up (meta_fields)

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        found, where = find_scene_dirs(root, lambda d: (d / "pose").is_dir(), self.reader)
        return found, where + " (scene folders holding pose/, color/, depth/, intrinsic/)"

    def _read_scene(self, scene_id: str) -> SceneFiles:
        who, d = self.reader, self._dirs[scene_id]
        files = {}
        for sub, exts in (("pose", (".txt",)), ("color", (".jpg", ".jpeg", ".png")), ("depth", (".png",))):
            if not (d / sub).is_dir():
                raise DatasetError(f"{who}: {scene_id}/{sub}/ is missing (expected the SensReader export layout)")
            files[sub] = _numbered(d / sub, exts)
        ids = sorted(files["pose"], key=int)
        if not ids:
            raise DatasetError(f"{who}: scene {scene_id} is empty: {scene_id}/pose/ holds no <i>.txt files")
        for sub in ("color", "depth"):
            missing = [i for i in ids if i not in files[sub]]
            if missing:
                raise DatasetError(
                    f"{who}: {scene_id}/{sub}/ lacks {len(missing)} frames that pose/ has "
                    f"(first: {missing[0]}{'.png' if sub == 'depth' else '.jpg'})"
                )
        pose_rels = [f"{scene_id}/pose/{i}.txt" for i in ids]
        poses = np.stack([
            read_matrix(d / "pose" / f"{i}.txt", who, rel)
            for i, rel in tqdm(zip(ids, pose_rels), total=len(ids), desc=f"{scene_id} poses", unit="pose", leave=False,
                               disable=len(ids) < 2000 or None)
        ])
        poses = rigid_poses(poses, pose_rels, who)
        Ks = {}
        for kind in ("color", "depth"):
            rel = f"{scene_id}/intrinsic/intrinsic_{kind}.txt"
            M = read_matrix(d / "intrinsic" / f"intrinsic_{kind}.txt", who, rel, shapes=((4, 4), (3, 3)))
            Ks[kind] = intrinsics_3x3(M, who, rel)
        color_hw = image_hw(d / "color" / files["color"][ids[0]], who, f"{scene_id}/color/{files['color'][ids[0]]}")
        depth_hw = image_hw(d / "depth" / files["depth"][ids[0]], who, f"{scene_id}/depth/{files['depth'][ids[0]]}")
        meta_raw = read_scannet_meta(d / f"{scene_id}.txt")
        meta_rel = f"{scene_id}/{scene_id}.txt"
        K_color = fit_K(Ks["color"], meta_hw(meta_raw, "color", who, meta_rel), color_hw)
        K_depth = fit_K(Ks["depth"], meta_hw(meta_raw, "depth", who, meta_rel), depth_hw)
        for kind, K, hw in (("color", K_color, color_hw), ("depth", K_depth, depth_hw)):
            check_intrinsics_fit(K, hw, who, f"{scene_id}/intrinsic/intrinsic_{kind}.txt")
        index = {fid: k for k, fid in enumerate(ids)}

        load_frame = partial(_load_frame, who=who, scene_id=scene_id, d=d, files=files, index=index, poses=poses,
                             color_hw=color_hw, depth_hw=depth_hw, K_color=K_color, K_depth=K_depth)
        return SceneFiles(ids, poses, load_frame, depth_hw, color_hw, K_depth, K_color,
                          load_gt_mesh=gt_mesh_loader(d, scene_id, who), meta=meta_fields(meta_raw))


def _load_frame(fid: str, *, who, scene_id, d, files, index, poses, color_hw, depth_hw, K_color, K_depth) -> Frame:
    """One exported frame (a module-level function so that scenes pickle to workers)."""
    if fid not in index:
        raise DatasetError(f"{who}: scene {scene_id} has no frame {fid!r}")
    crel, drel = f"{scene_id}/color/{files['color'][fid]}", f"{scene_id}/depth/{files['depth'][fid]}"
    color = read_color(d / "color" / files["color"][fid], who, crel)
    check_frame_hw(color, color_hw, who, crel, "colour")
    depth = read_raw_depth_png(d / "depth" / files["depth"][fid], who, drel, DEPTH_SHIFT_MM)
    check_frame_hw(depth, depth_hw, who, drel, "depth")
    return Frame(fid, color, depth, K_color, K_depth, poses[index[fid]].copy())


class SyntheticReader(ScanNetReader):
    """The built-in synthetic benchmark (`--dataset synthetic`): ScanNet's export layout,
    generated under `data_dir` on first use when no root is given."""

    default_name = "synthetic"
    key_frame_rule = None  # its generator already selects its frames by the ScanNet rule (docs/synthetic.md)
    default_root_options = ("quick", "config", "progress", "workers")  # bench.synthetic.ensure_split's

    @classmethod
    def default_root(cls, split: str | None, data_dir: str | Path | None = None, **kwargs) -> tuple[Path, str]:
        """The generated benchmark's root for `split` (default test); kwargs (quick, config, ...)
        go to bench.synthetic.ensure_split."""
        split = split or cls.default_split
        try:
            from bench.synthetic import ensure_split
        except ImportError as e:
            raise DatasetError(f"the synthetic benchmark generator is not available ({e}); pass --root") from None
        return ensure_split(split, data_dir=data_dir, **kwargs), split
