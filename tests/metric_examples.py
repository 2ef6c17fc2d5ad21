"""Metric functions with known mistakes, for the check-metrics tests (not the package).

Each wraps one of ours and reproduces a bug seen in published evaluation code."""
import numpy as np

from metrics.depth import depth_metrics
from metrics.mesh import point_metrics


def swapped_point_metrics(pred_points, gt_points):
    """Atlas's eval_mesh before its issue #19 fix: precision and recall swapped."""
    out = point_metrics(pred_points, gt_points)
    out["prec"], out["recall"] = out["recall"], out["prec"]
    return out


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
