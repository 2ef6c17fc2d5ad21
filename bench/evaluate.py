"""Scoring one Reconstruction against one Scene, by calling `metrics` (never by copies).

- 2D: the method's own depths, resampled to the GT depth camera, against the GT depth
  (columns abs_rel, abs_diff, sq_rel, rmse, ...); and, for every method with a mesh, depth
  rendered from that mesh at the GT depth camera, the same metrics prefixed `mesh_` (the
  paper's "after fusion" depth). `depth_source` says which the leaderboard reads: the
  method's own depths when it returned any, else the mesh-rendered ones.
- 3D: `metrics.mesh.mesh_metrics` of the mesh against the scene's GT mesh, with the
  cameras of the evaluated frames (the `culled` protocol needs them).
- L1: `metrics.tsdf.tsdf_l1` of the method's TSDF against the GT TSDF when it has the GT
  voxel size; otherwise the depth rendered from its mesh is fused on the GT grid and
  scored (`l1_source` says which).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from geometry.camera import reproject_depth
from geometry.render import MeshRenderer
from geometry.tsdf import TSDFIntegrator
from geometry.types import Scene, TSDFVolume


@dataclass
class EvalConfig:
    protocol: str = "atlas"  # atlas | culled: which GT/pred points the 3D metrics use
    convention: str = "supplement"  # supplement (AbsRel/SqRel over the prediction, as printed) | atlas (over GT)
    max_depth: float = 10.0  # metres; GT depth beyond it is not scored (Atlas's evaluation)
    threshold: float = 0.05  # metres, Prec/Recall distance threshold, supplement B
    frame_stride: int = 1  # score every k-th frame in 2D (1 = every frame as loaded)
    l1_trunc_voxels: float = 3.0  # truncation when fusing a mesh-only method on the GT grid (as the GT, Atlas)
    l1_depth_max: float = 3.0  # metres, depth range of that fusion (as the GT TSDF, bench.gt.GTConfig, Atlas)
    seed: int = 0  # point sampling of the 3D metrics

    def __post_init__(self):
        if self.protocol not in ("atlas", "culled"):
            raise ValueError(f"protocol must be 'atlas' or 'culled', got {self.protocol!r}")
        if self.convention not in ("supplement", "atlas"):
            raise ValueError(f"convention must be 'supplement' or 'atlas', got {self.convention!r}")
        if self.frame_stride < 1:
            raise ValueError(f"frame_stride must be >= 1, got {self.frame_stride}")


@dataclass
class Evaluation:
    """metrics: the row's metric columns; frames: per-frame depth rows; notes: what a
    reader of the row should know; failure: why the scene counts as failed (or None)."""

    metrics: dict = field(default_factory=dict)
    frames: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    failure: str | None = None


def _is_empty(mesh) -> bool:
    return mesh is None or len(getattr(mesh, "faces", [])) == 0


def eval_frame_indices(scene: Scene, cfg: EvalConfig) -> list[int]:
    return list(range(0, len(scene), cfg.frame_stride))


def grid_bounds(volume: TSDFVolume) -> np.ndarray:
    """2 x 3 box that makes TSDFIntegrator rebuild exactly `volume`'s lattice (a quarter
    voxel inside the end centres, so rounding never adds or drops a layer)."""
    eps = 0.25 * volume.voxel_size
    lo = volume.origin + eps
    hi = volume.origin + (np.array(volume.shape) - 1) * volume.voxel_size - eps
    return np.stack([lo, hi])


def _prefixed(d: dict, prefix: str) -> dict:
    return {f"{prefix}{k}": v for k, v in d.items()}


def scene_depth(frame_rows: list[dict]) -> dict:
    """A scene's depth figures from per-frame rows of metrics.depth.evaluate_depth_maps,
    aggregated as that function aggregates (frame mean, plus '<key>_pooled'), so that
    frames can stream through one at a time."""
    from metrics.aggregate import pooled_mean, scene_mean

    out = scene_mean(frame_rows)
    out.update({f"{k}_pooled": v for k, v in pooled_mean(frame_rows).items() if k not in ("n_valid", "n_gt")})
    return out


def evaluate(recon, scene: Scene, cfg: EvalConfig = EvalConfig(), device: str = "cpu", progress: bool = False,
             save_depth: Callable[[str, np.ndarray], None] | None = None) -> Evaluation:
    """Score `recon` (methods.base.Reconstruction) on `scene` (frames with GT depth, and
    scene.mesh() / scene.gt_tsdf where the dataset has them). save_depth(frame_id,
    depth_m) receives the depth each evaluated frame's 2D columns score (H x W metres at
    the GT depth camera), as the frames stream by."""
    from metrics.depth import evaluate_depth_maps
    from metrics.mesh import mesh_metrics
    from metrics.tsdf import tsdf_l1

    ev = Evaluation()
    mesh = recon.mesh
    has_mesh = not _is_empty(mesh)
    if mesh is not None and not has_mesh:
        ev.failure = "method returned an empty mesh"
    if mesh is None and not recon.depths and recon.tsdf is None:
        ev.failure = "method returned nothing (no mesh, depth or TSDF)"

    gt_tsdf = scene.gt_tsdf
    use_tsdf = recon.tsdf is not None and gt_tsdf is not None and np.isclose(recon.tsdf.voxel_size, gt_tsdf.voxel_size)
    fuse_mesh = gt_tsdf is not None and has_mesh and not use_tsdf
    renderer = MeshRenderer(mesh) if has_mesh else None
    integrator = (
        TSDFIntegrator(grid_bounds(gt_tsdf), gt_tsdf.voxel_size, cfg.l1_trunc_voxels, cfg.l1_depth_max, device)
        if fuse_mesh else None
    )

    eval_idx = set(eval_frame_indices(scene, cfg))
    # frames stream through: only per-frame rows are kept, never a scene's depth maps
    source = recon.depth_source or ("method" if recon.depths else ("mesh" if has_mesh else "none"))
    if source not in ("method", "mesh", "none"):
        raise ValueError(f"Reconstruction.depth_source {source!r}: expected 'method' or 'mesh'")
    if source == "mesh" and not has_mesh:
        source = "none"  # an empty mesh: already the scene's failure
    own_rows, mesh_rows, cameras = [], [], []
    n_own = 0
    for i, frame in enumerate(tqdm(scene, total=len(scene), desc=f"evaluate {scene.name}", leave=False, disable=not progress)):
        evaluated = i in eval_idx
        if not evaluated and integrator is None:
            continue
        if frame.depth is None:
            raise ValueError(f"scene {scene.name} frame {frame.frame_id} has no GT depth: cannot score it")
        pose = frame.cam_to_world
        rendered = renderer.depth(frame.K_depth, pose, frame.depth.shape) if renderer is not None else None
        if integrator is not None:
            integrator.integrate(rendered, frame.K_depth, pose)
        if not evaluated:
            continue
        fid = frame.frame_id
        gt = {fid: frame.depth}
        cameras.append((frame.K_depth, pose, frame.depth.shape))
        if rendered is not None:
            mesh_rows += evaluate_depth_maps({fid: rendered}, gt, cfg.convention, cfg.max_depth)[1]
        if recon.depths:
            own = {}
            if fid in recon.depths:
                p = recon.depths[fid]
                own[fid] = reproject_depth(p.depth_m, p.K, frame.K_depth, frame.depth.shape)
                n_own += 1
            own_rows += evaluate_depth_maps(own, gt, cfg.convention, cfg.max_depth)[1]
            if save_depth is not None and own and source == "method":
                save_depth(fid, own[fid])
        if save_depth is not None and rendered is not None and source == "mesh":
            save_depth(fid, rendered)

    m = ev.metrics
    if own_rows:
        m.update(scene_depth(own_rows))
        ev.frames.extend(dict(r, source="method") for r in own_rows)
        if n_own < len(own_rows):
            ev.notes.append(f"method predicted depth for {n_own} of {len(own_rows)} evaluated frames (the rest score as empty)")
    if mesh_rows:
        m.update(_prefixed(scene_depth(mesh_rows), "mesh_"))
        ev.frames.extend(dict(r, source="mesh") for r in mesh_rows)
    m["depth_source"] = source
    m["frames_evaluated"] = len(cameras)

    gt_mesh = scene.mesh()
    if gt_mesh is None:
        ev.notes.append("dataset has no GT mesh: no 3D metrics")
    elif mesh is not None:
        m.update(mesh_metrics(mesh, gt_mesh, protocol=cfg.protocol, cameras=cameras, threshold=cfg.threshold, seed=cfg.seed))

    if gt_tsdf is None:
        ev.notes.append("no GT TSDF: no L1")
        m["l1_source"] = "none"
    elif use_tsdf:
        m["l1"] = tsdf_l1(recon.tsdf, gt_tsdf)
        m["l1_source"] = "tsdf"
    elif integrator is not None:
        m["l1"] = tsdf_l1(integrator.volume(), gt_tsdf)
        m["l1_source"] = "mesh-fused"
        ev.notes.append("L1 from its mesh: no TSDF at the GT voxel size, so its rendered depth was fused on the GT grid")
    else:
        m["l1_source"] = "none"
        if recon.tsdf is not None:
            ev.notes.append(f"TSDF at {recon.tsdf.voxel_size} m, GT at {gt_tsdf.voxel_size} m and no mesh: no L1")
    return ev
