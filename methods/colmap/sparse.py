"""The sparse stages of the colmap method: our K in COLMAP's convention and back, the
frames written as images, SIFT and matching into the database, the known-pose model and
its triangulated points (`sparse_with_known_poses`), then the undistorted dense workspace
(`sparse_stage`, as it runs in run_isolated's child)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image as PILImage

from geometry.camera import scale_intrinsics
from geometry.files import PNG_COMPRESS_LEVEL
from geometry.types import Scene
from methods.colmap.config import ColmapConfig
from methods.colmap.io import Workspace, import_pycolmap
from methods.colmap.isolate import stage


def colmap_camera_params(K: np.ndarray) -> list[float]:
    """PINHOLE (fx, fy, cx, cy) in COLMAP's convention (pixel centres at +0.5) from our K."""
    return [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + 0.5, float(K[1, 2]) + 0.5]


def K_from_colmap(params, src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> np.ndarray:
    """Our 3 x 3 K (OpenCV centres) at dst_hw from PINHOLE params of an image of src_hw."""
    fx, fy, cx, cy = (float(p) for p in params[:4])
    K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])
    return scale_intrinsics(K, src_hw, dst_hw)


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
        PILImage.fromarray(np.ascontiguousarray(color)).save(ws.images / name, compress_level=PNG_COMPRESS_LEVEL)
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


def sparse_stage(root: str, names, K, poses, cfg: ColmapConfig, use_cuda: bool) -> tuple[int, dict]:
    """SIFT, matching and known-pose triangulation, then (with enough points) the
    undistorted dense workspace. Returns (triangulated points, facts)."""
    pycolmap = import_pycolmap()
    ws = Workspace(Path(root))
    device = pycolmap.Device.cuda if use_cuda else pycolmap.Device.cpu
    sparse, facts = sparse_with_known_poses(pycolmap, ws, names, K, poses, cfg, device)
    n = int(sparse.num_points3D())
    if n >= cfg.min_points:
        stage("undistort_images")
        pycolmap.undistort_images(ws.dense, ws.sparse, ws.images)
    return n, facts
