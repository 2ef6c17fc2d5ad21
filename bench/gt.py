"""GT preparation, as Atlas prepares ScanNet: a TSDF per scene by TSDF fusion of the GT
depth of all valid frames at 4, 8 and 16 cm, cached beside the results, and a GT mesh
from the dataset where it has one, else from that TSDF.

Cache layout (the harness passes cache_dir = OUT/gt/<dataset>):

    cache_dir/<scene>/tsdf_04cm.npz, tsdf_08cm.npz, tsdf_16cm.npz   TSDFVolume (Atlas signs)
    cache_dir/<scene>/gt.json      the GTConfig and the frames it was fused from (ids, poses,
                                   a hash of the depth content)
    cache_dir/<scene>/mesh_04cm.ply  marching cubes of the TSDF (only for datasets without a mesh)

A scene read with key frames has its GT fused from every frame of their span (its
`reference`); a GT mesh made here is then cut to what the key frames see (`seen_part`):
the frames between them see more (at a fast turn, up to a key-frame step of 15 degrees
beyond the last key frame of a sweep), and no method given the key frames can recall that.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from geometry.files import atomic_write, atomic_write_text
from geometry.fusion import FusionConfig, fuse_tsdfs, fusion_bounds, reference_fusion
from geometry.tsdf import tsdf_to_mesh
from geometry.types import Scene, TSDFVolume


@dataclass
class GTConfig:
    """Atlas's ScanNet GT preparation."""

    voxel_sizes: tuple[float, ...] = (0.04, 0.08, 0.16)  # Atlas: GT TSDFs at 4, 8, 16 cm
    fusion: FusionConfig = field(default_factory=reference_fusion)  # its voxel_size is replaced by each of voxel_sizes


def voxel_tag(voxel_size: float) -> str:
    """'04cm' for 0.04, '16cm' for 0.16, '5mm' for 0.005."""
    cm = voxel_size * 100
    if abs(cm - round(cm)) < 1e-6:
        return f"{int(round(cm)):02d}cm"
    return f"{voxel_size * 1000:g}mm"


def _valid_frames(scene: Scene, progress: bool, desc: str):
    """(depth_m, K_depth, cam_to_world) of every frame with depth, loaded one at a time."""
    for frame in tqdm(scene, total=len(scene), desc=desc, unit="frame", disable=not progress, leave=False):
        if frame.depth is None or not np.all(np.isfinite(frame.cam_to_world)):
            continue
        yield frame.depth, frame.K_depth, frame.cam_to_world


def depth_sha1(scene: Scene) -> str:
    """sha1 of the GT depth content of every frame (values, shape and depth K): a GT made
    from other depth maps with the same frame ids and poses is not this scene's GT."""
    h = hashlib.sha1()
    for frame in scene:
        if frame.depth is None:
            h.update(b"no depth")
            continue
        d = np.ascontiguousarray(frame.depth, dtype=np.float32)
        h.update(repr(d.shape).encode())
        h.update(d.tobytes())
        h.update(np.round(np.asarray(frame.K_depth, np.float64), 6).tobytes())
    return h.hexdigest()


def _fingerprint(scene: Scene, cfg: GTConfig) -> dict:
    poses = np.ascontiguousarray(np.asarray(scene.poses, dtype=np.float64))
    stamp = {
        "config": dataclasses.asdict(cfg),
        "frames": len(scene),
        "frame_ids_sha1": hashlib.sha1("\n".join(scene.frame_ids).encode()).hexdigest(),
        "poses_sha1": hashlib.sha1(np.round(poses, 6).tobytes()).hexdigest(),
        "depth_sha1": depth_sha1(scene),
    }
    return json.loads(json.dumps(stamp))  # as read back from gt.json (tuples become lists)


def _write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True))


def _normalise(cfg: GTConfig) -> GTConfig:
    return dataclasses.replace(cfg, voxel_sizes=tuple(float(v) for v in cfg.voxel_sizes))


def fuse_gt_tsdf(scene: Scene, cfg: GTConfig = GTConfig(), progress: bool = False, device: str = "cpu") -> dict[float, TSDFVolume]:
    """GT TSDFs of `scene` at every cfg.voxel_sizes, keyed by voxel size, as Atlas makes them:
    TSDF fusion of the GT depth of every valid frame up to cfg.fusion.depth_max (3 m), over bounds
    common to all sizes. The one maker of GT TSDFs: evaluation caches its output
    (prepare_scene) and training fuses its targets with it (bench.training.volume_data), so
    the network learns the target it is scored on."""
    cfg = _normalise(cfg)
    if len(scene) == 0:
        raise ValueError(f"scene {scene.name}: no frames, cannot prepare a GT TSDF")
    try:
        bounds = fusion_bounds(_valid_frames(scene, progress, f"{scene.name} bounds"), cfg.fusion)
    except ValueError as e:
        raise ValueError(f"scene {scene.name}: {e}") from e
    return fuse_tsdfs(_valid_frames(scene, progress, f"{scene.name} fusion"), cfg.fusion, bounds, cfg.voxel_sizes, device)


def prepare_scene(
    scene: Scene, cache_dir: str | Path, cfg: GTConfig = GTConfig(), progress: bool = False, device: str = "cpu"
) -> dict[float, TSDFVolume]:
    """GT TSDFs of `scene` at every cfg.voxel_sizes, keyed by voxel size: read from
    cache_dir/<scene.name>/ when they were made with this config from these frames, else
    made by fuse_gt_tsdf and written there."""
    cfg = _normalise(cfg)
    folder = Path(cache_dir) / scene.name
    paths = {v: folder / f"tsdf_{voxel_tag(v)}.npz" for v in cfg.voxel_sizes}
    stamp = folder / "gt.json"
    want = _fingerprint(scene, cfg)
    if stamp.exists() and all(p.exists() for p in paths.values()):
        try:
            have = json.loads(stamp.read_text())
        except json.JSONDecodeError:
            have = None
        if have == want:
            return {v: TSDFVolume.load(p) for v, p in paths.items()}
    volumes = fuse_gt_tsdf(scene, cfg, progress, device)
    folder.mkdir(parents=True, exist_ok=True)
    stamp.unlink(missing_ok=True)  # a crash below leaves no stamp, hence no stale cache
    for v, volume in volumes.items():
        volume.save(paths[v])
    _write_json(stamp, want)
    return volumes


def attach_gt(
    scene: Scene, cache_dir: str | Path, cfg: GTConfig = GTConfig(), voxel_size: float = 0.04, device: str = "cpu"
) -> Scene:
    """Set scene.gt_tsdf (at voxel_size) and, when the dataset has no mesh
    (scene.load_gt_mesh and scene.gt_mesh are None), scene.gt_mesh = marching cubes of
    that TSDF, cached as mesh_<size>.ply. Both are fused from scene.reference where the
    scene has one (every frame of the span its key frames came from). Returns the scene."""
    cfg = _normalise(cfg)
    match = [v for v in cfg.voxel_sizes if abs(v - voxel_size) < 1e-9]
    if not match:
        raise ValueError(f"voxel size {voxel_size} is not prepared; GTConfig.voxel_sizes = {cfg.voxel_sizes}")
    volumes = prepare_scene(scene.reference if scene.reference is not None else scene, cache_dir, cfg, device=device)
    scene.gt_tsdf = volumes[match[0]]
    if scene.gt_mesh is None and scene.load_gt_mesh is None:
        if scene.reference is not None:  # fused over the span: keep what the key frames see
            fusion = dataclasses.replace(cfg.fusion, voxel_size=match[0])
            scene.gt_tsdf = seen_part(scene.gt_tsdf, _valid_frames(scene, False, f"{scene.name} key frames"), fusion,
                                      device)
        scene.gt_mesh = _cached_mesh(scene, Path(cache_dir) / scene.name, voxel_size, cfg.fusion.mesh_extend)
    return scene


def seen_part(volume: TSDFVolume, frames, fusion: FusionConfig, device: str = "cpu") -> TSDFVolume:
    """`volume` unobserved (TSDF 1, weight 0) wherever the TSDF fusion of `frames` ((depth_m,
    K_depth, cam_to_world) each; `fusion`'s truncation and depth limit, on volume's grid)
    observes nothing: the part of a reference that those frames see."""
    n = np.array(volume.shape)
    origin, size = np.asarray(volume.origin, dtype=np.float64), float(volume.voxel_size)
    bounds = np.stack([origin + 0.5 * size, origin + (n - 1.5) * size])  # exactly volume's voxels (TSDFIntegrator)
    seen = fuse_tsdfs(frames, dataclasses.replace(fusion, min_weight=0.0), bounds, device=device)[size]
    if seen.shape != volume.shape or not np.allclose(seen.origin, volume.origin):
        raise ValueError(f"seen_part: the key frames' grid {seen.shape} at {seen.origin} is not the reference's "
                         f"{volume.shape} at {volume.origin}")
    keep = seen.observed & volume.observed
    return TSDFVolume(volume.origin, size, np.where(keep, volume.tsdf, 1.0).astype(np.float32),
                      np.where(keep, volume.weight, 0.0).astype(np.float32))


def _cached_mesh(scene: Scene, folder: Path, voxel_size: float, extend: int) -> trimesh.Trimesh:
    """Marching cubes of scene.gt_tsdf, cached as mesh_<size>.ply (or mesh_<size>_keyframes.ply
    for a reference cut to its key frames' view, stamped with those frames) beside gt.json."""
    name = f"mesh_{voxel_tag(voxel_size)}" + ("" if scene.reference is None else "_keyframes")
    path, stamp = folder / f"{name}.ply", folder / "gt.json"
    frames = folder / f"{name}.json"
    want = json.dumps({"frame_ids_sha1": hashlib.sha1("\n".join(scene.frame_ids).encode()).hexdigest(),
                       "poses_sha1": hashlib.sha1(np.round(np.asarray(scene.poses, np.float64), 6).tobytes()).hexdigest()})
    current = path.exists() and path.stat().st_mtime >= stamp.stat().st_mtime
    if current and scene.reference is not None:
        current = frames.exists() and frames.read_text() == want
    if current:
        return trimesh.load(path, process=False)
    mesh = tsdf_to_mesh(scene.gt_tsdf, extend=extend)
    blob = mesh.export(file_type="ply")
    atomic_write(path, lambda f: f.write(blob))
    if scene.reference is not None:
        atomic_write_text(frames, want)
    return mesh

