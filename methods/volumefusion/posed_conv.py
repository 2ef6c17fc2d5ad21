"""PosedConv: a 3D convolution whose reservoir kernel is rotated with each camera.

Frames and the rotation used (docs/paper-readings.md, "PosedConv: which rotation"):
- The voxel grid's axes are world x, y, z (index order x, y, z); the kernel W of shape
  (C_out, C_in, w, w, w) is indexed the same way, so kernel voxel p = [i, j, k] - r
  (r = (w - 1) / 2) is a world-frame offset in voxels.
- "The first camera coordinate is the world coordinate": the kernel is W as given for
  camera 1. For view n the kernel is turned with the camera, by the world-frame rotation
  R_(1->n) = R_n R_1^T (R_n = the 3x3 of view n's cam_to_world), which maps a direction
  fixed to camera 1 to the same direction fixed to camera n. It is sampled in reverse:
  W^R_n(p) = W(R_(n->1) p) with R_(n->1) = R_(1->n)^T. If every camera has camera 1's
  orientation, R_(1->n) = I and PosedConv is Conv3d with W exactly; a scene turned with
  camera n gives camera 1's output turned the same way (both tested).

Modes (docs/paper-readings.md, "Discrete kernel rotation"):
- `discrete`: p_s = p |p|_inf / |p|_2 (cube to ball), q_s = R_(n->1) p_s, q = q_s |q_s|_2 /
  |q_s|_inf (ball to cube); |q|_inf = |p|_inf, so no sample ever leaves the kernel.
- `interp` (Algorithm 4): q = R_(n->1) p; a sample outside the kernel is moved to the
  nearest point inside it (coordinates clamped to [0, w - 1]).
- `none`: plain Conv3d with W (the "3D Conv" ablation).
W is sampled at q + r trilinearly; coordinates within 1e-6 of an integer are snapped to
it, so rotations by multiples of 90 degrees permute W's entries exactly.
R need not be exactly orthonormal: poses printed with 6 decimals (ScanNet) are about 2e-6
off, enough to push a `discrete` sample 1e-6 past the kernel's edge. The sampling
rotation is replaced by its nearest rotation (SVD) first; one that is not close to a
rotation (more than ROTATION_TOL off) is an error.

The rotated kernel is W contracted with a fixed (w^3 x w^3) interpolation matrix A_n built
from R_n without gradient; gradients reach W through that contraction.

Speed (see bench/perf/posedconv.py): the mean over views of conv3d(V_n, W A_n) is computed
view by view, each convolution restricted to the tiles of the grid that V_n's frustum
(plus the kernel's reach) touches, and accumulated: the cost scales with the voxels each
view sees, and memory holds one view's input at a time, not N.
"""
from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from methods.volumetric.conv3d import conv3d

ROTATIONS = ("discrete", "interp", "none")
_SNAP = 1e-6
ROTATION_TOL = 1e-2  # max |R R^T - I| entry taken as rounding (as bench.datasets.files.POSE_ORTHONORMAL_TOL)


def nearest_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to a 3x3 R that is a rotation up to rounding (SVD: U V^T).
    Raises ValueError when R is scaled, sheared or a reflection beyond ROTATION_TOL."""
    R = np.asarray(R, dtype=np.float64)
    dev = float(np.abs(R @ R.T - np.eye(3)).max()) if np.isfinite(R).all() else float("inf")
    if not dev <= ROTATION_TOL or np.linalg.det(R) <= 0:
        raise ValueError(f"PosedConv: camera rotation is not a rotation (|R R^T - I| = {dev:.3g}, "
                         f"det = {np.linalg.det(R) if np.isfinite(R).all() else float('nan'):.3g})")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def kernel_offsets(w: int) -> np.ndarray:
    """(w^3, 3) integer offsets p = [i, j, k] - r of the kernel voxels, row-major in
    (i, j, k), the order of W.reshape(C_out, C_in, w^3)."""
    r = (w - 1) // 2
    g = np.stack(np.meshgrid(*[np.arange(w)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return (g - r).astype(np.float64)


def sample_points(R: np.ndarray, w: int, mode: str) -> np.ndarray:
    """(w^3, 3) kernel coordinates q + r (in [0, w - 1] for `discrete`, clamped there for
    `interp`) at which W is sampled for each kernel voxel, for the sampling rotation R
    (3x3, R_(n->1))."""
    if mode not in ("discrete", "interp"):
        raise ValueError(f"PosedConv rotation {mode!r}: sample points exist for discrete|interp")
    r = (w - 1) / 2
    p = kernel_offsets(w)
    R = nearest_rotation(R)
    if mode == "discrete":
        n2 = np.linalg.norm(p, axis=1)
        ninf = np.abs(p).max(axis=1)
        nz = n2 > 0
        ps = np.zeros_like(p)
        ps[nz] = p[nz] * (ninf[nz] / n2[nz])[:, None]
        qs = ps @ R.T
        q2 = np.linalg.norm(qs, axis=1)
        qinf = np.abs(qs).max(axis=1)
        q = np.zeros_like(qs)
        q[nz] = qs[nz] * (q2[nz] / qinf[nz])[:, None]
    else:
        q = p @ R.T
    q = q + r
    rounded = np.rint(q)
    q = np.where(np.abs(q - rounded) < _SNAP, rounded, q)
    if mode == "interp":
        q = np.clip(q, 0.0, w - 1.0)
    return q


def interpolation_matrix(R: np.ndarray, w: int, mode: str) -> np.ndarray:
    """A (w^3 x w^3) with rotated W = W_flat @ A^T, i.e. W^R[..., t] = sum_s A[t, s] W[..., s]:
    the trilinear weights of the source kernel voxels s at target voxel t's sample point.
    `none` gives the identity."""
    n = w ** 3
    if mode == "none":
        return np.eye(n)
    q = sample_points(R, w, mode)
    if np.any(q < -_SNAP) or np.any(q > w - 1 + _SNAP):
        raise AssertionError("kernel sample outside the kernel")  # impossible by construction
    q = np.clip(q, 0.0, w - 1.0)
    lo = np.minimum(np.floor(q).astype(np.int64), w - 1)
    frac = q - lo
    A = np.zeros((n, n))
    rows = np.arange(n)
    for corner in range(8):
        bits = np.array([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])
        idx = lo + bits
        weight = np.prod(np.where(bits == 1, frac, 1.0 - frac), axis=1)
        ok = np.all(idx <= w - 1, axis=1) & (weight > 0)
        flat = idx[:, 0] * w * w + idx[:, 1] * w + idx[:, 2]
        np.add.at(A, (rows[ok], flat[ok]), weight[ok])
    return A


def relative_rotations(R_cam_to_world: np.ndarray | torch.Tensor) -> np.ndarray:
    """Sampling rotations R_(n->1) = R_1 R_n^T (N x 3 x 3) of N cameras' cam_to_world
    rotations (N x 3 x 3), camera 1 being the first."""
    R = np.asarray(R_cam_to_world.detach().cpu() if torch.is_tensor(R_cam_to_world) else R_cam_to_world, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"PosedConv: camera rotations must be N x 3 x 3, got shape {R.shape}")
    return np.einsum("ij,nkj->nik", R[0], R)


class PosedConv(nn.Module):
    """Mean over views of 3D convolutions with a kernel rotated per camera.

    in_channels, out_channels: C_in, C_out; kernel_size: w (odd); rotation: discrete |
    interp | none. Call with `views` (N x C_in x X x Y x Z, or a sequence of N tensors
    C_in x X x Y x Z, each zero outside its view's frustum) and `R_cam_to_world`
    (N x 3 x 3); returns C_out x X x Y x Z (same size, zero padding), divided by `count`
    (X x Y x Z views per voxel, broadcast) when given, else by N.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, rotation: str = "discrete", bias: bool = True):
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"PosedConv: kernel size w must be odd, got {kernel_size}")
        if rotation not in ROTATIONS:
            raise ValueError(f"PosedConv: rotation must be one of {ROTATIONS}, got {rotation!r}")
        self.in_channels, self.out_channels, self.kernel_size, self.rotation = in_channels, out_channels, kernel_size, rotation
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))

    def interpolation_matrices(self, R_cam_to_world) -> torch.Tensor:
        """N x w^3 x w^3 matrices A_n (no gradient) for the cameras' rotations."""
        rel = relative_rotations(R_cam_to_world)
        mats = [interpolation_matrix(R, self.kernel_size, self.rotation) for R in rel]
        return torch.as_tensor(np.stack(mats), dtype=self.weight.dtype, device=self.weight.device)

    def rotated_kernels(self, R_cam_to_world) -> torch.Tensor:
        """N x C_out x C_in x w x w x w kernels W^R_n (differentiable in W)."""
        A = self.interpolation_matrices(R_cam_to_world)
        w = self.kernel_size
        flat = self.weight.reshape(self.out_channels, self.in_channels, w ** 3)
        rot = torch.einsum("oci,nti->noct", flat, A)
        return rot.reshape(-1, self.out_channels, self.in_channels, w, w, w)

    def forward(self, views: torch.Tensor | Sequence[torch.Tensor], R_cam_to_world, count: torch.Tensor | None = None) -> torch.Tensor:
        kernels = self.rotated_kernels(R_cam_to_world)
        if len(views) != kernels.shape[0]:
            raise ValueError(f"PosedConv: {len(views)} view volumes but {kernels.shape[0]} camera rotations")
        out = self.accumulate(views, kernels)
        if out is None:
            first = views[0]
            out = first.new_zeros((self.out_channels,) + tuple(first.shape[1:]))
        out = out / (count.clamp(min=1) if count is not None else len(views))
        if self.bias is not None:
            out = out + self.bias.view(-1, 1, 1, 1)
        return out

    def accumulate(self, views: Iterable[torch.Tensor], kernels: torch.Tensor, out: torch.Tensor | None = None,
                   supports: Iterable[torch.Tensor] | None = None) -> torch.Tensor | None:
        """Sum over views of conv3d(V_n, kernels[n]) (no bias, no mean), added to a copy of
        `out` (C_out x X x Y x Z) when given; None when every view is empty and no `out`.

        Each view is computed only where it can be non-zero: the output voxels within the
        kernel's reach of V_n's non-zero voxels (its frustum). The grid is cut into tiles of
        `tile` voxels; the tiles that reach touches are convolved as one batch (each with a
        halo of r voxels) and added into a tiled accumulator. When they are most of the grid
        the view is convolved densely instead.
        A view's zeros are taken as outside its support (its frustum): the output is exact,
        and so are the gradients to the kernels and to V_n's non-zero voxels; V_n's zero
        voxels away from its support get no gradient (stage 2 masks them anyway).
        `supports` (X x Y x Z bool per view, e.g. the frusta) saves finding the non-zeros."""
        r = (self.kernel_size - 1) // 2
        T = self.tile
        dense = None if out is None else out.clone()
        tiles_acc = None
        shape = None
        views = list(views)
        supports = [None] * len(views) if supports is None else list(supports)
        for V, K, occ in zip(views, kernels, supports):
            if occ is None:
                occ = (V.detach() != 0).any(dim=0)
            if not bool(occ.any()):
                continue
            shape = tuple(V.shape[1:])
            nt = tuple(-(-s // T) for s in shape)
            reach = F.max_pool3d(occ[None, None].to(V.dtype), 2 * r + 1, stride=1, padding=r)
            active = F.max_pool3d(reach, T, stride=T, ceil_mode=True)[0, 0] > 0  # nt tiles
            ids = torch.nonzero(active.reshape(-1)).squeeze(1)
            if len(ids) > self.dense_fraction * active.numel():
                # dense, over the box of the touched tiles (plus the kernel's reach as input)
                hit = torch.nonzero(active)
                lo = (hit.min(0).values * T).tolist()
                hi = [min((int(m) + 1) * T, n) for m, n in zip(hit.max(0).values, shape)]
                src = tuple(slice(max(a - r, 0), min(b + r, n)) for a, b, n in zip(lo, hi, shape))
                y = conv3d(V[(slice(None),) + src].unsqueeze(0), K, padding=r)[0]
                y = y[(slice(None),) + tuple(slice(a - s_.start, b - s_.start) for a, b, s_ in zip(lo, hi, src))]
                if dense is None:
                    dense = V.new_zeros((self.out_channels,) + shape)
                dense[(slice(None),) + tuple(slice(a, b) for a, b in zip(lo, hi))] += y
                continue
            pad = [r, r + nt[2] * T - shape[2], r, r + nt[1] * T - shape[1], r, r + nt[0] * T - shape[0]]
            Vp = F.pad(V, pad)
            u = Vp.unfold(1, T + 2 * r, T).unfold(2, T + 2 * r, T).unfold(3, T + 2 * r, T)
            tx, rem = ids // (nt[1] * nt[2]), ids % (nt[1] * nt[2])
            ty, tz = rem // nt[2], rem % nt[2]
            patches = u[:, tx, ty, tz].transpose(0, 1)  # tiles x C_in x (T+2r)^3
            y = F.conv3d(patches, K)  # tiles x C_out x T^3
            if tiles_acc is None:
                tiles_acc = V.new_zeros((math.prod(nt), self.out_channels, T, T, T))
            # in place (its backward needs no values); a view's tiles are distinct
            tiles_acc[ids] += y
        if tiles_acc is not None:
            nt = tuple(-(-s // T) for s in shape)
            vol = tiles_acc.reshape(*nt, self.out_channels, T, T, T).permute(3, 0, 4, 1, 5, 2, 6)
            vol = vol.reshape(self.out_channels, nt[0] * T, nt[1] * T, nt[2] * T)[:, : shape[0], : shape[1], : shape[2]]
            dense = vol if dense is None else dense + vol
        return dense

    tile = 8  # tile edge (voxels) of the frustum-restricted convolution (8 beat 12 and 16: `reconbench perf posedconv`)
    dense_fraction = 0.25  # above this share of the tiles, a view is convolved densely (over their box)
