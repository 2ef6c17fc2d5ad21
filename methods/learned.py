"""What the learned methods (volumefusion, vf-stage1-tsdf, atlas) share: their shipped
checkpoints, the config resolution against a checkpoint, and the Reconstruction of a
predicted TSDF (their volume toolkit is methods.volumetric).

Config order of a learned method (`LearnedMethod.config_source`): the `config` it is given
(an instance, a dict or a YAML path); else its checkpoint's own; else `default_config`.
The variant's and the caller's overrides apply on top, and the result must agree with
the checkpoint on every architecture field (`arch_fields`).
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Sequence

import numpy as np

from geometry.mesh import is_empty_mesh
from geometry.tsdf import tsdf_to_mesh
from geometry.types import Scene, TSDFVolume
from methods.base import Method, Reconstruction
from methods.checkpoint import check_config, load_checkpoint, with_defaults
from methods.config import upgraded
from methods.precision import resolve_precision
from methods.volumetric.grid import VoxelGrid

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"  # package data (pyproject.toml)


def default_checkpoint(stem: str) -> Path:
    """The shipped checkpoint `stem`_cpu.pt (trained with volumefusion/cpu.yaml)."""
    return CHECKPOINT_DIR / f"{stem}_cpu.pt"


class LearnedMethod(Method):
    """A method with a checkpoint of task `task`; its config comes from the checkpoint
    unless one is given (module docstring). `self.state` holds the checkpoint's weights
    (None without a checkpoint)."""

    takes_precision = True
    task: str = ""  # the checkpoint's task string (methods.checkpoint)
    arch_fields: dict[str, tuple[str, ...]] = {}  # {section: fields} a checkpoint fixes

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None, overrides: Sequence[str] = (),
                 precision="auto"):
        self.check_variant(variant)
        path = Path(checkpoint) if checkpoint else self.default_checkpoint(variant)
        ckpt = load_checkpoint(path, task=self.task) if (checkpoint or path.is_file()) else None
        if ckpt is not None:
            self.check_trained(path, ckpt["config"], variant)
        self._saved = (str(path), ckpt["config"]) if ckpt is not None else None
        super().__init__(variant, device, str(path) if ckpt is not None else None, config, overrides)
        if ckpt is not None:
            saved = with_defaults(upgraded(self.config_cls, ckpt["config"]), asdict(self.config_cls()))
            check_config(path, saved, self.arch_config(), self.arch_fields)
        self.state = ckpt["model"] if ckpt is not None else None
        self.precision = resolve_precision(precision, device)

    @classmethod
    def default_checkpoint(cls, variant: str | None) -> Path:
        raise NotImplementedError

    def check_trained(self, path: Path, saved: dict, variant: str | None) -> None:
        """Refuse a checkpoint this method (variant) cannot run; nothing by default."""

    def saved_config(self, saved: dict, where: str):
        """The config_cls instance of a checkpoint's saved config dict."""
        raise NotImplementedError

    def arch_config(self) -> dict:
        """The config as the dict a checkpoint saves (its sections are arch_fields' keys)."""
        return asdict(self.config)

    def config_source(self, config):
        if config is not None:
            return config
        if self._saved is not None:
            where, saved = self._saved
            return self.saved_config(saved, where)
        return self.default_config


def finish(grid: VoxelGrid, out: dict, info: dict, depths: dict | None = None) -> Reconstruction:
    """TSDFVolume (weight = views per voxel) and its marching-cubes mesh. The 2D columns score
    depth rendered from the mesh (the evaluator renders it at the GT cameras: the paper's
    "after fusion"); `depths` (VolumeFusion's stage-1 Z~, "before fusion") are scored beside."""
    vol = TSDFVolume(np.asarray(grid.origin), grid.voxel_size, out["tsdf"].numpy(), out["count"].numpy())
    info = {**info, "grid": list(grid.shape), "voxel_size": grid.voxel_size}
    mesh = tsdf_to_mesh(vol)
    if is_empty_mesh(mesh):
        info["empty_reason"] = why_no_surface(vol)
    return Reconstruction(mesh=mesh, depths=depths or {}, tsdf=vol, info=info, depth_from="mesh")


def reconstruct_upright(scene: Scene, reconstruct) -> Reconstruction:
    """`reconstruct(scene)` run in a z-up world (the one the volumetric networks were trained
    in: geometry.upright), its mesh brought back to the scene's world. Where the scene's
    world was not z-up, the returned TSDF is dropped (its grid is axis-aligned in the
    upright world, not in the scene's; the evaluator then scores L1 from the mesh) and
    info says by how much the world was turned."""
    from geometry.frame_selection import rotation_angle
    from geometry.upright import upright_scene, world_up

    up, up_from = world_up(scene)
    upright, T = upright_scene(scene, up)
    rec = reconstruct(upright)
    if upright is scene:
        return rec
    back = np.linalg.inv(T)
    if rec.mesh is not None:
        rec.mesh = rec.mesh.copy().apply_transform(back)
    rec.tsdf = None
    turn = float(np.degrees(rotation_angle(np.eye(3), T[:3, :3])))
    rec.info = {**rec.info, "upright_turn_deg": round(turn, 2), "up_from": up_from}
    return rec


def why_no_surface(vol: TSDFVolume) -> str:
    """Why marching cubes found no surface in a predicted TSDF: no observed voxel, or the
    observed values never change sign (their range and share behind a surface)."""
    seen = vol.tsdf[vol.observed]
    if seen.size == 0:
        return "no voxel of the grid was observed by any view"
    return (f"the predicted TSDF never crosses 0: its {seen.size} observed voxels lie in "
            f"[{float(seen.min()):.2f}, {float(seen.max()):.2f}], {float((seen > 0).mean()):.0%} of them > 0")
