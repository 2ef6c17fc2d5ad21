"""The data that flows between readers, methods and metrics."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import numpy as np

from geometry.camera import resize_image
from geometry.files import atomic_write


@dataclass
class Frame:
    """One posed RGB-D frame.

    color: H x W x 3 uint8 at the colour camera; depth: h x w float32 metres (0 = invalid)
    at the depth camera, the geometry reference; K_color / K_depth: 3x3 at those
    resolutions; cam_to_world: 4x4 float64 (colour and depth share it).
    """

    frame_id: str
    color: np.ndarray
    depth: np.ndarray | None
    K_color: np.ndarray
    K_depth: np.ndarray
    cam_to_world: np.ndarray

    def color_at(self, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Colour resized to hw=(H, W) with its rescaled K."""
        return resize_image(self.color, self.K_color, hw)

    def depth_at(self, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Depth resized (nearest) to hw with its rescaled K."""
        if self.depth is None:
            raise ValueError(f"frame {self.frame_id} has no depth")
        return resize_image(self.depth, self.K_depth, hw, nearest=True)


@dataclass
class Scene:
    """A scene whose frames load lazily.

    `frame_ids` are the valid frames in order (bad poses already dropped by the reader);
    `load_frame(frame_id)` reads one. `gt_mesh` is a trimesh.Trimesh or None; `gt_tsdf` a
    TSDFVolume or None (set by GT preparation). `poses` holds every frame's cam_to_world
    (N x 4 x 4) so that methods can pick neighbours without reading images. `reference`:
    where key frames were selected, the same span of the recording with every frame (after
    the stride), from which the GT is fused where the dataset has no GT mesh, so that the
    reference does not depend on the frame selection; None: the scene's own frames.
    `derived`: what a method computed from this scene's frames alone that another method
    of the same run computes identically (plane-sweep depth maps: planesweep-tsdf and
    COLMAP's CPU stereo), keyed by the computation and its settings; it lives and dies
    with this object (a copy, `subset` or `dataclasses.replace`, starts empty).
    """

    name: str
    frame_ids: list[str]
    load_frame: Callable[[str], Frame]
    poses: np.ndarray
    depth_hw: tuple[int, int]
    color_hw: tuple[int, int]
    K_depth: np.ndarray
    K_color: np.ndarray
    gt_mesh: object | None = None
    gt_tsdf: "TSDFVolume | None" = None
    load_gt_mesh: Callable[[], object] | None = None
    meta: dict = field(default_factory=dict)
    reference: "Scene | None" = None
    derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __iter__(self) -> Iterator[Frame]:
        for fid in self.frame_ids:
            yield self.load_frame(fid)

    def frame(self, index: int) -> Frame:
        return self.load_frame(self.frame_ids[index])

    def mesh(self):
        """The GT mesh, loading it on first use (None if the dataset has none)."""
        if self.gt_mesh is None and self.load_gt_mesh is not None:
            self.gt_mesh = self.load_gt_mesh()
        return self.gt_mesh

    def subset(self, indices: Sequence[int]) -> "Scene":
        """The same scene restricted to some frames (e.g. a stride)."""
        idx = list(indices)
        return Scene(
            name=self.name,
            frame_ids=[self.frame_ids[i] for i in idx],
            load_frame=self.load_frame,
            poses=self.poses[idx],
            depth_hw=self.depth_hw,
            color_hw=self.color_hw,
            K_depth=self.K_depth,
            K_color=self.K_color,
            gt_mesh=self.gt_mesh,
            gt_tsdf=self.gt_tsdf,
            load_gt_mesh=self.load_gt_mesh,
            meta=dict(self.meta),
            reference=self.reference,
        )

    def transformed(self, T: np.ndarray) -> "Scene":
        """The same scene in another world frame: `T` (4 x 4 rigid, old world -> new) applied
        to every pose, frame and GT mesh (and to the reference); `meta["world_up"]`, when
        set, rotated with it. An attached GT TSDF is dropped: a rotated grid is no longer
        axis-aligned (GT preparation fuses a new one)."""
        T = np.asarray(T, dtype=np.float64)
        load_frame, load_gt_mesh = self.load_frame, self.load_gt_mesh

        def moved_frame(frame_id: str) -> Frame:
            f = load_frame(frame_id)
            return Frame(f.frame_id, f.color, f.depth, f.K_color, f.K_depth, T @ f.cam_to_world)

        def moved_mesh(mesh):
            return None if mesh is None else mesh.copy().apply_transform(T)

        meta = dict(self.meta)
        if meta.get("world_up") is not None:
            meta["world_up"] = (T[:3, :3] @ np.asarray(meta["world_up"], np.float64)).tolist()
        return Scene(
            name=self.name,
            frame_ids=list(self.frame_ids),
            load_frame=moved_frame,
            poses=T[None] @ self.poses,
            depth_hw=self.depth_hw,
            color_hw=self.color_hw,
            K_depth=self.K_depth,
            K_color=self.K_color,
            gt_mesh=moved_mesh(self.gt_mesh),
            gt_tsdf=None,
            load_gt_mesh=None if load_gt_mesh is None else (lambda: moved_mesh(load_gt_mesh())),
            meta=meta,
            reference=None if self.reference is None else self.reference.transformed(T),
        )


@dataclass
class TSDFVolume:
    """A dense TSDF in Atlas's convention.

    tsdf: X x Y x Z float32, distance over truncation: -1 in observed free space, 0 at the
    surface, positive behind it, 1 where never observed. weight: X x Y x Z float32 (0 =
    never observed). origin: world xyz of voxel (0, 0, 0)'s centre. Index order x, y, z.
    """

    origin: np.ndarray
    voxel_size: float
    tsdf: np.ndarray
    weight: np.ndarray | None = None

    def __post_init__(self):
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)
        self.tsdf = np.asarray(self.tsdf, dtype=np.float32)
        if self.tsdf.ndim != 3:
            raise ValueError(f"TSDFVolume.tsdf must be X x Y x Z, got shape {self.tsdf.shape}")
        if self.weight is not None:
            self.weight = np.asarray(self.weight, dtype=np.float32)
            if self.weight.shape != self.tsdf.shape:
                raise ValueError(f"weight shape {self.weight.shape} != tsdf shape {self.tsdf.shape}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.tsdf.shape)

    @property
    def observed(self) -> np.ndarray:
        """Voxels seen by at least one camera (weight > 0, or tsdf < 1 without weights)."""
        if self.weight is not None:
            return self.weight > 0
        return self.tsdf < 1

    def voxel_centres(self) -> np.ndarray:
        """World coordinates of every voxel centre, X x Y x Z x 3."""
        idx = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), axis=-1)
        return self.origin + idx * self.voxel_size

    def save(self, path: str | os.PathLike) -> None:
        """Write as .npz atomically (a crash never leaves half a file)."""
        arrays = dict(origin=self.origin, voxel_size=np.float64(self.voxel_size), tsdf=self.tsdf)
        if self.weight is not None:
            arrays["weight"] = self.weight
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "TSDFVolume":
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = {"origin", "voxel_size", "tsdf"} - set(z.files)
                if missing:
                    raise ValueError(f"{path}: not a TSDF volume, missing {sorted(missing)}")
                return cls(
                    origin=z["origin"],
                    voxel_size=float(z["voxel_size"]),
                    tsdf=z["tsdf"],
                    weight=z["weight"] if "weight" in z.files else None,
                )
        except (OSError, EOFError) as e:
            raise ValueError(f"{path}: cannot read TSDF volume ({e})") from e
