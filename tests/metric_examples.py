"""Metric functions with known mistakes, for the check-metrics tests (not the package).

Each wraps one of ours and reproduces a bug seen in published evaluation code."""
import numpy as np

from metrics.depth import depth_metrics
from metrics.mesh import point_metrics


def swapped_point_metrics(pred_points, gt_points):
    """Our point_metrics with precision and recall swapped, as Atlas's released eval_mesh has them."""
    out = point_metrics(pred_points, gt_points)
    out["prec"], out["recall"] = out["recall"], out["prec"]
    return out


def atlas_head_eval_mesh(pred_points, gt_points, threshold=0.05):
    """Atlas's released eval_mesh (atlas/evaluation.py at its repository's head), in our words:
    its nn_correspondance(verts1, verts2) gives, per point of verts2, the distance to the
    nearest point of verts1. dist1 = nn_correspondance(pred, GT) runs over the GT points,
    dist2 = nn_correspondance(GT, pred) over the predicted ones; then prec = share of dist1
    below the threshold (a share of GT points: the recall) and recal = share of dist2 (of
    predicted points: the precision). Under the paper's names dist1 is comp, dist2 acc."""
    from scipy.spatial import cKDTree

    dist1 = cKDTree(pred_points).query(gt_points)[0]
    dist2 = cKDTree(gt_points).query(pred_points)[0]
    prec, recal = float(np.mean(dist1 < threshold)), float(np.mean(dist2 < threshold))
    return {"dist1": float(dist1.mean()), "dist2": float(dist2.mean()), "prec": prec, "recal": recal,
            "fscore": 2 * prec * recal / (prec + recal)}


def atlas_named_point_metrics(pred_points, gt_points):
    """Correct values under Atlas's key names (dist1 = acc, dist2 = comp, recal = recall)."""
    out = point_metrics(pred_points, gt_points)
    return {"dist1": out["acc"], "dist2": out["comp"], "prec": out["prec"], "recal": out["recall"], "fscore": out["fscore"]}


def atlas_depth_metrics(pred_m, gt_m):
    """Depth metrics dividing by the ground truth, as Atlas's code does."""
    return depth_metrics(pred_m, gt_m, convention="atlas")


def band_only_l1(pred, gt):
    """An L1 that masks |a| < 1: it drops observed free space (a = -1)."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    mask = np.abs(gt) < 1
    return float(np.mean(np.abs(pred[mask] - gt[mask])))
