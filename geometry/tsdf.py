"""TSDF integration of depth maps (Open3D VoxelBlockGrid) and meshing by marching cubes:
the steps geometry.fusion puts together under one FusionConfig.

The grid is dense over given bounds: every block inside them is allocated, so voxels in
observed free space get -1 (Atlas's convention), which the supplement's L1 needs; a
sparse VoxelBlockGrid only allocates the band around the surface.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np
import trimesh

from geometry.camera import backproject_depth, open3d_intrinsics, pixels_to_camera
from geometry.types import TSDFVolume


def _o3d():
    try:
        import open3d as o3d
        import open3d.core as o3c
    except ImportError as e:  # pragma: no cover - depends on the machine
        raise ImportError(
            "reconbench needs Open3D: `pip install reconbench[cpu]` (open3d-cpu) or "
            "`reconbench[gpu]` (open3d); on Debian also `apt-get install libusb-1.0-0`"
            f" ({e})"
        ) from e
    return o3d, o3c


def o3d_device(device: str):
    """'cpu' / 'cuda' / 'cuda:1' to an Open3D device."""
    _, o3c = _o3d()
    if device.startswith("cuda"):
        index = int(device.split(":")[1]) if ":" in device else 0
        return o3c.Device(f"CUDA:{index}")
    return o3c.Device("CPU:0")


def depth_point_sample(
    depths: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
    depth_max: float,
    max_points_per_frame: int = 5000,
    max_points: int = 1_000_000,
    seed: int = 0,
) -> np.ndarray:
    """N x 3 world points back-projected from the depth maps (below depth_max): a random
    sample of up to `max_points_per_frame` a frame; past `max_points` in all, every frame's
    sample is halved (the ones held and the ones to come alike), so a capture of any length
    holds at most that many points and still weighs every frame the same."""
    rng = np.random.default_rng(seed)
    per_frame = max_points_per_frame
    chunks, held = [], 0
    for depth_m, K, cam_to_world in depths:
        d = np.where(depth_m < depth_max, depth_m, 0)
        pts = backproject_depth(d, K, cam_to_world)
        if len(pts) > per_frame:
            pts = pts[rng.choice(len(pts), per_frame, replace=False)]
        chunks.append(pts)
        held += len(pts)
        while held > max_points and per_frame > 1:
            per_frame //= 2
            chunks = [c[rng.choice(len(c), per_frame, replace=False)] if len(c) > per_frame else c for c in chunks]
            held = sum(len(c) for c in chunks)
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def bounds_from_depths(
    depths: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
    depth_max: float,
    quantile: float = 0.005,
    margin: float = 0.1,
    max_points_per_frame: int = 5000,
    seed: int = 0,
) -> np.ndarray:
    """Axis-aligned bounds (2 x 3, min and max) of the back-projected depth points, from
    the `quantile` / 1-`quantile` quantiles plus a margin (as Atlas prepares ScanNet).

    depths yields (depth_m, K, cam_to_world); the points are `depth_point_sample`'s."""
    pts = depth_point_sample(depths, depth_max, max_points_per_frame, seed=seed)
    if len(pts) == 0:
        raise ValueError("no valid depth: cannot derive scene bounds")
    lo = np.quantile(pts, quantile, axis=0) - margin
    hi = np.quantile(pts, 1 - quantile, axis=0) + margin
    return np.stack([lo, hi])


class TSDFIntegrator:
    """Dense TSDF fusion over fixed bounds with Open3D's VoxelBlockGrid.

    voxel_size in metres; truncation = trunc_voxels * voxel_size; depth beyond depth_max
    is ignored. bounds: 2 x 3 world box; the grid's voxel (0, 0, 0) centre is the box
    minimum snapped down to the voxel lattice, so grids of the same voxel size always
    differ by whole voxels. Each frame updates only the blocks its frustum can reach
    (`_frustum_blocks`); frustum_culling=False updates every block of the grid, the same
    TSDF voxel for voxel, slower.
    """

    def __init__(
        self,
        bounds: np.ndarray,
        voxel_size: float,
        trunc_voxels: float = 3.0,
        depth_max: float = 3.0,
        device: str = "cpu",
        block_resolution: int = 8,
        frustum_culling: bool = True,
    ):
        o3d, o3c = _o3d()
        self.voxel_size = float(voxel_size)
        self.trunc_voxels = float(trunc_voxels)
        self.depth_max = float(depth_max)
        self.res = int(block_resolution)
        self.device = o3d_device(device)
        bounds = np.asarray(bounds, dtype=np.float64)
        block_size = self.voxel_size * self.res
        self.block_lo = np.floor(bounds[0] / block_size).astype(np.int64)
        self.block_hi = np.ceil(bounds[1] / block_size).astype(np.int64)  # exclusive
        # the dense grid: voxel lattice points from the box minimum to its maximum
        self.voxel_lo = np.floor(bounds[0] / self.voxel_size).astype(np.int64)
        self.voxel_hi = np.ceil(bounds[1] / self.voxel_size).astype(np.int64) + 1
        n_blocks = int(np.prod(self.block_hi - self.block_lo))
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3c.float32, o3c.float32),
            attr_channels=((1), (1)),
            voxel_size=self.voxel_size,
            block_resolution=self.res,
            block_count=max(n_blocks, 1),
            device=self.device,
        )
        self.frames = 0
        self.frustum_culling = bool(frustum_culling)  # False: every block of the grid each frame (the reference)
        self.blocks_integrated = 0  # block updates over all frames: what integration costs

    def _grid_blocks(self) -> np.ndarray:
        """Every block coordinate of the grid (M x 3)."""
        axes = [np.arange(a, b) for a, b in zip(self.block_lo, self.block_hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)

    def _frustum_blocks(self, K: np.ndarray, cam_to_world: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        """Block coordinates (M x 3) of the grid that the camera's frustum can update.

        A voxel is updated when it projects into the image (a pixel of margin here) at a
        depth up to depth_max + the truncation; a block is kept when its bounding sphere
        meets that frustum (each of its six planes: the centre no farther outside than
        the block's half-diagonal), so no block with an updated voxel is left out."""
        h, w = hw
        block_size = self.voxel_size * self.res
        z_far = self.depth_max + self.trunc_voxels * self.voxel_size
        # the frustum's corners in the image, a pixel beyond the outermost pixel centres
        corners = np.array([[-1, -1], [w, -1], [-1, h], [w, h]], dtype=np.float64)
        rays = np.stack([*pixels_to_camera(corners[:, 0], corners[:, 1], 1.0, K), np.ones(4)], axis=-1)
        pts = np.concatenate([np.zeros((1, 3)), rays * z_far]) @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
        lo = np.maximum(np.floor(pts.min(0) / block_size).astype(np.int64) - 1, self.block_lo)
        hi = np.minimum(np.ceil(pts.max(0) / block_size).astype(np.int64) + 1, self.block_hi)
        if np.any(hi <= lo):
            return np.zeros((0, 3), np.int64)
        keys = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
        centres = (keys + 0.5) * block_size
        cam = (centres - cam_to_world[:3, 3]) @ cam_to_world[:3, :3]  # world to camera
        # inward normals of the side planes (through the camera centre) and the near / far planes
        (x0, y0), (x1, y1) = rays[0, :2], rays[3, :2]
        normals = np.array([[1, 0, -x0], [-1, 0, x1], [0, 1, -y0], [0, -1, y1]], dtype=np.float64)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        radius = block_size * np.sqrt(3) / 2
        keep = np.all(cam @ normals.T >= -radius, axis=1) & (cam[:, 2] >= -radius) & (cam[:, 2] <= z_far + radius)
        return keys[keep]

    def integrate(self, depth_m: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray) -> None:
        """Fuse one depth map (H x W float32 metres, 0 = invalid) seen with K (3x3)."""
        o3d, o3c = _o3d()
        depth_m = np.ascontiguousarray(depth_m, dtype=np.float32)
        if not np.all(np.isfinite(cam_to_world)):
            raise ValueError("cannot integrate a frame with a non-finite pose")
        keys = self._frustum_blocks(K, cam_to_world, depth_m.shape) if self.frustum_culling else self._grid_blocks()
        if len(keys) == 0:
            return
        blocks = o3c.Tensor(keys.astype(np.int32), device=self.device)
        self.vbg.hashmap().activate(blocks)
        self.blocks_integrated += len(keys)
        world_to_cam = np.linalg.inv(cam_to_world)
        self.vbg.integrate(
            blocks,
            o3d.t.geometry.Image(o3c.Tensor(depth_m, device=self.device)),
            o3c.Tensor(open3d_intrinsics(K), dtype=o3c.float64),
            o3c.Tensor(world_to_cam, dtype=o3c.float64),
            depth_scale=1.0,
            depth_max=self.depth_max,
            trunc_voxel_multiplier=self.trunc_voxels,
        )
        self.frames += 1

    def volume(self) -> TSDFVolume:
        """The fused grid as a dense TSDFVolume in Atlas's sign convention."""
        hashmap = self.vbg.hashmap()
        active = hashmap.active_buf_indices()
        shape = tuple(int(n) for n in self.voxel_hi - self.voxel_lo)
        tsdf = np.ones(shape, dtype=np.float32)
        weight = np.zeros(shape, dtype=np.float32)
        origin = self.voxel_lo * self.voxel_size
        if active.shape[0] == 0:
            return TSDFVolume(origin, self.voxel_size, tsdf, weight)
        keys = hashmap.key_tensor()[active].cpu().numpy().astype(np.int64)
        r = self.res
        # Open3D stores a block's voxels z-major: [z, y, x]
        t = self.vbg.attribute("tsdf")[active].cpu().numpy().reshape(-1, r, r, r).transpose(0, 3, 2, 1)
        w = self.vbg.attribute("weight")[active].cpu().numpy().reshape(-1, r, r, r).transpose(0, 3, 2, 1)
        # the blocks laid into a dense grid of whole blocks (one copy a block, not an index a
        # voxel), then the grid's voxels cut out of it
        lo = np.minimum(keys.min(axis=0), self.voxel_lo // r)
        n_blocks = np.maximum(keys.max(axis=0) + 1, -(-self.voxel_hi // r)) - lo
        k = keys - lo
        for dense, values, empty in ((tsdf, -t, 1.0), (weight, w, 0.0)):  # Atlas (ours): negative in front
            blocks = np.full((*n_blocks, r, r, r), empty, np.float32)
            blocks[k[:, 0], k[:, 1], k[:, 2]] = np.where(w > 0, values, empty)
            grid = blocks.transpose(0, 3, 1, 4, 2, 5).reshape(n_blocks * r)
            a = self.voxel_lo - lo * r
            dense[...] = grid[a[0]:a[0] + shape[0], a[1]:a[1] + shape[1], a[2]:a[2] + shape[2]]
        return TSDFVolume(origin, self.voxel_size, tsdf, weight)


def filter_weight(volume: TSDFVolume, min_weight: float) -> TSDFVolume:
    """Voxels with weight below min_weight become unobserved (tsdf 1, weight 0)."""
    if min_weight <= 0 or volume.weight is None:
        return volume
    low = volume.weight < min_weight
    return TSDFVolume(volume.origin, volume.voxel_size, np.where(low, 1.0, volume.tsdf), np.where(low, 0.0, volume.weight))


def _shifted(a: np.ndarray, axis: int, step: int, fill) -> np.ndarray:
    """a moved by `step` voxels along `axis`: out[i] = a[i - step], `fill` where that is outside."""
    out = np.full_like(a, fill)
    n = a.shape[axis]
    src = [slice(None)] * 3
    dst = [slice(None)] * 3
    if step > 0:
        src[axis], dst[axis] = slice(0, n - step), slice(step, n)
    else:
        src[axis], dst[axis] = slice(-step, n), slice(0, n + step)
    out[tuple(dst)] = a[tuple(src)]
    return out


def extend_observed(values: np.ndarray, observed: np.ndarray, layers: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Grow the observed region by `layers` voxels, continuing the field linearly.

    values, observed: X x Y x Z (float32, bool). An unobserved voxel next to an observed
    one along an axis takes 2 v(o) - v(o') from the two observed voxels o, o' before it on
    that axis (the mean over the axes that have two; clipped to [-1, 1]), or, with no such
    pair, the mean of its observed neighbours; it then counts as observed. A linear field
    (a plane's TSDF) continues exactly, so a surface whose observed band stops (at a
    frustum edge, the depth range, a pixel without depth) goes on one voxel, and
    free space (-1) stays -1, so no surface appears there. Returns new arrays."""
    values = np.array(values, dtype=np.float32, copy=True)
    observed = np.array(observed, dtype=bool, copy=True)
    for _ in range(int(layers)):
        lin_sum = np.zeros(values.shape, np.float32)
        lin_n = np.zeros(values.shape, np.float32)
        one_sum = np.zeros(values.shape, np.float32)
        one_n = np.zeros(values.shape, np.float32)
        for axis in range(3):
            for step in (1, -1):
                o1, v1 = _shifted(observed, axis, step, False), _shifted(values, axis, step, 0.0)
                o2, v2 = _shifted(observed, axis, 2 * step, False), _shifted(values, axis, 2 * step, 0.0)
                one_sum += np.where(o1, v1, 0)
                one_n += o1
                pair = o1 & o2
                lin_sum += np.where(pair, 2 * v1 - v2, 0)
                lin_n += pair
        new = ~observed & (one_n > 0)
        if not new.any():
            break
        est = np.where(lin_n > 0, lin_sum / np.maximum(lin_n, 1), one_sum / np.maximum(one_n, 1))
        values[new] = np.clip(est[new], -1.0, 1.0)
        observed |= new
    return values, observed


def tsdf_to_mesh(volume: TSDFVolume, level: float = 0.0, max_jump: float = 1.5, extend: int = 0) -> trimesh.Trimesh:
    """Marching cubes at `level` over the observed voxels.

    First the observed region grows by `extend` voxels (`extend_observed`; 0 = not at
    all). Then every
    vertex lies on a grid edge; it is kept only when both ends of that edge are observed
    and their values differ by at most `max_jump`. The first rule removes the stray
    faces where observed space meets unobserved space (at frustum and depth-range
    edges); the second the -1/+1 steps of volumes without weights (a predicted TSDF).
    Projective TSDFs change fast at grazing angles, so a real edge can jump by more than
    1: at 1.0 the GT meshes of the synthetic test scenes lost 4-10 % recall.

    Why the extension: a surface is observed up to where its band of voxels (in front of
    it and behind it) is; the voxel behind a surface seen at the edge of an image, at the
    depth limit or next to a pixel without depth is not observed, so without it the
    both-ends rule cuts every surface one cell before its observed end. The evaluation's
    trim re-fuses the mesh rendered at the cameras, which cut it once more: the oracle
    (GT depth fused at 4 cm) lost 10 % recall at those rims, as holes along every
    frustum edge and the 3 m limit (0.896 -> 0.975 on the quick benchmark with one layer
    in both). It is for volumes fused from exact depth (GT, a rendered mesh): on a noisy
    stereo volume, thinned by a weight threshold, continuing its ragged rims adds
    surfaces that are not there (planesweep-tsdf's median error doubled to 4 cm).
    """
    from skimage.measure import marching_cubes

    tsdf = volume.tsdf
    if min(tsdf.shape) < 2:
        return trimesh.Trimesh()
    observed = volume.observed
    values = np.where(observed, tsdf, 1.0).astype(np.float32)
    if extend > 0:
        values, observed = extend_observed(values, observed, extend)
        values = np.where(observed, values, 1.0).astype(np.float32)
    if not (values.min() < level < values.max()):
        return trimesh.Trimesh()
    verts, faces, _, _ = marching_cubes(values, level=level, allow_degenerate=False)
    lo = np.floor(verts).astype(np.int64)
    hi = np.minimum(np.ceil(verts).astype(np.int64), np.array(values.shape) - 1)
    a = tuple(lo.T)
    b = tuple(hi.T)
    good = observed[a] & observed[b] & (np.abs(values[b] - values[a]) <= max_jump)
    faces = faces[good[faces].all(axis=1)]
    mesh = trimesh.Trimesh(verts * volume.voxel_size + volume.origin, faces, process=False)
    mesh.remove_unreferenced_vertices()
    return mesh
