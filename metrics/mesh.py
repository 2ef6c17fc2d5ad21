"""3D geometry metrics (supplement, section B): Acc, Comp, Prec, Recall, F-score.

`point_metrics` scores two point sets. `mesh_metrics` turns two meshes into point sets
under a named protocol first:

- `atlas` (AtlasProtocol): Atlas's evaluate.py. The predicted mesh is rendered at every
  evaluated camera and the depths re-fused at 4 cm (its "trim"); the vertices of that
  mesh and of the GT mesh are voxel down-sampled at 2 cm; threshold 5 cm. Precision
  and recall are the right way round (Atlas's code swaps them, its issue #19).
- `culled` (CulledProtocol): TransformerFusion's protocol, reported by SimpleRecon and
  FineRecon. Points sampled uniformly (seeded) on both surfaces; points that no camera
  sees are dropped from both sets (outside every frustum, or more than
  `occlusion_margin` behind the GT surface); distances capped at 1 m in the means.

A point cloud as the prediction (trimesh.PointCloud, an outside result): the culled
protocol takes its points as the samples (culled as samples are); the atlas protocol
splats them into every camera (geometry.render.PointRenderer) and re-fuses that depth as
it re-fuses a mesh's rendered depth, so both protocols apply to it.

Distances are Euclidean, in metres. chamfer = (acc + comp) / 2.
An empty or missing prediction (or one of which no point survives the protocol) scores
prec = recall = fscore = 0 and acc = comp = chamfer at the protocol's `empty_distance`
(1 m: the culled protocol's cap, TransformerFusion's score of a missing scene), so that
it counts in means; `point_metrics` alone, which has no protocol, gives inf. Never an
exception.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh

from geometry.mesh import is_empty_mesh, is_empty_surface, is_point_cloud
from metrics.points import as_points, mutual_nearest_distances, sample_surface, voxel_down_sample
from metrics.table import empty_point_values, keys, point_values
from metrics.visibility import Refusion, check_cameras, trim_by_refusion, visible_mask

MESH_KEYS = keys("3d")  # acc, comp, prec, recall, fscore, chamfer (metrics.table)


def point_metrics(pred_points, gt_points, threshold: float = 0.05, max_distance: float | None = None,
                  curve=()) -> dict:
    """Metrics of predicted points (N x 3) against GT points (M x 3), metres.

    acc: mean distance of predicted points to the nearest GT point; comp: GT to
    prediction; prec / recall: share of predicted / GT points nearer than `threshold`
    (0.05 m, supplement B) to the other set; fscore = 2 P R / (P + R);
    chamfer = (acc + comp) / 2. `max_distance` caps distances in acc and comp (the
    culled protocol uses 1 m). `curve`: thresholds (m) at which prec, recall and fscore
    are also given, as prec_2cm, ... (metrics.table.curve_key). Also n_pred, n_gt.
    """
    pred = as_points("point_metrics: pred_points", pred_points)
    gt = as_points("point_metrics: gt_points", gt_points)
    if len(gt) == 0:
        raise ValueError("point_metrics: the ground truth has no points")
    if len(pred) == 0:
        return dict(empty_point_values(np.inf, curve), n_pred=0, n_gt=len(gt))
    # predicted -> GT: accuracy, precision; GT -> predicted: completeness, recall
    d_pred, d_gt = mutual_nearest_distances(pred, gt)
    if max_distance is not None:
        if max((threshold, *curve)) >= max_distance:
            raise ValueError(f"point_metrics: threshold {max((threshold, *curve))} m is not below the distance cap "
                             f"{max_distance} m")
        d_pred = np.minimum(d_pred, max_distance)
        d_gt = np.minimum(d_gt, max_distance)
    return dict(point_values(d_pred, d_gt, threshold, curve), n_pred=len(pred), n_gt=len(gt))  # formulas: metrics.table


@dataclass(frozen=True)
class AtlasProtocol:
    """Atlas's evaluate.py / evaluation.py eval_mesh, with precision and recall fixed."""

    name = "atlas"
    refuse_voxel: float = 0.04  # trim: re-fusion of the rendered depth at 4 cm (Atlas evaluate.py)
    trunc_voxels: float = 3.0  # re-fusion truncation in voxels (3, as this project fuses GT; ours)
    depth_max: float = 10.0  # rendered depth fused up to 10 m (Atlas scores depth below 10 m)
    bounds_margin: float = 0.1  # re-fusion grid: the predicted mesh's bounds plus this (m)
    down_sample: float = 0.02  # voxel down-sampling of both vertex sets (eval_mesh down_sample=.02)
    threshold: float = 0.05  # precision / recall distance (eval_mesh threshold=.05; supplement B)
    trim: bool = True  # False skips the re-fusion (raw predicted vertices)
    empty_distance: float = 1.0  # acc / comp of an empty prediction (as the culled cap; ours, Atlas has none)


@dataclass(frozen=True)
class CulledProtocol:
    """TransformerFusion's evaluation (as SimpleRecon and FineRecon report it)."""

    name = "culled"
    n_points: int = 200_000  # points sampled uniformly on each surface (ours; seeded)
    threshold: float = 0.05  # precision / recall distance (5 cm, as the other protocols)
    max_distance: float = 1.0  # distances capped at 1 m in acc / comp (TransformerFusion)
    depth_max: float = 10.0  # a camera sees up to 10 m (the depth range scored in 2D)
    occlusion_margin: float = 0.1  # a point up to 10 cm behind the GT surface still counts as seen (ours)
    cull_gt: bool = True  # drop GT points that no camera sees as well

    @property
    def empty_distance(self) -> float:  # acc / comp of an empty prediction: the cap
        return self.max_distance


PROTOCOLS = {"atlas": AtlasProtocol, "culled": CulledProtocol}


def empty_scores(protocol="atlas", n_gt: int = 0, curve=()) -> dict:
    """The scores of an empty reconstruction under a protocol (a name or an instance):
    prec = recall = fscore = 0 (also on the threshold curve), acc = comp = chamfer at
    its empty_distance. A missing scene, a crash and an empty mesh all score this."""
    return dict(empty_point_values(make_protocol(protocol).empty_distance, curve), n_pred=0, n_gt=n_gt)


def make_protocol(protocol="atlas", **options):
    """A protocol dataclass from its name (or an instance), fields overridden by options."""
    if isinstance(protocol, str):
        if protocol not in PROTOCOLS:
            raise ValueError(f"mesh_metrics: unknown protocol {protocol!r}; known: {sorted(PROTOCOLS)}")
        protocol = PROTOCOLS[protocol]()
    elif not isinstance(protocol, tuple(PROTOCOLS.values())):
        raise ValueError(f"mesh_metrics: protocol must be a name or a protocol dataclass, got {type(protocol).__name__}")
    fields = {f.name for f in dataclasses.fields(protocol)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise ValueError(f"mesh_metrics: protocol {protocol.name!r} has no option {unknown}; its options: {sorted(fields)}")
    return dataclasses.replace(protocol, **options)


def _has_no_vertices(mesh) -> bool:
    # the atlas protocol scores a GT mesh's vertices: a GT without faces still has points
    return mesh is None or len(getattr(mesh, "vertices", ())) == 0


def atlas_refusion(pred_mesh, protocol: AtlasProtocol, device: str = "cpu") -> Refusion:
    """The atlas protocol's trim as a stream: add each camera's rendering of pred_mesh,
    then pass the Refusion to mesh_metrics(trimmed=...)."""
    return Refusion(pred_mesh, protocol.refuse_voxel, protocol.trunc_voxels, protocol.depth_max,
                    protocol.bounds_margin, device)


def atlas_points(pred_mesh, gt_mesh, cameras, protocol: AtlasProtocol, device: str = "cpu",
                 trimmed: Refusion | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two point sets the atlas protocol compares: vertices of the trimmed
    prediction (re-fused on `device`: cpu, cuda, cuda:N; or `trimmed`, its re-fusion
    already streamed by the caller) and of the GT mesh, both voxel down-sampled (N x 3,
    M x 3)."""
    gt = voxel_down_sample(np.asarray(gt_mesh.vertices, dtype=np.float64), protocol.down_sample)
    if is_empty_surface(pred_mesh):
        return np.zeros((0, 3)), gt
    if protocol.trim and trimmed is not None:
        pred_mesh = trimmed.mesh()
    elif protocol.trim:
        pred_mesh = trim_by_refusion(
            pred_mesh, cameras, protocol.refuse_voxel, protocol.trunc_voxels,
            protocol.depth_max, protocol.bounds_margin, device,
        )
    pred = voxel_down_sample(np.asarray(pred_mesh.vertices, dtype=np.float64), protocol.down_sample)
    return pred, gt


def culled_points(pred_mesh, gt_mesh, cameras, protocol: CulledProtocol, seed: int = 0):
    """The two point sets the culled protocol compares: seeded uniform samples of each
    surface, those no camera sees dropped. Returns (pred N x 3, gt M x 3, n_dropped)."""
    cams = check_cameras(cameras, "mesh_metrics(protocol='culled')")
    gt = sample_surface(gt_mesh, protocol.n_points, seed=seed + 1)
    if protocol.cull_gt:
        gt = gt[visible_mask(gt, cams, gt_mesh, protocol.depth_max, protocol.occlusion_margin)]
    if is_point_cloud(pred_mesh):  # an outside point cloud: its points are the samples
        pred = np.asarray(pred_mesh.vertices, dtype=np.float64)
    else:
        pred = sample_surface(pred_mesh, protocol.n_points, seed=seed) if not is_empty_mesh(pred_mesh) else np.zeros((0, 3))
    keep = visible_mask(pred, cams, gt_mesh, protocol.depth_max, protocol.occlusion_margin)
    return pred[keep], gt, int((~keep).sum())


def mesh_metrics(
    pred_mesh: trimesh.Trimesh | None,
    gt_mesh: trimesh.Trimesh,
    protocol="atlas",
    cameras: Sequence[tuple] | None = None,
    threshold: float | None = None,
    seed: int = 0,
    device: str = "cpu",
    curve=(),
    trimmed: Refusion | None = None,
    **options,
) -> dict:
    """Acc, Comp, Prec, Recall, F-score, Chamfer of a predicted mesh under a protocol.

    protocol: "atlas", "culled", or an AtlasProtocol / CulledProtocol; `options`
    override its fields (e.g. down_sample=0.01). cameras: the evaluated cameras, a
    sequence of (K 3x3, cam_to_world 4x4, (H, W)); both protocols need them (the
    atlas one without trimming, trim=False, does not). threshold: None keeps the
    protocol's 5 cm. seed: the surface sampling of the culled protocol. device: where
    the atlas protocol's re-fusion runs (cpu, cuda, cuda:N; the culled one needs none).
    curve: thresholds (m) of the threshold curve (prec_2cm, recall_2cm, fscore_2cm, ...).
    trimmed: the atlas protocol's re-fusion already fed with pred_mesh rendered at exactly
    `cameras` (atlas_refusion), so it is not rendered again.
    Returns the MESH_KEYS plus n_pred, n_gt (points compared) and protocol.
    """
    proto = make_protocol(protocol, **options)
    if threshold is not None:
        proto = dataclasses.replace(proto, threshold=float(threshold))
    # the culled protocol samples the GT surface, so it needs faces; atlas only vertices
    if _has_no_vertices(gt_mesh) or (proto.name == "culled" and is_empty_mesh(gt_mesh)):
        raise ValueError("mesh_metrics: the GT mesh is empty")
    if isinstance(proto, AtlasProtocol):
        if proto.trim and not is_empty_surface(pred_mesh):
            check_cameras(cameras, "mesh_metrics(protocol='atlas')")
        pred, gt = atlas_points(pred_mesh, gt_mesh, cameras, proto, device, trimmed)
        out = point_metrics(pred, gt, proto.threshold, curve=curve) if len(pred) else empty_scores(proto, len(gt), curve)
    else:
        pred, gt, dropped = culled_points(pred_mesh, gt_mesh, cameras, proto, seed)
        if len(gt) == 0:
            raise ValueError("mesh_metrics(protocol='culled'): no camera sees any point of the GT mesh")
        out = point_metrics(pred, gt, proto.threshold, max_distance=proto.max_distance, curve=curve) if len(pred) \
            else empty_scores(proto, len(gt), curve)
        out["n_pred_dropped"] = dropped
    out["protocol"] = proto.name
    return out
