"""Which way is up in a scene's world frame, and the rotation that makes it +z.

The volumetric methods (VolumeFusion's stage 2, Atlas) assume ScanNet's world: z up, the
floor below. Many datasets do not have one: 7-Scenes' poses live in its first camera's
frame (gravity along about +y, redkitchen's world is 118 degrees from z-up), TUM's in its
motion-capture system's, a capture app's in whatever its SLAM chose. A reader whose world is gravity-aligned says so
in `Scene.meta["world_up"]`; for the others the up direction is estimated from the poses.

The estimate: a hand-held or head-mounted camera is held level (small roll), so its x axis
(OpenCV: right) is horizontal in every frame and up is the direction orthogonal to all of
them: the eigenvector of the smallest eigenvalue of sum x x^T, signed to agree with the
cameras' -y (image up). On redkitchen seq-01 it lies 1.9 degrees from the normal of the
scene's horizontal surfaces; the cameras' mean -y, the other common estimate, 25.6 degrees
(the camera looks down at the counter). When the cameras hardly turn (every x axis the
same), the smallest two eigenvalues are alike and up is then the cameras' mean -y, made
orthogonal to the dominant x axis.
"""
from __future__ import annotations

import numpy as np

Z_UP = np.array([0.0, 0.0, 1.0])
# sum x x^T's second-smallest eigenvalue must exceed this multiple of the smallest for its
# eigenvector to be the up direction; below it the cameras barely turned about the vertical
AMBIGUOUS_EIGEN_RATIO = 4.0
# a claimed up farther than this from the cameras' estimate is taken for a mistake (issue 32.4:
# a y-up world written in ScanNet's z-up layout is 90 degrees off; real z-up scans agree within ~10)
UP_DISAGREEMENT_DEG = 30.0
# an overruling estimate this close to a world axis is taken to be that axis: worlds are written
# along their axes (y up, -y up), and the estimate's 1-2 degrees of error would tilt every volume
AXIS_SNAP_DEG = 10.0


def estimate_up(cam_to_world: np.ndarray) -> np.ndarray:
    """The world's up direction (unit 3-vector) from N x 4 x 4 camera poses (OpenCV axes)."""
    return _estimate(cam_to_world)[0]


def _estimate(cam_to_world: np.ndarray) -> tuple[np.ndarray, bool]:
    """(estimate_up's vector, whether it came from the cameras turning about the vertical:
    False where they hardly turned and it is their mean image-up, which a camera looking
    down tilts)."""
    poses = np.asarray(cam_to_world, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise ValueError(f"estimate_up: poses must be N x 4 x 4 with N >= 1, got shape {poses.shape}")
    right, image_up = poses[:, :3, 0], -poses[:, :3, 1].mean(axis=0)
    values, vectors = np.linalg.eigh(right.T @ right)  # ascending
    turned = bool(values[1] > AMBIGUOUS_EIGEN_RATIO * max(values[0], 1e-12))
    if turned:
        up = vectors[:, 0]
    else:  # the cameras hardly turned: their image-up, orthogonal to their common x axis
        x = vectors[:, 2]
        up = image_up - (image_up @ x) * x
        if np.linalg.norm(up) < 1e-9:
            raise ValueError("estimate_up: the cameras' image-up is along their x axis; the poses are degenerate")
    up = up / np.linalg.norm(up)
    return (-up if up @ image_up < 0 else up), turned


def rotation_to_z_up(up: np.ndarray) -> np.ndarray:
    """4 x 4 rigid transform (a rotation about the origin) that takes the unit vector `up`
    to +z by the smallest rotation (so a world already z-up stays as it is)."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    axis, cos = np.cross(u, Z_UP), float(u @ Z_UP)
    sin = float(np.linalg.norm(axis))
    T = np.eye(4)
    if sin < 1e-12:
        if cos < 0:  # upside down: half a turn about x
            T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        return T
    k = axis / sin
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    T[:3, :3] = np.eye(3) + sin * Kx + (1 - cos) * Kx @ Kx  # Rodrigues
    return T


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two 3-vectors, degrees."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def checked_up(claimed, cam_to_world: np.ndarray, max_deg: float = UP_DISAGREEMENT_DEG
               ) -> tuple[np.ndarray | None, float | None]:
    """(the up to use, the claim's angle from the cameras' estimate in degrees) for a world
    whose reader claims `claimed` (a 3-vector, or None for no claim): the claim where it lies
    within max_deg of `estimate_up(cam_to_world)`, else the estimate (`snap_to_axis`: the world
    axis it lies within AXIS_SNAP_DEG of, if any); (None, None) without a
    claim (the methods then estimate it themselves), and the claim with angle None where the
    cameras hardly turned about the vertical (their estimate is then their mean image-up,
    tilted by a camera that looks down: too weak to overrule a claim) or are degenerate."""
    if claimed is None:
        return None, None
    claim = np.asarray(claimed, dtype=np.float64)
    try:
        estimate, turned = _estimate(cam_to_world)
    except ValueError:
        turned = False
    if not turned:  # too few turns to tell up from a camera looking down: the claim stands
        return claim / np.linalg.norm(claim), None
    angle = angle_deg(claim, estimate)
    return (claim / np.linalg.norm(claim) if angle <= max_deg else snap_to_axis(estimate)), angle


def snap_to_axis(up: np.ndarray, max_deg: float = AXIS_SNAP_DEG) -> np.ndarray:
    """`up` (unit 3-vector), or the world axis (+-x, +-y, +-z) it lies within max_deg of."""
    up = np.asarray(up, dtype=np.float64)
    k = int(np.argmax(np.abs(up)))
    axis = np.zeros(3)
    axis[k] = np.sign(up[k])
    return axis if angle_deg(up, axis) <= max_deg else up


def world_up(scene) -> tuple[np.ndarray, str]:
    """The scene's up direction and where it came from: meta["world_up_from"] where the
    harness set it (the cameras, `--up`), else "dataset" for a declared up, "estimated"
    without one."""
    declared = scene.meta.get("world_up")
    if declared is not None:
        up = np.asarray(declared, dtype=np.float64)
        if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) < 1e-9:
            raise ValueError(f"scene {scene.name}: meta world_up must be a non-zero 3-vector, got {declared!r}")
        return up / np.linalg.norm(up), str(scene.meta.get("world_up_from", "dataset"))
    return estimate_up(scene.poses), "estimated"


def upright_scene(scene, up: np.ndarray | None = None):
    """(the scene in a z-up world, the 4 x 4 world -> upright transform), for `up` (default:
    `world_up(scene)`). A scene whose world is already z-up is returned as it is, with the
    identity."""
    T = rotation_to_z_up(world_up(scene)[0] if up is None else up)
    if np.allclose(T, np.eye(4)):
        return scene, T
    return scene.transformed(T), T
