"""The cache key of a row: everything that changes it, so that a stored row made with
another key is recomputed (bench.runner skips a scene whose metrics.json has the same key).

It covers the method (name, config hash, checkpoint digest, a hash of its code and of
the modules it imports), the dataset root and a fingerprint of the frames used, the
evaluation settings and the code of the evaluation pipeline.
"""
from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from bench.evaluate import EvalConfig

# the code every row passes through besides the method's own: readers' output is
# fingerprinted per scene, this is the evaluation and the geometry it meshes and renders with
_PIPELINE_CODE = ("bench/evaluate.py", "bench/gt.py", "store/row.py", "store/codec.py", "store/layout.py", "metrics", "geometry")
_ROOT = Path(__file__).resolve().parents[1]
_file_digests: dict[tuple, str] = {}


def _file_digest(path: Path) -> str:
    st = path.stat()
    k = (str(path), st.st_mtime_ns, st.st_size)
    if k not in _file_digests:
        _file_digests[k] = hashlib.sha1(path.read_bytes()).hexdigest()
    return _file_digests[k]


def _sources_digest(paths) -> str:
    """sha1 over the .py files at `paths` (files, or folders searched recursively)."""
    files = set()
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files.update(q for q in p.rglob("*.py") if "__pycache__" not in q.parts)
        elif p.is_file():
            files.add(p)
    h = hashlib.sha1()
    for f in sorted(files):
        h.update(f.name.encode())
        h.update(_file_digest(f).encode())
    return h.hexdigest()[:16]


_imports_cache: dict[tuple, list[str]] = {}


def _package_of(path: Path, module: str | None) -> str:
    """The package a relative import in `path` (module `module`, when known) resolves against."""
    if module:
        return module if path.name == "__init__.py" else module.rpartition(".")[0]
    return ""


def _imported_modules(path: Path, module: str | None = None) -> list[str]:
    """Names of the modules a source file imports, at top level or inside functions;
    relative imports are resolved against the file's package (`module` is the file's own
    module name; without it they are left out)."""
    import ast

    st = path.stat()
    k = (str(path), st.st_mtime_ns, st.st_size, module)
    if k not in _imports_cache:
        names = []
        try:
            tree = ast.parse(path.read_text(), str(path))
        except (SyntaxError, UnicodeDecodeError, OSError):
            tree = None
        package = _package_of(path, module)
        for node in ast.walk(tree) if tree is not None else ():
            if isinstance(node, ast.Import):
                names += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    if not package:
                        continue
                    parts = package.split(".")
                    if node.level - 1 >= len(parts):
                        continue
                    anchor = ".".join(parts[: len(parts) - (node.level - 1)])
                    base = f"{anchor}.{base}" if base else anchor
                names.append(base)
                names += [f"{base}.{a.name}" for a in node.names]
        _imports_cache[k] = names
    return _imports_cache[k]


def _module_file(name: str) -> Path | None:
    import importlib.util

    mod = sys.modules.get(name)
    f = getattr(mod, "__file__", None) if mod is not None else None
    if f is None:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError, AttributeError):
            return None
        f = spec.origin if spec is not None and spec.has_location else None
    return Path(f) if f and f.endswith(".py") else None


def _with_packages(name: str) -> list[str]:
    """'methods.volumefusion.stage1' -> itself and the packages importing it runs
    ('methods', 'methods.volumefusion')."""
    parts = name.split(".")
    return [".".join(parts[: i + 1]) for i in range(len(parts))]


def method_code_files(method) -> list[Path]:
    """The source files of a method's code: the modules its class and its bases (down to
    methods.base.Method) are defined in, and every module of this project or of the
    method's own folder that those import, transitively (at top level or inside
    functions; relative imports resolved), with the packages each import runs
    (`__init__.py`). Precise to the module: vf-stage1-tsdf's stage1_tsdf.py is not in
    volumefusion's code, nor volumefusion.py in vf-stage1-tsdf's."""
    from methods.base import Method

    todo, homes = [], [_ROOT]
    for cls in type(method).__mro__:
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            continue
        f = _module_file(cls.__module__)
        if f is None:
            continue
        homes.append(f.parent)
        todo += [(n, g) for n in _with_packages(cls.__module__) if (g := _module_file(n)) is not None]
    seen: dict[Path, str] = {}
    while todo:
        name, f = todo.pop()
        if f in seen:
            continue
        seen[f] = name
        for imported in _imported_modules(f, name):
            for n in _with_packages(imported):
                g = _module_file(n)
                if g is not None and g not in seen and any(h in g.parents for h in homes) and "site-packages" not in g.parts:
                    todo.append((n, g))
    return sorted(seen)


def method_code_version(method) -> str:
    """A version of a method's code: the hash of its method_code_files ("unknown" when
    none is found)."""
    files = method_code_files(method)
    return _sources_digest(files) if files else "unknown"


def pipeline_code_version() -> str:
    return _sources_digest(_ROOT / p for p in _PIPELINE_CODE)


def scene_fingerprint(dataset, scene) -> dict:
    """What identifies the frames a row was made from: the dataset root, the scene, the
    frame selection (stride, key frames, max-frames) and the frames themselves (ids, poses,
    cameras).
    The GT depth content is hashed by bench.gt's own cache."""
    root = getattr(dataset, "root", None)
    poses = np.ascontiguousarray(np.round(np.asarray(scene.poses, dtype=np.float64), 6)) + 0.0  # no -0.0
    cams = np.concatenate([np.asarray(scene.K_depth, np.float64).ravel(), np.asarray(scene.K_color, np.float64).ravel(),
                           np.asarray([*scene.depth_hw, *scene.color_hw], np.float64)])
    return {
        "root": str(Path(root).resolve()) if root is not None else None,
        "scene": scene.meta.get("scene_id", scene.name),
        "stride": getattr(dataset, "stride", None),
        "max_frames": getattr(dataset, "max_frames", None),
        "key_frames": scene.meta.get("key_frames", "all frames"),
        "frames": len(scene),
        "frame_ids_sha1": hashlib.sha1("\n".join(scene.frame_ids).encode()).hexdigest(),
        "poses_sha1": hashlib.sha1(poses.tobytes()).hexdigest(),
        "cameras_sha1": hashlib.sha1(np.round(cams, 6).tobytes()).hexdigest(),
    }


def method_key(method) -> dict:
    """The method's part of the cache key (its checkpoint is hashed once per run)."""
    return {"method": method.display_name, "config_hash": method.config_hash(), "code": method_code_version(method)}


def cache_key(method, dataset_name: str, eval_cfg: EvalConfig, scene_print: dict | None = None,
              gt_voxel_size: float = 0.04, mkey: dict | None = None) -> dict:
    """Everything that changes a row; a stored row with another key is recomputed."""
    key = {**(mkey or method_key(method)), "dataset": dataset_name, "scene": scene_print, "eval": asdict(eval_cfg),
           "gt_voxel_size": gt_voxel_size, "pipeline_code": pipeline_code_version()}
    return json.loads(json.dumps(key, sort_keys=True, default=str))  # as read back from metrics.json
