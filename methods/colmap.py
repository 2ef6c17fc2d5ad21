"""`colmap`: COLMAP with the dataset's known poses, through pycolmap (no `colmap` binary).

Sparse: SIFT features, sequential (or, for short scenes, exhaustive) matching, a
`Reconstruction` built from the known intrinsics and poses, `triangulate_points`.
Dense: `undistort_images` (pinhole), then depth and normal maps - from COLMAP's
`patch_match_stereo` where pycolmap has CUDA, else from this package's plane sweep
(methods.stereo) written in COLMAP's .bin format - then COLMAP's own `stereo_fusion`
(geometric + photometric consistency) and `poisson_meshing`. The row label says which
stereo ran: `colmap (patchmatch)` or `colmap (planesweep)`. As Atlas's COLMAP baseline,
depth beyond 5 m is dropped before fusion. The per-image depth maps that fusion consumed
(`dense/stereo/depth_maps/*.geometric.bin`, read back) feed the 2D metrics; the Poisson
mesh feeds the 3D ones. This module is the sparse half and the orchestration; the dense
half (stereo into the workspace, fusion, Poisson) is methods.colmap_dense.

Every pycolmap stage runs in a spawned child process (methods.isolate, `isolate: true`):
a segfault there is this scene's failure ("colmap: poisson_meshing died with SIGSEGV"),
not the end of the run. A fused cloud smaller than `poisson_min_points` is not meshed.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image as PILImage

from geometry.camera import scale_intrinsics
from geometry.types import Scene
from methods.base import DepthPrediction, Method, Reconstruction
from methods.colmap_dense import drop_far_depth, fuse, load_mesh, patchmatch_into_workspace, planesweep_into_workspace, poisson
from methods.colmap_io import Workspace, read_dense_map
from methods.isolate import run_isolated, stage
from methods.stereo.zncc import StereoConfig


@dataclass
class ColmapConfig:
    image_height: int = 480  # images given to COLMAP: the paper's 480 x 640 input, Sec. 4.1
    image_width: int = 640  # (a scene with smaller colour frames keeps its own size)
    max_num_features: int = 2048  # SIFT features per image (COLMAP: 8192)
    matching: str = "auto"  # auto | sequential | exhaustive
    exhaustive_max_frames: int = 30  # auto: exhaustive matching up to this many frames
    sequential_overlap: int = 10  # sequential matching: each image with the next 10 (quadratic overlap on)
    tri_min_angle_deg: float = 1.5  # triangulation angle (COLMAP's default)
    min_points: int = 50  # fewer triangulated points: empty reconstruction with the reason
    stereo: str = "auto"  # auto (patchmatch with CUDA, else planesweep) | patchmatch | planesweep
    planesweep: StereoConfig = field(default_factory=StereoConfig)
    patch_match_max_image_size: int = 640
    max_depth: float = 5.0  # m; Atlas's COLMAP baseline drops depth beyond 5 m
    fusion_min_num_pixels: int = 3  # pixels that must agree on a fused point (COLMAP: 5)
    fusion_max_reproj_error: float = 2.0  # px (COLMAP's default)
    fusion_max_depth_error: float = 0.01  # relative (COLMAP's default)
    fusion_max_normal_error: float = 20.0  # degrees (COLMAP: 10, for PatchMatch's normals; ours come from depth)
    normal_window: int = 7  # plane-sweep normals: from the depth averaged over this window (the ZNCC window)
    poisson_depth: int = 10  # octree depth (COLMAP: 13; 10 is ~1 cm cells over a 10 m scene)
    poisson_trim: float = 5.0  # COLMAP's default 10 trims everything here; 0-5 works
    poisson_min_points: int = 1000  # a smaller fused cloud is refused, not meshed (pycolmap 4.2's Poisson segfaults on 7 points)
    isolate: bool = True  # pycolmap's stages in a child process: a native crash fails the scene, not the run
    workspace: str = ""  # "" = a temporary folder, removed afterwards
    keep_workspace: bool = False


def _pycolmap():
    try:
        import pycolmap
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise ImportError(f"the colmap method needs pycolmap (`pip install pycolmap`, or pycolmap-cuda12): {e}") from e
    pycolmap.logging.minloglevel = 2  # warnings and errors only
    return pycolmap


def colmap_camera_params(K: np.ndarray) -> list[float]:
    """PINHOLE (fx, fy, cx, cy) in COLMAP's convention (pixel centres at +0.5) from our K."""
    return [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + 0.5, float(K[1, 2]) + 0.5]


def K_from_colmap(params, src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> np.ndarray:
    """Our 3 x 3 K (OpenCV centres) at dst_hw from PINHOLE params of an image of src_hw."""
    fx, fy, cx, cy = (float(p) for p in params[:4])
    K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    return scale_intrinsics(K, src_hw, dst_hw)


def stereo_kind(cfg: ColmapConfig, has_cuda: bool) -> str:
    """Which dense stereo runs: 'patchmatch' (CUDA builds) or 'planesweep'."""
    if cfg.stereo == "auto":
        return "patchmatch" if has_cuda else "planesweep"
    if cfg.stereo == "patchmatch" and not has_cuda:
        raise RuntimeError(
            "ColmapConfig.stereo=patchmatch needs a CUDA build of pycolmap (pycolmap-cuda12); "
            "this one has pycolmap.has_cuda = False. Use stereo=auto or stereo=planesweep."
        )
    if cfg.stereo not in ("patchmatch", "planesweep"):
        raise ValueError(f"ColmapConfig.stereo must be auto, patchmatch or planesweep, got {cfg.stereo!r}")
    return cfg.stereo


def write_images(scene: Scene, ws: Workspace, hw: tuple[int, int]) -> tuple[list[str], np.ndarray]:
    """Frames as PNGs named by index (`00000.png`, ...). Returns (names, K at hw)."""
    names, K = [], None
    for i in range(len(scene)):
        color, K_i = scene.frame(i).color_at(hw)
        if K is None:
            K = K_i
        elif not np.allclose(K_i, K, atol=1e-6):
            raise ValueError(f"scene {scene.name}: frame {scene.frame_ids[i]} has other intrinsics; one camera expected")
        name = f"{i:05d}.png"
        PILImage.fromarray(np.ascontiguousarray(color)).save(ws.images / name)
        names.append(name)
    return names, K


def sparse_with_known_poses(pycolmap, ws: Workspace, names, K, poses, cfg: ColmapConfig, device):
    """SIFT + matching into the database, then the known-pose model with its points
    triangulated (written to ws.sparse). names: the image files, K: 3 x 3 (ours) of all of
    them, poses: N x 4 x 4 cam_to_world in the order of names. Returns (the
    pycolmap.Reconstruction, facts for Reconstruction.info)."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = ",".join(f"{p:.9g}" for p in colmap_camera_params(K))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = cfg.max_num_features
    stage("extract_features")
    pycolmap.extract_features(
        ws.database, ws.images, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader, extraction_options=extraction, device=device,
    )
    exhaustive = cfg.matching == "exhaustive" or (cfg.matching == "auto" and len(names) <= cfg.exhaustive_max_frames)
    if cfg.matching not in ("auto", "sequential", "exhaustive"):
        raise ValueError(f"ColmapConfig.matching must be auto, sequential or exhaustive, got {cfg.matching!r}")
    stage("match_exhaustive" if exhaustive else "match_sequential")
    if exhaustive:
        pycolmap.match_exhaustive(ws.database, device=device)
    else:
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = cfg.sequential_overlap
        pycolmap.match_sequential(ws.database, pairing_options=pairing, device=device)
    db = pycolmap.Database.open(ws.database)
    try:
        cameras, images = db.read_all_cameras(), db.read_all_images()
        pairs = db.num_verified_image_pairs()
    finally:
        db.close()
    rec = pycolmap.Reconstruction()
    for cam in cameras:
        rec.add_camera_with_trivial_rig(cam)
    index = {n: i for i, n in enumerate(names)}
    for im in images:
        world_to_cam = np.linalg.inv(poses[index[im.name]])
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=im.name, camera_id=im.camera_id, image_id=im.image_id),
            pycolmap.Rigid3d(pycolmap.Rotation3d(world_to_cam[:3, :3]), world_to_cam[:3, 3]),
        )
    options = pycolmap.IncrementalPipelineOptions()
    options.triangulation.min_angle = cfg.tri_min_angle_deg
    options.mapper.filter_min_tri_angle = cfg.tri_min_angle_deg
    stage("triangulate_points")
    sparse = pycolmap.triangulate_points(rec, ws.database, ws.images, ws.sparse, options=options)
    return sparse, {"matching": "exhaustive" if exhaustive else "sequential", "verified_pairs": int(pairs)}


# The stages as they run in run_isolated's child: module-level, plain arguments.

def _sparse_stage(root: str, names, K, poses, cfg: ColmapConfig, use_cuda: bool) -> tuple[int, dict]:
    """SIFT, matching and known-pose triangulation, then (with enough points) the
    undistorted dense workspace. Returns (triangulated points, facts)."""
    pycolmap = _pycolmap()
    ws = Workspace(Path(root))
    device = pycolmap.Device.cuda if use_cuda else pycolmap.Device.cpu
    sparse, facts = sparse_with_known_poses(pycolmap, ws, names, K, poses, cfg, device)
    n = int(sparse.num_points3D())
    if n >= cfg.min_points:
        stage("undistort_images")
        pycolmap.undistort_images(ws.dense, ws.sparse, ws.images)
    return n, facts


def _patchmatch_stage(root: str, cfg: ColmapConfig) -> dict:  # pragma: no cover - CUDA only
    stage("patch_match_stereo")
    return patchmatch_into_workspace(_pycolmap(), Workspace(Path(root)), cfg)


def _fusion_stage(root: str, cfg: ColmapConfig) -> tuple[int, dict]:
    """stereo_fusion; returns (fused points, {image name: (PINHOLE params, height, width)})
    of the dense model, which the depth maps' K come from."""
    pycolmap = _pycolmap()
    ws = Workspace(Path(root))
    n = fuse(pycolmap, ws, cfg)
    stage("read dense model")
    dense = pycolmap.Reconstruction(ws.dense / "sparse")
    cameras = {}
    for image in dense.images.values():
        cam = dense.camera(image.camera_id)
        cameras[image.name] = ([float(p) for p in cam.params], int(cam.height), int(cam.width))
    return n, cameras


def _poisson_stage(root: str, cfg: ColmapConfig) -> None:
    poisson(_pycolmap(), Workspace(Path(root)), cfg)


def _call_inline(who, fn, *args):
    return fn(*args)


class Colmap(Method):
    name = "colmap"
    description = "COLMAP via pycolmap with known poses: SIFT, triangulation, dense stereo (PatchMatch on CUDA, else plane sweep), fusion, Poisson"
    takes_checkpoint = False
    config_cls = ColmapConfig

    def reconstruct(self, scene: Scene, progress: bool = False) -> Reconstruction:
        cfg: ColmapConfig = self.config
        pycolmap = _pycolmap()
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
        n_sparse, facts = call(self.name, _sparse_stage, str(ws.root), names, K, np.asarray(scene.poses), cfg, use_cuda)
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
            info.update(call(self.name, _patchmatch_stage, str(ws.root), cfg))
        else:
            info.update(planesweep_into_workspace(scene, ws, names, cfg, self.device, progress))
        drop_far_depth(ws, names, cfg.max_depth)
        timings["stereo"] = time.perf_counter() - t
        t = time.perf_counter()
        n_fused, cameras = call(self.name, _fusion_stage, str(ws.root), cfg)
        info["fused_points"] = n_fused
        mesh = None
        if n_fused >= max(cfg.poisson_min_points, 1):
            call(self.name, _poisson_stage, str(ws.root), cfg)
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
