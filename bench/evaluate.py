"""Scoring one Reconstruction against one Scene, by calling `metrics` (never by copies).

One pass over the frames (`_frames`; each frame read once, only those a scorer needs)
feeds three scorers, each of which writes its own columns: DepthScorer (2D),
SurfaceScorer (3D) and TSDFScorer (L1). `empty_reason` is the one policy for what is
missing; `empty_metrics` makes the row of an empty reconstruction (what a failed scene
counts as) from the scene's GT alone, with no reconstruction to score.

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
from metrics.depth import SceneDepth
from metrics.mesh import AtlasProtocol, atlas_refusion, make_protocol, mesh_metrics
from metrics.table import DEPTH_PREFIX, MESH, OWN
from metrics.tsdf import empty_l1, tsdf_l1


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


def empty_reason(recon) -> str | None:
    """The one policy for what is missing: why `recon` scores as an empty reconstruction
    (never dropped), or None when it has a surface."""
    mesh, depths = recon.mesh, recon.depths or {}
    if mesh is None and not depths and recon.tsdf is None:
        return "no output (no mesh, depth or TSDF)"
    if mesh is not None and _is_empty(mesh):  # a method may say why (Reconstruction.info["empty_reason"])
        reason = (recon.info or {}).get("empty_reason")
        return f"empty mesh: {reason}" if reason else "empty mesh"
    if mesh is None and not any((np.asarray(p.depth_m) > 0).any() for p in depths.values()):
        return f"no mesh and {len(depths)} depth maps without one valid pixel"
    return "no mesh" if mesh is None else None


def depth_source(recon, has_mesh: bool) -> str:
    """What the leaderboard's 2D columns show: the Reconstruction's depth_from when set
    ('method' read as own), else its own depths when it has any, else its mesh's."""
    return {"method": OWN}.get(recon.depth_from, recon.depth_from) or (
        OWN if recon.depths else (MESH if has_mesh else "none"))


def _camera(frame) -> tuple:
    return frame.K_depth, frame.cam_to_world, frame.depth.shape


def _frames(scene: Scene, cfg: EvalConfig, every_frame: bool = False, progress: bool = False):
    """The one frame loop: (frame, evaluated) for the evaluated frames, or for every frame
    when a scorer needs them all (the mesh-only L1 fuses every frame); frames load one at
    a time."""
    evaluated = eval_frame_indices(scene, cfg)
    indices, wanted = (range(len(scene)) if every_frame else evaluated), set(evaluated)
    for i in tqdm(indices, desc=f"evaluate {scene.name}", leave=False, disable=not progress):
        frame = scene.frame(i)
        if frame.depth is None:
            raise ValueError(f"scene {scene.name} frame {frame.frame_id} has no GT depth: cannot score it")
        yield frame, i in wanted


class DepthScorer:
    """2D: the method's own depth (resampled to the GT depth camera) and the depth rendered
    from its mesh, each scored frame by frame (metrics.depth.SceneDepth); without a
    surface or own depth the mesh's depth is empty (coverage 0), as the policy says."""

    def __init__(self, recon, source: str, has_mesh: bool, cfg: EvalConfig, save_depth=None):
        self.recon, self.source, self.save_depth = recon, source, save_depth
        self.own = SceneDepth(cfg.convention, cfg.max_depth) if recon.depths else None
        self.mesh = SceneDepth(cfg.convention, cfg.max_depth) if has_mesh or source != OWN else None
        self.n_own = self.n_frames = 0

    def add(self, frame, rendered) -> None:
        """One evaluated frame; `rendered`: its mesh's depth at the GT camera (None: no mesh)."""
        fid, gt = frame.frame_id, frame.depth
        self.n_frames += 1
        if self.mesh is not None:
            rendered = np.zeros(gt.shape, np.float32) if rendered is None else rendered
            self.mesh.add(fid, rendered, gt)
        own = None
        if self.own is not None:
            p = self.recon.depths.get(fid)
            if p is not None:
                own = reproject_depth(p.depth_m, p.K, frame.K_depth, gt.shape)
                self.n_own += 1
            self.own.add(fid, own, gt)
        scored = {OWN: own, MESH: rendered}.get(self.source)
        if self.save_depth is not None and scored is not None:
            self.save_depth(fid, scored)

    def score(self, ev: Evaluation) -> None:
        for name, scores in ((OWN, self.own), (MESH, self.mesh)):
            if scores is not None and scores.rows:
                ev.metrics.update(_prefixed(scores.scene(), DEPTH_PREFIX[name]))
                ev.frames.extend(dict(r, source=name) for r in scores.rows)
            if name == OWN and scores is not None and self.n_own < len(scores.rows):
                ev.notes.append(f"method predicted depth for {self.n_own} of {len(scores.rows)} evaluated frames "
                                "(the rest score as empty)")
        ev.metrics["depth_from"] = self.source
        ev.metrics["frames_evaluated"] = self.n_frames


class SurfaceScorer:
    """3D: metrics.mesh.mesh_metrics of the mesh against the scene's GT mesh, with the
    cameras of the evaluated frames (the protocols cull and trim with them)."""

    def __init__(self, mesh, scene: Scene, cfg: EvalConfig, device: str = "cpu"):
        self.mesh, self.scene, self.cfg, self.device = mesh, scene, cfg, device
        self.cameras: list[tuple] = []
        # the atlas protocol's trim re-fuses the mesh rendered at these cameras: the frame loop
        # renders it there for the 2D columns already, so the trim is fed those depths
        protocol = make_protocol(cfg.protocol)
        trims = mesh is not None and isinstance(protocol, AtlasProtocol) and protocol.trim
        self.trimmed = atlas_refusion(mesh, protocol, device) if trims else None

    def add(self, frame, rendered) -> None:
        self.cameras.append(_camera(frame))
        if self.trimmed is not None:
            self.trimmed.add(rendered, frame.K_depth, frame.cam_to_world)

    def score(self, ev: Evaluation) -> None:
        gt_mesh = self.scene.mesh()
        if gt_mesh is None:
            ev.notes.append("dataset has no GT mesh: no 3D metrics")
            return
        cfg = self.cfg  # no mesh, an empty one, or one no camera sees: the protocol's empty scores
        ev.metrics.update(mesh_metrics(self.mesh, gt_mesh, protocol=cfg.protocol, cameras=self.cameras,
                                       threshold=cfg.threshold, seed=cfg.seed, device=self.device,
                                       curve=cfg.thresholds, trimmed=self.trimmed))
        if ev.metrics["n_pred"] == 0 and ev.empty is None:
            ev.empty = "no point of its mesh survives the protocol"


class TSDFScorer:
    """L1 against the GT TSDF (metrics.tsdf): the method's TSDF when it has the GT voxel
    size; else, with a mesh, the depth rendered from it at every frame fused on the GT grid;
    else, without a TSDF, an unobserved volume (metrics.tsdf.empty_l1)."""

    def __init__(self, recon, gt_tsdf: TSDFVolume | None, has_mesh: bool, cfg: EvalConfig, device: str = "cpu"):
        self.tsdf, self.gt = recon.tsdf, gt_tsdf
        self.use_tsdf = self.tsdf is not None and gt_tsdf is not None and np.isclose(self.tsdf.voxel_size,
                                                                                      gt_tsdf.voxel_size)
        self.integrator = None
        if gt_tsdf is not None and has_mesh and not self.use_tsdf:
            fusion = FusionConfig(gt_tsdf.voxel_size, cfg.l1_trunc_voxels, cfg.l1_depth_max)
            self.integrator = fusion_integrator(grid_bounds(gt_tsdf), fusion, device)

    @property
    def needs_every_frame(self) -> bool:
        return self.integrator is not None

    def add(self, frame, rendered) -> None:
        """Any frame (every one when needs_every_frame) with its mesh's rendered depth."""
        if self.integrator is not None:
            self.integrator.integrate(rendered, frame.K_depth, frame.cam_to_world)

    def score(self, ev: Evaluation) -> None:
        m, gt = ev.metrics, self.gt
        if gt is None:
            ev.notes.append("no GT TSDF: no L1")
            m["l1_source"] = "none"
        elif self.use_tsdf:
            m["l1"], m["l1_source"] = tsdf_l1(self.tsdf, gt), "tsdf"
        elif self.integrator is not None:
            m["l1"], m["l1_source"] = tsdf_l1(self.integrator.volume(), gt), "mesh-fused"
            ev.notes.append("L1 from its mesh: no TSDF at the GT voxel size, so its rendered depth was fused on the "
                            "GT grid")
        elif self.tsdf is None:  # nothing to compare: an empty volume, every voxel unobserved
            m["l1"], m["l1_source"] = empty_l1(gt), "empty"
        else:
            m["l1_source"] = "none"
            ev.notes.append(f"TSDF at {self.tsdf.voxel_size} m, GT at {gt.voxel_size} m and no mesh: no L1")


def evaluate(recon, scene: Scene, cfg: EvalConfig = EvalConfig(), device: str = "cpu", progress: bool = False,
             save_depth: Callable[[str, np.ndarray], None] | None = None) -> Evaluation:
    """Score `recon` (methods.base.Reconstruction) on `scene` (frames with GT depth, and
    scene.mesh() / scene.gt_tsdf where the dataset has them): one pass over the frames
    feeds the 2D, 3D and TSDF scorers. `device` (cpu, cuda, cuda:N) runs the re-fusions:
    the mesh-only L1's and the atlas protocol's trim. save_depth(frame_id, depth_m)
    receives the depth each evaluated frame's 2D columns score (H x W metres at the GT
    depth camera), as the frames stream by."""
    ev = Evaluation(failure=check_reconstruction(recon, scene))
    if ev.failure:
        return ev
    ev.empty = empty_reason(recon)
    has_mesh = not _is_empty(recon.mesh)
    renderer = surface_renderer(recon.mesh) if has_mesh else None
    depth = DepthScorer(recon, depth_source(recon, has_mesh), has_mesh, cfg, save_depth)
    surface = SurfaceScorer(recon.mesh if has_mesh else None, scene, cfg, device)
    volume = TSDFScorer(recon, scene.gt_tsdf, has_mesh, cfg, device)
    for frame, evaluated in _frames(scene, cfg, volume.needs_every_frame, progress):
        rendered = renderer.depth(frame.K_depth, frame.cam_to_world, frame.depth.shape) if renderer else None
        volume.add(frame, rendered)
        if evaluated:
            depth.add(frame, rendered)
            surface.add(frame, rendered)
    for scorer in (depth, surface, volume):
        scorer.score(ev)
    return ev


def empty_metrics(scene: Scene, cfg: EvalConfig = EvalConfig(), device: str = "cpu") -> dict:
    """The metric columns of an empty reconstruction on `scene` (what a failed scene counts
    as), made directly from the scene's GT: each evaluated frame's GT depth counted with no
    prediction (2D coverage 0), the protocol's empty 3D scores against the GT mesh, and the
    L1 of an unobserved volume. Nothing is rendered, resampled or fused; equal to
    evaluate() of an empty Reconstruction."""
    depth = SceneDepth(cfg.convention, cfg.max_depth)
    cameras = []
    for frame, _ in _frames(scene, cfg):
        depth.add(frame.frame_id, None, frame.depth)
        cameras.append(_camera(frame))
    m = _prefixed(depth.scene(), DEPTH_PREFIX[MESH]) if depth.rows else {}
    m.update(depth_from="none", frames_evaluated=len(cameras))
    gt_mesh = scene.mesh()
    if gt_mesh is not None:
        m.update(mesh_metrics(None, gt_mesh, protocol=cfg.protocol, cameras=cameras, threshold=cfg.threshold,
                              seed=cfg.seed, device=device, curve=cfg.thresholds))
    if scene.gt_tsdf is None:
        m["l1_source"] = "none"
    else:
        m["l1"], m["l1_source"] = empty_l1(scene.gt_tsdf), "empty"
    return m
