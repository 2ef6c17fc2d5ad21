"""Outside results scored as reconbench's own (`reconbench score`): a folder of meshes or
point clouds and, optionally, per-frame depth maps, read per scene into a Reconstruction
that the runner scores exactly as a built-in method's (bench.runner.run_benchmark).

Layouts accepted under DIR, for a scene `S` (its id, or the id with '/' as '__'):

    DIR/S.ply                        a mesh or a point cloud (NeuralRecon's, TransformerFusion's layout)
    DIR/S/mesh.ply                   the same, one folder per scene
    DIR/S/depth/<frame>.png|.npy|.npz    optional per-frame depth; with DIR = OUT/<method>, this
                                     is reconbench's own result layout (depth/<frame>.png, uint16 mm)
    DIR/S/tsdf.npz                   optional TSDF (geometry.types.TSDFVolume.save): L1 from it
    DIR/<name>/S/...                 a whole reconbench results folder, with --name its method

Depth maps: uint16 PNG in millimetres, .npy (H x W float metres) or .npz (its `depth`
array, else its only one), 0 or non-finite = no depth; the frame id is the file name
(`000120.png` is frame `000120`, or frame `120` when the scene numbers its frames so);
a map at another size than the GT depth is taken at the GT camera rescaled
(geometry.camera.scale_intrinsics). Without depth maps, the 2D columns score depth
rendered from the surface, as for any method.

Alignment (`align`: none | sim3 | sim3+icp), for results in their own frame and scale:
a similarity from the predicted camera centres to the GT ones (metrics.align.umeyama)
when the scene has `S/poses/<frame>.txt` (or `S/pose/`, 4 x 4 cam_to_world in the
results' frame, frame ids by file name, at least 3), else from the surface to the GT
surface (metrics.align.fit_to_surface); `sim3+icp` then refines it by rigid ICP within
metrics.align.ICP_DISTANCE. The surface is moved and depth maps scaled by the fitted
scale; the row gets align, align_from (cameras | surface), align_scale, align_residual.

A scene with no file at all is scored as an empty reconstruction (the missing policy,
docs/harness.md); a file that cannot be read fails that scene with the file's name.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from bench.datasets.base import safe_scene_name
from methods.base import DepthPrediction, Method, Reconstruction
from store.layout import DEPTH_DIR, MESH_FILE, TSDF_FILE, method_dir_name

DEPTH_EXTS = (".png", ".npy", ".npz")
POSE_DIRS = ("poses", "pose")
ALIGN_MODES = ("none", "sim3", "sim3+icp")
GT_ALIGN_POINTS = 200_000  # GT surface samples the surface fit and the ICP use (ours; seeded)


def _scene_names(scene_name: str) -> list[str]:
    names = [scene_name, safe_scene_name(scene_name), scene_name.replace("__", "/")]
    return list(dict.fromkeys(names))


def read_surface(path: Path):
    """A PLY (any trimesh format) as trimesh.Trimesh, or trimesh.PointCloud when it has
    points and no faces; a one-line ValueError naming the file otherwise."""
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds: name the file
        raise ValueError(f"{path}: cannot read a mesh or point cloud ({type(e).__name__}: {e})") from None
    if isinstance(loaded, trimesh.Scene):
        parts = list(loaded.dump()) if loaded.geometry else []
        meshes = [p for p in parts if isinstance(p, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(meshes) if meshes else trimesh.Trimesh()
    if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces) == 0 and len(loaded.vertices):
        loaded = trimesh.PointCloud(loaded.vertices)
    if not isinstance(loaded, (trimesh.Trimesh, trimesh.PointCloud)):
        raise ValueError(f"{path}: holds a {type(loaded).__name__}, not a mesh or a point cloud")
    return loaded


def read_depth(path: Path) -> np.ndarray:
    """One depth map as H x W float32 metres (0 = none); ValueError naming the file."""
    from store.files import read_depth_png

    if path.suffix == ".png":
        return read_depth_png(path)
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        else:
            with np.load(path, allow_pickle=False) as z:
                names = list(z.files)
                if "depth" not in names and len(names) != 1:
                    raise ValueError(f"holds {names}: expected a 'depth' array or a single one")
                arr = z["depth" if "depth" in names else names[0]]
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read depth ({e})") from None
    arr = np.squeeze(np.asarray(arr))
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{path}: depth is {arr.dtype} of shape {arr.shape}, expected H x W metres")
    return arr.astype(np.float32)


def _frame_lookup(frame_ids) -> dict[str, str]:
    """File stem -> frame id: exact ids, and numeric ones by their number (000120 -> 120)."""
    out = {}
    for fid in frame_ids:
        out[str(fid)] = fid
        digits = "".join(c for c in str(fid) if c.isdigit())
        if digits:
            out.setdefault(f"#{int(digits)}", fid)
    return out


def _match(stem: str, lookup: dict[str, str]) -> str | None:
    if stem in lookup:
        return lookup[stem]
    digits = "".join(c for c in stem if c.isdigit())
    return lookup.get(f"#{int(digits)}") if digits else None


class ExternalResults(Method):
    """A folder of outside results behind the Method contract: `reconstruct` reads the
    scene's files, nothing runs. Its rows are marked external; its config is the folder
    and a digest of its files (names, sizes, times), so editing a result rescores it."""

    name = "external"
    description = "outside results read from a folder (reconbench score)"
    takes_checkpoint = False
    external = True

    def __init__(self, results: str | os.PathLike, name: str, device: str = "cpu", align: str = "none"):
        root = Path(results)
        if not root.is_dir():
            raise ValueError(f"--results {root}: no such folder")
        if align not in ALIGN_MODES:
            raise ValueError(f"--align {align!r}: expected one of {', '.join(ALIGN_MODES)}")
        method_dir_name(name)  # a name that cannot be a folder is refused before any work
        self.root, self.result_name, self.align = root, name, align
        super().__init__(device=device, config={"results": str(root.resolve()), "files": self._digest(), "align": align})

    def _digest(self) -> str:
        h = hashlib.sha256()
        for dirpath, dirnames, files in sorted(os.walk(self.root)):
            dirnames.sort()
            for f in sorted(files):
                st = os.stat(os.path.join(dirpath, f))
                h.update(f"{os.path.relpath(os.path.join(dirpath, f), self.root)}:{st.st_size}:{st.st_mtime_ns};".encode())
        return h.hexdigest()[:16]

    @property
    def display_name(self) -> str:
        return self.result_name

    def locate(self, scene_name: str) -> tuple[Path | None, Path | None]:
        """(surface file, depth folder) of one scene under the accepted layouts; None where absent."""
        bases = [self.root, self.root / method_dir_name(self.result_name)]
        for n in _scene_names(scene_name):
            for base in bases:
                folder = base / n
                surface = next((p for p in (base / f"{n}.ply", folder / MESH_FILE) if p.is_file()), None)
                depth = folder / DEPTH_DIR if (folder / DEPTH_DIR).is_dir() else None
                if surface is not None or depth is not None:
                    return surface, depth
        return None, None

    def read_depths(self, folder: Path, scene) -> tuple[dict, int]:
        """frame id -> DepthPrediction at the scene's GT depth camera (rescaled K for
        another size), and how many files named no frame of the scene (left out)."""
        from geometry.camera import scale_intrinsics

        lookup = _frame_lookup(scene.frame_ids)
        depths, unmatched = {}, 0
        for path in sorted(p for p in folder.iterdir() if p.suffix in DEPTH_EXTS):
            fid = _match(path.stem, lookup)
            if fid is None:
                unmatched += 1
                continue
            depth = read_depth(path)
            depths[fid] = DepthPrediction(depth, scale_intrinsics(scene.K_depth, tuple(scene.depth_hw), depth.shape))
        return depths, unmatched

    def reconstruct(self, scene, progress: bool = False) -> Reconstruction:
        surface_path, depth_dir = self.locate(scene.name)
        if surface_path is None and depth_dir is None:
            return Reconstruction(info={"missing": f"no {scene.name}.ply, {scene.name}/{MESH_FILE} or "
                                                  f"{scene.name}/{DEPTH_DIR}/ under {self.root}"})
        info = {"results": str(self.root)}
        surface = read_surface(surface_path) if surface_path is not None else None
        if surface_path is not None:
            info["surface"] = f"{surface_path} ({type(surface).__name__})"
        depths = {}
        if depth_dir is not None:
            depths, unmatched = self.read_depths(depth_dir, scene)
            info["depth_maps"] = len(depths)
            if unmatched:
                info["depth_unmatched"] = f"{unmatched} depth files name no frame of the scene (left out)"
        if self.align != "none" and surface is not None and len(surface.vertices) >= 3:
            surface, depths, info["align"] = self.aligned(scene, surface, surface_path, depths)
        tsdf = self.read_tsdf(surface_path, depth_dir)
        return Reconstruction(mesh=surface, depths=depths, tsdf=tsdf, info=info)

    def read_tsdf(self, surface_path: Path | None, depth_dir: Path | None):
        """S/tsdf.npz beside the mesh (reconbench's own layout), else None; not with --align
        (a volume cannot be moved onto the GT grid)."""
        from geometry.types import TSDFVolume

        folder = depth_dir.parent if depth_dir is not None else (
            surface_path.parent if surface_path is not None and surface_path.name == MESH_FILE else None)
        path = folder / TSDF_FILE if folder is not None else None
        if path is None or not path.is_file() or self.align != "none":
            return None
        try:
            return TSDFVolume.load(path)
        except Exception as e:  # noqa: BLE001 - numpy / zip errors: name the file
            raise ValueError(f"{path}: cannot read a TSDF ({type(e).__name__}: {e})") from None

    def _poses(self, surface_path: Path, scene) -> dict:
        """frame id -> predicted cam_to_world (4 x 4) from S/poses/ or S/pose/ beside the surface."""
        folder = surface_path.parent if surface_path.name == MESH_FILE else surface_path.with_suffix("")
        lookup, out = _frame_lookup(scene.frame_ids), {}
        for d in (folder / n for n in POSE_DIRS):
            for path in sorted(d.glob("*.txt")) if d.is_dir() else []:
                fid = _match(path.stem, lookup)
                if fid is None:
                    continue
                try:
                    pose = np.loadtxt(path, dtype=np.float64)
                except ValueError as e:
                    raise ValueError(f"{path}: not a 4 x 4 pose ({e})") from None
                if pose.shape != (4, 4) or not np.isfinite(pose).all():
                    raise ValueError(f"{path}: a pose must be 4 x 4 finite numbers, got shape {pose.shape}")
                out[fid] = pose
        return out

    def aligned(self, scene, surface, surface_path: Path, depths: dict):
        """The surface moved by the fitted similarity, the depth maps scaled by its scale,
        and the row's alignment columns."""
        import trimesh

        from metrics import align
        from metrics.points import sample_surface

        gt_points = sample_surface(scene.mesh(), GT_ALIGN_POINTS, seed=0)
        points = np.asarray(surface.vertices, dtype=np.float64)
        poses = self._poses(surface_path, scene)
        index = {fid: i for i, fid in enumerate(scene.frame_ids)}
        if len(poses) >= 3:
            fids = sorted(poses, key=index.get)
            pred_c = np.stack([poses[f][:3, 3] for f in fids])
            gt_c = np.stack([scene.poses[index[f]][:3, 3] for f in fids])
            T, residual = align.umeyama(pred_c, gt_c)
            source = f"cameras ({len(fids)})"
        else:
            T, residual = align.fit_to_surface(points, gt_points)
            source = "surface"
        if self.align == "sim3+icp":
            T, residual = align.refine_icp(points, gt_points, T)
        moved = align.apply(T, points)
        surface = trimesh.PointCloud(moved) if not hasattr(surface, "faces") else \
            trimesh.Trimesh(moved, np.asarray(surface.faces), process=False)
        s = align.scale_of(T)
        depths = {f: DepthPrediction(np.asarray(p.depth_m) * s, p.K) for f, p in depths.items()}
        return surface, depths, {"align": self.align, "align_from": source, "align_scale": s,
                                 "align_residual": residual}


def external_notes(recon: Reconstruction) -> list[str]:
    """What an external row should say about its files and its alignment."""
    info = recon.info or {}
    notes = [str(info["depth_unmatched"])] if "depth_unmatched" in info else []
    a = info.get("align")
    if a:
        notes.append(f"aligned ({a['align']}, from {a['align_from']}): scale {a['align_scale']:.4g}, "
                     f"residual {a['align_residual']:.3g} m")
    return notes


def align_columns(recon: Reconstruction) -> dict:
    """The row's alignment columns (align none where no fit ran)."""
    a = (recon.info or {}).get("align")
    return dict(a) if a else {"align": "none"}
