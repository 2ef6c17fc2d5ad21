"""The one declaration of every metric a result row carries.

Each `Metric` says its row key, the header tables print, its unit, which way is better,
what it scores (`2d` depth maps, `3d` surfaces, `tsdf` volumes, `resource` use), which
tables show it and how a leaderboard aggregates it over scenes; a 2D or 3D metric also
carries its formula. The evaluator (metrics.depth, metrics.mesh through bench.evaluate),
the CSVs, the leaderboard, the paper tables and the report page all read this table, so
adding a metric is one entry here plus its formula.

2D formulas take (z, z~, d): the valid pixels' GT depth, predicted depth and the
convention's divisor (metres). 3D formulas take (d_pred, d_gt, threshold): each
predicted point's distance to the GT, each GT point's distance to the prediction
(metres, capped where the protocol caps them) and the distance threshold. A 3D metric
with `per_threshold` is also computed at every threshold of the curve
(`curve_key(key, t)`: fscore_2cm, ...).

2D keys are stored twice in a row, once per depth source (DEPTH_PREFIX: `own_abs_rel`
the method's own depth maps, `mesh_abs_rel` depth rendered from its mesh); the
leaderboard shows the one the row's `depth_from` names.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

# the word for a method's own depth maps, everywhere: depth_from "own", columns own_*
OWN = "own"
MESH = "mesh"
DEPTH_PREFIX = {OWN: "own_", MESH: "mesh_"}
DELTA_BASE = 1.25  # delta accuracies: max(z/z~, z~/z) < 1.25 ** k (as Atlas)

TABLES = ("leaderboard", "paper", "ci")  # leaderboard.md / the paper's tables / bootstrap intervals


@dataclass(frozen=True)
class Metric:
    key: str
    header: str
    unit: str  # m, m^2/m (SqRel), 1 (a share or ratio), s, MB
    higher_is_better: bool
    kind: str  # 2d | 3d | tsdf | resource
    tables: tuple = ()  # which of TABLES show it; every metric is in the CSVs
    formula: Callable | None = None  # 2d: f(z, z~, d); 3d: f(d_pred, d_gt, threshold)
    aggregate: str = "mean"  # over scenes: mean | max
    per_threshold: bool = False  # 3d: also at every threshold of the curve
    doc: str = ""


def _ratio(z, zp):
    return np.maximum(z / zp, zp / z)


def _fscore(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def _prec(dp, dg, t):
    return float(np.mean(dp < t))


def _recall(dp, dg, t):
    return float(np.mean(dg < t))


LB, PAPER, CI = "leaderboard", "paper", "ci"
# in the paper's order (Table 1); resource columns last
METRICS: tuple[Metric, ...] = (
    Metric("abs_rel", "AbsRel", "1", False, "2d", (LB, PAPER, CI), lambda z, zp, d: np.mean(np.abs(z - zp) / d)),
    Metric("completeness", "Cov", "1", True, "2d", (LB,), None,
           doc="share of valid GT pixels the scored depth covers: AbsRel is over those"),
    Metric("abs_diff", "AbsDiff", "m", False, "2d", (LB, PAPER), lambda z, zp, d: np.mean(np.abs(z - zp))),
    Metric("sq_rel", "SqRel", "m", False, "2d", (LB, PAPER), lambda z, zp, d: np.mean((z - zp) ** 2 / d)),
    Metric("rmse", "RMSE", "m", False, "2d", (LB, PAPER), lambda z, zp, d: np.sqrt(np.mean((z - zp) ** 2))),
    Metric("log_rmse", "logRMSE", "1", False, "2d", (), lambda z, zp, d: np.sqrt(np.mean((np.log(z) - np.log(zp)) ** 2))),
    Metric("delta1", "δ<1.25", "1", True, "2d", (), lambda z, zp, d: np.mean(_ratio(z, zp) < DELTA_BASE)),
    Metric("delta2", "δ<1.25²", "1", True, "2d", (), lambda z, zp, d: np.mean(_ratio(z, zp) < DELTA_BASE ** 2)),
    Metric("delta3", "δ<1.25³", "1", True, "2d", (), lambda z, zp, d: np.mean(_ratio(z, zp) < DELTA_BASE ** 3)),
    Metric("l1", "L1", "1", False, "tsdf", (LB, PAPER), doc="mean |a - a~| over observed GT voxels"),
    Metric("acc", "Acc", "m", False, "3d", (LB, PAPER), lambda dp, dg, t: float(np.mean(dp))),
    Metric("comp", "Comp", "m", False, "3d", (LB, PAPER), lambda dp, dg, t: float(np.mean(dg))),
    Metric("prec", "Prec", "1", True, "3d", (LB,), _prec, per_threshold=True),
    Metric("recall", "Recall", "1", True, "3d", (LB,), _recall, per_threshold=True),
    Metric("fscore", "F-score", "1", True, "3d", (LB, PAPER, CI),
           lambda dp, dg, t: _fscore(_prec(dp, dg, t), _recall(dp, dg, t)), per_threshold=True),
    Metric("chamfer", "Chamfer", "m", False, "3d", (), lambda dp, dg, t: (float(np.mean(dp)) + float(np.mean(dg))) / 2),
    Metric("seconds", "s/scene", "s", False, "resource", (LB,), doc="wall time of reconstruct"),
    Metric("peak_mb", "peak MB", "MB", False, "resource", (LB,), aggregate="max",
           doc="high-water mark of resident memory during reconstruct"),
    Metric("gpu_peak_mb", "GPU MB", "MB", False, "resource", (LB,), aggregate="max",
           doc="torch's peak allocated GPU memory during reconstruct"),
)
BY_KEY = {m.key: m for m in METRICS}


def metrics_of(kind: str | None = None, table: str | None = None) -> tuple[Metric, ...]:
    """The metrics of one kind (2d, 3d, tsdf, resource) and/or shown in one table, in order."""
    return tuple(m for m in METRICS if (kind is None or m.kind == kind) and (table is None or table in m.tables))


def keys(kind: str | None = None, table: str | None = None) -> tuple[str, ...]:
    return tuple(m.key for m in metrics_of(kind, table))


def curve_key(key: str, threshold_m: float) -> str:
    """The column of a per-threshold metric at one threshold: fscore at 0.02 m -> fscore_2cm."""
    return f"{key}_{round(threshold_m * 100, 4):g}cm"


def curve_keys(thresholds_m) -> tuple[str, ...]:
    return tuple(curve_key(m.key, t) for t in thresholds_m for m in METRICS if m.per_threshold)


def threshold_of(column: str) -> tuple[str, float] | None:
    """(metric key, threshold in metres) of a curve column (fscore_2cm), else None."""
    head, sep, tail = column.rpartition("_")
    if not sep or not tail.endswith("cm") or head not in BY_KEY or not BY_KEY[head].per_threshold:
        return None
    try:
        return head, float(tail[:-2]) / 100
    except ValueError:
        return None


def depth_values(z: np.ndarray, zp: np.ndarray, d: np.ndarray) -> dict:
    """Every 2D formula over the valid pixels (z GT, z~ prediction, d the divisor)."""
    return {m.key: float(m.formula(z, zp, d)) for m in metrics_of("2d") if m.formula is not None}


def empty_point_values(distance: float, curve=()) -> dict:
    """Every 3D metric of an empty prediction: a distance (unit m) at `distance`, a share 0,
    and the per-threshold ones 0 at `curve`."""
    out = {m.key: (distance if m.unit == "m" else 0.0) for m in metrics_of("3d")}
    out.update({k: 0.0 for k in curve_keys(curve)})
    return out


def point_values(d_pred: np.ndarray, d_gt: np.ndarray, threshold: float, curve=()) -> dict:
    """Every 3D formula over the two distance sets, plus the per-threshold ones at `curve`."""
    out = {m.key: m.formula(d_pred, d_gt, threshold) for m in metrics_of("3d")}
    for t in curve:
        out.update({curve_key(m.key, t): m.formula(d_pred, d_gt, t) for m in METRICS if m.per_threshold})
    return out
