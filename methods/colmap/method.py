"""The colmap method: the stages of methods.colmap run in order on a scene, each pycolmap
one in a child process (methods.colmap.isolate) unless `isolate: false`."""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from geometry.types import Scene
from methods.base import DepthPrediction, Method, Reconstruction
from methods.colmap.config import ColmapConfig, stereo_kind
from methods.colmap.dense import (drop_far_depth, fusion_stage, load_mesh, patchmatch_stage,
                                  planesweep_into_workspace, poisson_stage)
from methods.colmap.io import Workspace, import_pycolmap, read_dense_map
from methods.colmap.isolate import run_isolated
from methods.colmap.sparse import K_from_colmap, sparse_stage, write_images


def _call_inline(who, fn, *args):
    return fn(*args)


class Colmap(Method):
    name = "colmap"
    description = "COLMAP via pycolmap with known poses: SIFT, triangulation, dense stereo (PatchMatch on CUDA, else plane sweep), fusion, Poisson"
    takes_checkpoint = False
    config_cls = ColmapConfig

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: ColmapConfig = self.config
        pycolmap = import_pycolmap()
        kind = stereo_kind(cfg, pycolmap.has_cuda)
        label = f"colmap ({kind})"
        if cfg.workspace:
            root = Path(cfg.workspace) / scene.name
            if root.exists():
                shutil.rmtree(root)
            cleanup = False
        else:
            root = Path(tempfile.mkdtemp(prefix=f"colmap_{scene.name}_"))
            cleanup = not cfg.keep_workspace
        try:
            return self._run(pycolmap, scene, Workspace(root).make(), kind, label, progress)
        finally:
            if cleanup:
                shutil.rmtree(root, ignore_errors=True)

    def _run(self, pycolmap, scene: Scene, ws: Workspace, kind: str, label: str, progress: bool) -> Reconstruction:
        cfg: ColmapConfig = self.config
        call = run_isolated if cfg.isolate else _call_inline  # each pycolmap stage: a child process
        info: dict = {"stereo": kind}
        if cfg.workspace or cfg.keep_workspace:
            info["workspace"] = str(ws.root)
        timings = info.setdefault("seconds", {})
        t = time.perf_counter()
        hw = (min(cfg.image_height, scene.color_hw[0]), min(cfg.image_width, scene.color_hw[1]))
        use_cuda = self.device.startswith("cuda") and pycolmap.has_cuda
        names, K = write_images(scene, ws, hw)
        n_sparse, facts = call(self.name, sparse_stage, str(ws.root), names, K, np.asarray(scene.poses), cfg, use_cuda)
        info.update(facts, sparse_points=n_sparse)
        timings["sparse"] = time.perf_counter() - t
        if n_sparse < cfg.min_points:
            info["reason"] = (
                f"COLMAP triangulated {n_sparse} points (< min_points {cfg.min_points}) "
                f"from {facts['verified_pairs']} verified image pairs: too few matches"
            )
            return Reconstruction(label=label, info=info)
        t = time.perf_counter()
        if kind == "patchmatch":
            info.update(call(self.name, patchmatch_stage, str(ws.root), cfg))
        else:
            info.update(planesweep_into_workspace(scene, ws, names, cfg, self.device, progress))
        drop_far_depth(ws, names, cfg.max_depth)
        timings["stereo"] = time.perf_counter() - t
        t = time.perf_counter()
        n_fused, cameras = call(self.name, fusion_stage, str(ws.root), cfg)
        info["fused_points"] = n_fused
        mesh = None
        if n_fused >= max(cfg.poisson_min_points, 1):
            call(self.name, poisson_stage, str(ws.root), cfg)
            mesh = load_mesh(ws)
        timings["fusion_meshing"] = time.perf_counter() - t
        depths = self._depth_maps(ws, names, scene, cameras)
        if n_fused == 0:
            info["reason"] = "stereo fusion kept no point (no depth map agreed with its neighbours)"
        elif n_fused < cfg.poisson_min_points:
            info["reason"] = (
                f"stereo fusion kept {n_fused} points (< poisson_min_points {cfg.poisson_min_points}) "
                f"from {len(depths)} depth maps: too few to mesh, Poisson not run"
            )
        elif mesh is None:
            info["reason"] = "Poisson meshing returned no surface"
        return Reconstruction(mesh=mesh, depths=depths, label=label, info=info)

    def _depth_maps(self, ws: Workspace, names, scene: Scene, cameras: dict) -> dict[str, DepthPrediction]:
        """The geometric depth maps that fusion read, each with K at its resolution.
        cameras: image name -> (PINHOLE params, height, width) of the dense model."""
        out = {}
        for name, (params, height, width) in cameras.items():
            path = ws.depth_map(name)
            if not path.exists():
                continue
            depth = read_dense_map(path)
            K = K_from_colmap(params, (height, width), depth.shape)
            out[scene.frame_ids[names.index(name)]] = DepthPrediction(depth, K)
        return out
