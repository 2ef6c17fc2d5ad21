"""A conformance kit: analytic metric cases as data, with values derived by hand.

Each `Case` holds inputs (point sets, depth maps or TSDF volumes), the expected value
of each metric, a tolerance and the derivation. The project's own tests run its metrics
on them; `reconbench check-metrics MODULE:FUNCTION --kind mesh|depth|tsdf` runs a user's
function on them, so numbers from different code bases can be compared (Atlas's swap of
precision and recall, or a mask that drops observed free space, fails here).

Expected values come from closed forms written below, never from running the metric.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from geometry.types import TSDFVolume

KINDS = ("mesh", "depth", "tsdf")
# keys a conforming implementation must return; others are checked only when present
REQUIRED = {
    "mesh": ("acc", "comp", "prec", "recall", "fscore"),
    "depth": ("abs_rel", "abs_diff", "sq_rel", "rmse"),
    "tsdf": ("l1",),
}
THRESHOLD = 0.05  # m, precision / recall distance of every mesh case (supplement B)


@dataclass(frozen=True)
class Case:
    """One analytic case.

    inputs: mesh -> pred_points (N x 3), gt_points (M x 3); depth -> pred_m, gt_m (H x W
    float32 m); tsdf -> pred, gt (TSDFVolume). options: keyword arguments of our metric
    for this case (threshold, convention). needs_volumes: the case tests grid alignment,
    so it cannot be handed over as two bare arrays.
    """

    name: str
    kind: str
    inputs: dict
    expected: dict
    tolerance: float | dict
    derivation: str
    options: dict = field(default_factory=dict)
    needs_volumes: bool = False

    def tol(self, key: str) -> float:
        """The tolerance of one metric (a dict tolerance may hold a 'default')."""
        if isinstance(self.tolerance, dict):
            return float(self.tolerance.get(key, self.tolerance.get("default", 0.0)))
        return float(self.tolerance)

    def check(self, key: str, value) -> bool:
        """Whether `value` matches the expected value of `key` (inf matches inf)."""
        want = self.expected[key]
        try:
            got = float(value)
        except (TypeError, ValueError):
            return False
        if np.isinf(want) or np.isinf(got):
            return bool(want == got)
        return bool(abs(got - want) <= self.tol(key))


# ----------------------------------------------------------------------------- meshes


def fibonacci_sphere(n: int, radius: float = 1.0) -> np.ndarray:
    """n nearly uniform points (n x 3) on a sphere: the Fibonacci lattice."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z**2)
    phi = np.pi * (3 - np.sqrt(5)) * i
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def cube_face_grid(spacing: float = 0.01, faces: tuple[str, ...] = ("-x", "+x", "-y", "+y", "-z", "+z")) -> np.ndarray:
    """Points at the cell centres of a square grid on faces of the unit cube [0, 1]^3."""
    n = int(round(1 / spacing))
    c = (np.arange(n) + 0.5) * spacing
    a, b = (g.ravel() for g in np.meshgrid(c, c, indexing="ij"))
    out = []
    for face in faces:
        axis = "xyz".index(face[1])
        pts = np.empty((n * n, 3))
        others = [k for k in range(3) if k != axis]
        pts[:, axis] = 0.0 if face[0] == "-" else 1.0
        pts[:, others[0]], pts[:, others[1]] = a, b
        out.append(pts)
    return np.concatenate(out)


def _missing_face_terms(spacing: float, threshold: float) -> tuple[float, int]:
    """Sum of GT->prediction distances over the missing face of the cube grid, and how
    many of its points are within `threshold`. The face's grid is concentric square
    rings: ring k (k = 0 outermost) has 4 (n - 2k) - 4 points at distance
    sqrt(m^2 + (h/2)^2) from the nearest wall point, m = (k + 1/2) h (the in-plane
    offset to the wall's top row is h/2)."""
    n = int(round(1 / spacing))
    k = np.arange(n // 2)
    count = 4 * (n - 2 * k) - 4
    d = np.sqrt(((k + 0.5) * spacing) ** 2 + (spacing / 2) ** 2)
    return float(np.sum(count * d)), int(np.sum(count[d < threshold]))


def _translated_sphere_mean(shift: float) -> float:
    """Mean over the unit sphere of the distance |sqrt(1 + s^2 + 2 s u) - 1| from the
    sphere translated by s to the original surface, u = cos(angle) uniform in [-1, 1].
    With F(u) = (1 + s^2 + 2 s u)^(3/2) / (3 s), the integral of sqrt(.) over [a, b] is
    F(b) - F(a); the sign changes at u0 = -s / 2."""
    s = shift
    F = lambda u: (1 + s * s + 2 * s * u) ** 1.5 / (3 * s)  # noqa: E731
    u0 = -s / 2
    below = (u0 + 1) - (F(u0) - F(-1))  # integral of 1 - sqrt over [-1, u0]
    above = (F(1) - F(u0)) - (1 - u0)  # integral of sqrt - 1 over [u0, 1]
    return (below + above) / 2


def _fscore(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def mesh_cases() -> Iterator[Case]:
    sphere = fibonacci_sphere(20_000)
    perfect = dict(acc=0.0, comp=0.0, prec=1.0, recall=1.0, fscore=1.0, chamfer=0.0)
    opt = {"threshold": THRESHOLD}
    yield Case("sphere_vs_itself", "mesh", dict(pred_points=sphere, gt_points=sphere), perfect, 1e-12,
               "identical point sets: every distance is 0", opt)
    for cm in (3, 7):
        s = cm / 100
        inside = 1.0 if s < THRESHOLD else 0.0
        yield Case(
            f"sphere_offset_{cm}cm", "mesh", dict(pred_points=sphere * (1 + s), gt_points=sphere),
            dict(acc=s, comp=s, prec=inside, recall=inside, fscore=inside, chamfer=s), 1e-9,
            f"the surface moved {cm} cm along its normal (radius 1 + {s}): each point's nearest "
            f"neighbour is its own radial twin, {s} m away ({'<' if inside else '>'} 5 cm)", opt,
        )
    dense = fibonacci_sphere(100_000)
    s = 0.03
    mean_d = _translated_sphere_mean(s)
    yield Case(
        "sphere_translated_3cm", "mesh", dict(pred_points=dense + [s, 0, 0], gt_points=dense),
        dict(acc=mean_d, comp=mean_d, prec=1.0, recall=1.0, fscore=1.0, chamfer=mean_d),
        {"acc": 2e-3, "comp": 2e-3, "chamfer": 2e-3, "default": 1e-12},
        "a translation by s moves the surface by |s cos| only: mean distance "
        f"{mean_d:.5f} m (closed form); every point's twin is 3 cm away, so P = R = 1; "
        "tolerance of acc / comp: the lattice's point spacing adds up to ~2 mm", opt,
    )
    h = 0.01
    cube = cube_face_grid(h)
    open_box = cube_face_grid(h, ("-x", "+x", "-y", "+y", "-z"))
    dist_sum, near = _missing_face_terms(h, THRESHOLD)
    n_cube, n_box = len(cube), len(open_box)
    comp = dist_sum / n_cube
    recall = (n_box + near) / n_cube
    yield Case(
        "cube_missing_one_face", "mesh", dict(pred_points=open_box, gt_points=cube),
        dict(acc=0.0, comp=comp, prec=1.0, recall=recall, fscore=_fscore(1.0, recall), chamfer=comp / 2), 1e-9,
        f"prediction = the cube without its top face (grid {h} m): the top's {n_cube - n_box} GT points "
        f"are sqrt(m^2 + (h/2)^2) from the walls, m their ring's distance to the edge; {near} are "
        f"within 5 cm, so recall = ({n_box} + {near}) / {n_cube} = {recall:.4f}, comp = {comp:.6f}", opt,
    )
    yield Case(
        "cube_with_extra_face", "mesh", dict(pred_points=cube, gt_points=open_box),
        dict(acc=dist_sum / n_cube, comp=0.0, prec=recall, recall=1.0, fscore=_fscore(recall, 1.0),
             chamfer=dist_sum / n_cube / 2), 1e-9,
        "the previous case with the arguments swapped: precision and recall, acc and comp swap", opt,
    )
    yield Case(
        "empty_prediction", "mesh", dict(pred_points=np.zeros((0, 3)), gt_points=sphere),
        dict(acc=np.inf, comp=np.inf, prec=0.0, recall=0.0, fscore=0.0), 0.0,
        "nothing predicted: infinite distances, no precision, no recall (never an exception)", opt,
    )


# ----------------------------------------------------------------------------- depth


def _depth_pair(pred_of_gt) -> tuple[np.ndarray, np.ndarray]:
    """A 40 x 60 GT: left half 1 m, right half 3 m on rows 8..35 (the scored pixels:
    mean z = 2, mean z^2 = 5, mean 1/z = 2/3); rows 0..3 have no GT (0), rows 4..7 lie
    beyond max_depth (12 m), rows 36..39 have valid GT but no prediction. Outside the
    scored rows the prediction is deliberately wrong (7 m)."""
    gt = np.zeros((40, 60), np.float64)
    gt[:, :30], gt[:, 30:] = 1.0, 3.0
    gt[:4] = 0.0
    gt[4:8] = 12.0
    pred = pred_of_gt(gt)
    pred[:8] = 7.0
    pred[36:] = 0.0
    return pred.astype(np.float32), gt.astype(np.float32)


# share of valid GT pixels (rows 8..39, GT < 10 m) that have a prediction (rows 8..35)
_COMPLETENESS = 28 / 32


def depth_cases() -> Iterator[Case]:
    z = np.array([1.0, 3.0])  # the two depths, equally many scored pixels each

    def case(name, fn, convention, derivation):
        pred, gt = _depth_pair(fn)
        zp = fn(z)
        diff = np.abs(z - zp)
        denom = zp if convention == "supplement" else z
        ratio = np.maximum(z / zp, zp / z)
        expected = dict(
            abs_rel=float(np.mean(diff / denom)), abs_diff=float(np.mean(diff)),
            sq_rel=float(np.mean(diff**2 / denom)), rmse=float(np.sqrt(np.mean(diff**2))),
            log_rmse=float(np.sqrt(np.mean(np.log(zp / z) ** 2))),
            delta1=float(np.mean(ratio < 1.25)), delta2=float(np.mean(ratio < 1.25**2)),
            completeness=_COMPLETENESS,
        )
        return Case(f"{name}[{convention}]", "depth", dict(pred_m=pred, gt_m=gt), expected, 1e-6,
                    derivation, {"convention": convention, "max_depth": 10.0})

    for conv in ("supplement", "atlas"):
        div = "z~ (the prediction)" if conv == "supplement" else "z (the ground truth)"
        yield case("offset_plus_10cm", lambda d: d + 0.1, conv,
                   f"z~ = z + 0.1 on GT 1 m / 3 m: AbsDiff = RMSE = 0.1; AbsRel = mean 0.1 / {div}")
        yield case("scale_1.2", lambda d: 1.2 * d, conv,
                   f"z~ = 1.2 z: AbsDiff = 0.2 mean z = 0.4, RMSE = 0.2 sqrt(5); AbsRel divides 0.2 z by {div}")
        yield case("scale_0.75", lambda d: 0.75 * d, conv,
                   f"z~ = 0.75 z: AbsDiff = 0.5, RMSE = 0.25 sqrt(5), delta1 = 0 (ratio 4/3); AbsRel over {div}")


# ----------------------------------------------------------------------------- tsdf

VOXEL = 0.04  # m
ORIGIN = np.array([0.5, -0.2, 1.0])


def _gt_volume() -> TSDFVolume:
    """12 x 10 x 8 voxels, a wall at x = 5: slices x 0..3 observed free space (-1),
    x = 4, 5, 6 the band (-0.5, 0, 0.5), x 7..11 never observed (1). 560 observed
    voxels, 320 of them free space."""
    tsdf = np.ones((12, 10, 8), np.float32)
    tsdf[:4] = -1.0
    tsdf[4], tsdf[5], tsdf[6] = -0.5, 0.0, 0.5
    return TSDFVolume(ORIGIN.copy(), VOXEL, tsdf, (tsdf < 1).astype(np.float32))


def tsdf_cases() -> Iterator[Case]:
    gt = _gt_volume()
    a = gt.tsdf
    obs = a < 1
    yield Case("tsdf_exact", "tsdf", dict(pred=TSDFVolume(gt.origin, VOXEL, a.copy()), gt=gt), {"l1": 0.0}, 1e-9,
               "the prediction is the GT")
    p = np.where(obs, a + 0.2, -1.0).astype(np.float32)
    yield Case("tsdf_offset_unobserved_excluded", "tsdf", dict(pred=TSDFVolume(gt.origin, VOXEL, p), gt=gt),
               {"l1": 0.2}, 1e-6,
               "observed voxels off by 0.2; unobserved GT voxels (a = 1) predicted -1 do not count: L1 = 0.2")
    p = np.where(a == -1, 1.0, a).astype(np.float32)
    yield Case("tsdf_free_space_counts", "tsdf", dict(pred=TSDFVolume(gt.origin, VOXEL, p), gt=gt),
               {"l1": 320 * 2 / 560}, 1e-6,
               "observed free space (a = -1) predicted 1: 320 of the 560 observed voxels off by 2: L1 = 8/7")
    # a prediction on a larger grid that starts two voxels earlier along x
    big = np.concatenate([np.full((2, 10, 8), 0.3, np.float32), a], axis=0)
    yield Case("tsdf_origin_shifted_minus_2_voxels", "tsdf",
               dict(pred=TSDFVolume(ORIGIN - [2 * VOXEL, 0, 0], VOXEL, big), gt=gt), {"l1": 0.0}, 1e-9,
               "the GT values on a grid whose origin is two voxels earlier in x, with two extra slices: "
               "aligned, L1 = 0 (comparing index by index would give a large L1)", needs_volumes=True)
    # a prediction whose grid starts two voxels later: GT slices x = 0, 1 are uncovered
    yield Case("tsdf_origin_shifted_plus_2_voxels", "tsdf",
               dict(pred=TSDFVolume(ORIGIN + [2 * VOXEL, 0, 0], VOXEL, a[2:].copy()), gt=gt),
               {"l1": 2 * 80 * 2 / 560}, 1e-6,
               "the grid starts two voxels later: the 160 uncovered GT free-space voxels count as "
               "predicted 1 (off by 2), the rest match: L1 = 320 / 560 = 4/7", needs_volumes=True)


def cases(kind: str | None = None) -> Iterator[Case]:
    """Every analytic case, or those of one kind ("mesh", "depth", "tsdf")."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown fixture kind {kind!r}; known: {KINDS}")
    makers = {"mesh": mesh_cases, "depth": depth_cases, "tsdf": tsdf_cases}
    for k in KINDS if kind is None else (kind,):
        yield from makers[k]()
