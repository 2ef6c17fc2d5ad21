"""Scoring one Reconstruction against one Scene, by calling `metrics` (never by copies).

- 2D: the method's own depths, resampled to the GT depth camera, against the GT depth
  (columns own_abs_rel, own_abs_diff, own_sq_rel, own_rmse, ...); and, for every
  method with a mesh, depth rendered from that mesh at the GT depth camera, the same
  metrics prefixed `mesh_` (the paper's "after fusion" depth). `depth_from` says which of
  the two the leaderboard's 2D columns show ("own", "mesh" or "none"): the
  Reconstruction's `depth_from` when it sets one, else its own depths when it returned
  any, else the mesh-rendered ones. Both stay in the row under their own names.
- 3D: `metrics.mesh.mesh_metrics` of the mesh against the scene's GT mesh, with the
  cameras of the evaluated frames (the `culled` protocol needs them).
- L1: `metrics.tsdf.tsdf_l1` of the method's TSDF against the GT TSDF when it has the GT
  voxel size; otherwise the depth rendered from its mesh is fused on the GT grid and
  scored (`l1_source` says which).

Every Reconstruction is checked here, once, before anything is scored
(`check_reconstruction`): a mesh with non-finite vertices or faces that index no vertex,
depth maps that are not finite, negative, of a size their K cannot belong to, or for
frames the scene does not have, and a TSDF with non-finite values make the scene a
failed row that says why, never a score.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from geometry.camera import reproject_depth
from geometry.fusion import FusionConfig, fusion_integrator
from geometry.mesh import is_empty_surface, is_point_cloud
from geometry.render import surface_renderer
from geometry.types import Scene, TSDFVolume
from metrics.table import DEPTH_PREFIX, OWN


@dataclass
class EvalConfig:
    protocol: str = "atlas"  # atlas | culled: which GT/pred points the 3D metrics use
    convention: str = "supplement"  # supplement (AbsRel/SqRel over the prediction, as printed) | atlas (over GT)
    max_depth: float = 10.0  # metres; GT depth beyond it is not scored (Atlas's evaluation)
    threshold: float = 0.05  # metres, Prec/Recall distance threshold, supplement B
    # metres: the threshold curve (prec/recall/fscore_<t>cm), as Tanks and Temples and ETH3D publish it (ours)
    thresholds: tuple = (0.01, 0.02, 0.05, 0.10, 0.20)
    frame_stride: int = 1  # score every k-th frame in 2D (1 = every frame as loaded)
    l1_trunc_voxels: float = 3.0  # truncation when fusing a mesh-only method on the GT grid (as the GT, Atlas)
    l1_depth_max: float = 3.0  # metres, depth range of that fusion (as the GT TSDF, bench.gt.GTConfig, Atlas)
    seed: int = 0  # point sampling of the 3D metrics

    def __post_init__(self):
        if self.protocol not in ("atlas", "culled"):
            raise ValueError(f"protocol must be 'atlas' or 'culled', got {self.protocol!r}")
        if self.convention not in ("supplement", "atlas"):
            raise ValueError(f"convention must be 'supplement' or 'atlas', got {self.convention!r}")
        self.thresholds = tuple(sorted({float(t) for t in self.thresholds}))
        if any(not (0 < t < 1.0) for t in self.thresholds):
            raise ValueError(f"thresholds must lie in (0, 1) m, got {list(self.thresholds)}")
        if self.frame_stride < 1:
            raise ValueError(f"frame_stride must be >= 1, got {self.frame_stride}")


@dataclass
class Evaluation:
    """metrics: the row's metric columns; frames: per-frame depth rows; notes: what a
    reader of the row should know; failure: why the scene counts as failed (or None);
    empty: why it scored as an empty reconstruction (or None)."""

    metrics: dict = field(default_factory=dict)
    frames: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    failure: str | None = None
    empty: str | None = None


def _is_empty(mesh) -> bool:
    return is_empty_surface(mesh)  # a point cloud with points is a surface here (reconbench score)


MIN_DEPTH_SIDE = 4  # pixels; a smaller depth map is not a camera's image
MAX_FOV_RATIO = 2.0  # a depth map's field of view (from its size and K) vs the scene's depth camera's


def _listing(items, n: int = 3) -> str:
    items = list(items)
    return ", ".join(map(repr, items[:n])) + (f" ... ({len(items)} in all)" if len(items) > n else "")


def _check_mesh(mesh) -> str | None:
    try:
        verts = np.asarray(mesh.vertices)
        faces = np.zeros((0, 3), np.int64) if is_point_cloud(mesh) else np.asarray(mesh.faces)
    except Exception as e:  # noqa: BLE001 - whatever a method handed back as a mesh
        return f"its mesh ({type(mesh).__name__}) has no readable vertices/faces ({type(e).__name__}: {e})"
    if len(faces) == 0 and not is_point_cloud(mesh):
        return None  # empty: scored as empty by evaluate
    if verts.ndim != 2 or verts.shape[1] != 3 or not np.issubdtype(verts.dtype, np.number):
        return f"its mesh's vertices are {verts.dtype} of shape {verts.shape}, expected N x 3 numbers"
    bad = ~np.isfinite(verts).all(axis=1)
    if bad.any():
        return f"its mesh has {int(bad.sum())} of {len(verts)} vertices with a non-finite coordinate (NaN or inf)"
    if is_point_cloud(mesh):
        return None
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        return f"its mesh's faces are {faces.dtype} of shape {faces.shape}, expected F x 3 vertex indices"
    out = (faces < 0) | (faces >= len(verts))
    if out.any():
        return (f"its mesh has {int(out.any(axis=1).sum())} faces indexing vertices outside 0..{len(verts) - 1} "
                f"(e.g. {int(faces[out][0])})")
    return None


def _check_depth(fid: str, pred, scene: Scene) -> str | None:
    what = f"its depth map for frame {fid!r}"
    try:
        depth = np.asarray(pred.depth_m)
        K = np.asarray(pred.K, dtype=np.float64)
    except Exception as e:  # noqa: BLE001 - a method's malformed DepthPrediction
        return f"{what} is not a DepthPrediction(depth_m, K) ({type(e).__name__}: {e})"
    if depth.ndim != 2 or not (np.issubdtype(depth.dtype, np.floating) or np.issubdtype(depth.dtype, np.integer)):
        return f"{what} is {depth.dtype} of shape {depth.shape}, expected H x W metres"
    h, w = depth.shape
    if min(h, w) < MIN_DEPTH_SIDE:
        return f"{what} is {h}x{w} (HxW): too small to be a camera's image (at least {MIN_DEPTH_SIDE} px a side)"
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        return f"{what} has K {K.tolist()}, expected a 3x3 pinhole matrix with fx, fy > 0"
    cx, cy = K[0, 2], K[1, 2]
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
        return f"{what} is {h}x{w} (HxW), but its K puts the principal point at ({cx:g}, {cy:g}), outside it"
    Ks, (sh, sw) = np.asarray(scene.K_depth, dtype=np.float64), scene.depth_hw
    fov = np.array([(w / K[0, 0]) / (sw / Ks[0, 0]), (h / K[1, 1]) / (sh / Ks[1, 1])])
    if (fov > MAX_FOV_RATIO).any() or (fov < 1 / MAX_FOV_RATIO).any():
        return (f"{what} is {h}x{w} (HxW) with fx, fy = {K[0, 0]:g}, {K[1, 1]:g}: a field of view "
                f"{fov[0]:.2g} x {fov[1]:.2g} times the scene's camera's ({sh}x{sw}), not a size for that K")
    n_bad = int((~np.isfinite(depth)).sum())
    if n_bad:
        return f"{what} has {n_bad} of {depth.size} pixels NaN or inf (0 means no depth)"
    if (depth < 0).any():
        return f"{what} has {int((depth < 0).sum())} negative pixels (min {float(depth.min()):g} m)"
    return None


def check_reconstruction(recon, scene: Scene) -> str | None:
    """Why `recon` (methods.base.Reconstruction) cannot be scored on `scene`, or None.

    Mesh: finite vertices, faces of 3 indices into them. Depths: a dict over frame ids
    the scene has, each an H x W map (at least MIN_DEPTH_SIDE a side) that is finite and
    non-negative, with a 3x3 K whose principal point lies in the map and whose field of
    view is within MAX_FOV_RATIO of the scene's depth camera (depth maps all zero are
    valid: an empty output, scored as empty by evaluate). TSDF: finite values, a
    positive voxel size, a weight of the same shape. depth_from: None, own or mesh
    ('method', its name before it had one word, is read as own).
    """
    if not all(hasattr(recon, a) for a in ("mesh", "depths", "tsdf", "depth_from")):
        return f"method returned {type(recon).__name__}, not a Reconstruction"
    if recon.depth_from not in (None, OWN, "method", "mesh"):
        return f"method returned depth_from {recon.depth_from!r}, expected {OWN!r} or 'mesh'"
    if recon.mesh is not None:
        why = _check_mesh(recon.mesh)
        if why:
            return f"method returned garbage: {why}"
    depths = recon.depths if recon.depths is not None else {}
    if not isinstance(depths, dict):
        return f"method returned depths as {type(depths).__name__}, expected a dict frame_id -> DepthPrediction"
    unknown = [fid for fid in depths if fid not in set(scene.frame_ids)]
    if unknown:
        return (f"method returned depth for {len(unknown)} frame ids scene {scene.name} does not have "
                f"({_listing(unknown)}; it has {_listing(scene.frame_ids)})")
    for fid, pred in depths.items():
        why = _check_depth(fid, pred, scene)
        if why:
            return f"method returned garbage: {why}"
    if recon.tsdf is not None:
        vol = recon.tsdf
        if not (np.isfinite(vol.voxel_size) and vol.voxel_size > 0) or not np.isfinite(vol.origin).all():
            return f"method returned a TSDF with voxel size {vol.voxel_size} and origin {np.asarray(vol.origin).tolist()}"
        if not np.isfinite(vol.tsdf).all():
            return f"method returned a TSDF with {int((~np.isfinite(vol.tsdf)).sum())} non-finite values"
        if vol.weight is not None and (vol.weight.shape != vol.tsdf.shape or not np.isfinite(vol.weight).all()):
            return f"method returned a TSDF whose weight ({vol.weight.shape}) is not finite or not the TSDF's shape"
    return None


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
    scene.mesh() / scene.gt_tsdf where the dataset has them). `device` (cpu, cuda, cuda:N)
    runs the re-fusions: the mesh-only L1's and the atlas protocol's trim. save_depth(frame_id,
    depth_m) receives the depth each evaluated frame's 2D columns score (H x W metres at
    the GT depth camera), as the frames stream by."""
    from metrics.depth import evaluate_depth_maps
    from metrics.mesh import mesh_metrics
    from metrics.tsdf import tsdf_l1

    ev = Evaluation()
    why = check_reconstruction(recon, scene)
    if why:
        ev.failure = why
        return ev
    mesh = recon.mesh
    has_mesh = not _is_empty(mesh)
    # the one policy for what is missing: scored as an empty reconstruction, never dropped
    if mesh is None and not recon.depths and recon.tsdf is None:
        ev.empty = "no output (no mesh, depth or TSDF)"
    elif mesh is not None and not has_mesh:  # a method may say why (Reconstruction.info["empty_reason"])
        reason = (recon.info or {}).get("empty_reason")
        ev.empty = f"empty mesh: {reason}" if reason else "empty mesh"
    elif mesh is None and not any((np.asarray(p.depth_m) > 0).any() for p in recon.depths.values()):
        ev.empty = f"no mesh and {len(recon.depths)} depth maps without one valid pixel"
    elif mesh is None:
        ev.empty = "no mesh"

    gt_tsdf = scene.gt_tsdf
    use_tsdf = recon.tsdf is not None and gt_tsdf is not None and np.isclose(recon.tsdf.voxel_size, gt_tsdf.voxel_size)
    fuse_mesh = gt_tsdf is not None and has_mesh and not use_tsdf
    renderer = surface_renderer(mesh) if has_mesh else None
    integrator = (
        fusion_integrator(grid_bounds(gt_tsdf), FusionConfig(gt_tsdf.voxel_size, cfg.l1_trunc_voxels, cfg.l1_depth_max), device)
        if fuse_mesh else None
    )

    eval_idx = set(eval_frame_indices(scene, cfg))
    # frames stream through: only per-frame rows are kept, never a scene's depth maps
    source = {"method": OWN}.get(recon.depth_from, recon.depth_from) or (
        OWN if recon.depths else ("mesh" if has_mesh else "none"))
    # no surface and no own depth: the mesh's depth is empty (Cov 0), as the policy says
    empty_depth = not has_mesh and source != OWN
    own_rows, mesh_rows, cameras = [], [], []
    n_own = 0
    for i, frame in enumerate(tqdm(scene, total=len(scene), desc=f"evaluate {scene.name}", leave=False, disable=not progress)):
        evaluated = i in eval_idx
        if not evaluated and integrator is None:
            continue
        if frame.depth is None:
            raise ValueError(f"scene {scene.name} frame {frame.frame_id} has no GT depth: cannot score it")
        pose = frame.cam_to_world
        rendered = renderer.depth(frame.K_depth, pose, frame.depth.shape) if renderer is not None else (
            np.zeros(frame.depth.shape, np.float32) if empty_depth else None)
        if integrator is not None and renderer is not None:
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
            if save_depth is not None and own and source == OWN:
                save_depth(fid, own[fid])
        if save_depth is not None and rendered is not None and source == "mesh":
            save_depth(fid, rendered)

    m = ev.metrics
    if own_rows:
        m.update(_prefixed(scene_depth(own_rows), DEPTH_PREFIX[OWN]))
        ev.frames.extend(dict(r, source=OWN) for r in own_rows)
        if n_own < len(own_rows):
            ev.notes.append(f"method predicted depth for {n_own} of {len(own_rows)} evaluated frames (the rest score as empty)")
    if mesh_rows:
        m.update(_prefixed(scene_depth(mesh_rows), DEPTH_PREFIX["mesh"]))
        ev.frames.extend(dict(r, source="mesh") for r in mesh_rows)
    m["depth_from"] = source
    m["frames_evaluated"] = len(cameras)

    gt_mesh = scene.mesh()
    if gt_mesh is None:
        ev.notes.append("dataset has no GT mesh: no 3D metrics")
    else:  # no mesh, an empty one, or one no camera sees: the protocol's empty scores
        m.update(mesh_metrics(mesh if has_mesh else None, gt_mesh, protocol=cfg.protocol, cameras=cameras,
                              threshold=cfg.threshold, seed=cfg.seed, device=device, curve=cfg.thresholds))
        if m["n_pred"] == 0 and ev.empty is None:
            ev.empty = "no point of its mesh survives the protocol"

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
    elif recon.tsdf is None:  # nothing to compare: an empty volume, every voxel unobserved
        m["l1"] = tsdf_l1(TSDFVolume(gt_tsdf.origin, gt_tsdf.voxel_size, np.ones(gt_tsdf.shape, np.float32)), gt_tsdf)
        m["l1_source"] = "empty"
    else:
        m["l1_source"] = "none"
        ev.notes.append(f"TSDF at {recon.tsdf.voxel_size} m, GT at {gt_tsdf.voxel_size} m and no mesh: no L1")
    return ev
